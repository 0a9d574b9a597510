/* The C tick called from Python without ctypes: a CPython extension of one function, bind().
 *
 * bind() takes the address of a C tick's bs_tick_step_packed and of its state, the addresses of the
 * packed input, torque and record buffers (NumPy arrays of `owner`, which the function keeps alive), nq,
 * the record's field spec, the TickRecord class and the names of the modes and QP statuses, and returns
 *
 *     step(q, v, force, t) -> (tau, record, info) or None
 *
 * that copies q, v and force (float64 vectors of nq, nq and 2 values, read through the buffer protocol)
 * and t (a float) into the input, runs one tick, and builds the TickRecord from the record struct
 * (bs_tick_record of bs_tick_layout.h: doubles only).  The spec is a tuple of (kind, offset, size), one
 * per TickRecord field in order, made by biped_slide.controller.ctick from the record's layout (the same
 * definition the struct is generated from): kind 0 a float, 1 a bool (nonzero), 2 an int, 3 a mode's name,
 * 4 a QP status's name, 5 a tuple of `size` floats; offset in doubles.  tau is a copy of the torque buffer;
 * info is (mode, qp_ok, qp_status, qp_iterations) as ints, or None when the tick assembled no QP (an
 * invalid input: the qp_status code bind() was given, ctick.INVALID_INPUT).  It returns None, doing nothing, for inputs it does not take as they are
 * (lists, other dtypes or shapes, a t that is not a float): the caller then converts them on the ctypes
 * path, whose checks name the bad value.
 *
 * records(step, address, count) builds the TickRecords of `count` record structs that a loop in C
 * (a compiled engine's, calling the tick itself) wrote one after the other at `address`, as step()
 * builds its own.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#define MAX_FIELDS 64

typedef int (*packed_step)(void *state, const double *in, double *tau, void *record);

typedef struct {
    packed_step fn;
    void *state;
    double *inputs, *tau, *record;
    Py_ssize_t nq, n_act, n_record, n_fields;
    int kind[MAX_FIELDS], offset[MAX_FIELDS], size[MAX_FIELDS];
    int i_mode, i_ok, i_status, i_iterations; /* offsets of the fields info reads */
    double invalid;                           /* the qp_status of a tick that assembled no QP */
    PyObject *record_type, *mode_names, *status_names, *tau_copy, *owner; /* owner: keeps the buffers alive */
} binding;

static void binding_free(PyObject *capsule) {
    binding *b = (binding *)PyCapsule_GetPointer(capsule, "bs_tick_binding");
    if (b == NULL) return;
    Py_XDECREF(b->record_type);
    Py_XDECREF(b->mode_names);
    Py_XDECREF(b->status_names);
    Py_XDECREF(b->tau_copy);
    Py_XDECREF(b->owner);
    PyMem_Free(b);
}

/* Copy a C-contiguous float64 vector of n values into dst: 1, else 0 (nothing copied, no error set). */
static int read_vector(PyObject *o, double *dst, Py_ssize_t n) {
    Py_buffer view;
    if (PyObject_GetBuffer(o, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) != 0) {
        PyErr_Clear();
        return 0;
    }
    int ok = view.ndim == 1 && view.shape != NULL && view.shape[0] == n && view.itemsize == 8 &&
             view.format != NULL && strcmp(view.format, "d") == 0;
    if (ok) memcpy(dst, view.buf, (size_t)n * sizeof(double));
    PyBuffer_Release(&view);
    return ok;
}

static PyObject *float_tuple(const double *x, Py_ssize_t n) {
    PyObject *t = PyTuple_New(n);
    if (t == NULL) return NULL;
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *f = PyFloat_FromDouble(x[k]);
        if (f == NULL) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, k, f);
    }
    return t;
}

static PyObject *name_at(PyObject *names, double code) {
    int i = (int)code;
    if (!(code >= 0.0) || i >= PyTuple_GET_SIZE(names)) {
        PyErr_Format(PyExc_IndexError, "the C tick's record holds code %g, which has no name", code);
        return NULL;
    }
    PyObject *o = PyTuple_GET_ITEM(names, i);
    Py_INCREF(o);
    return o;
}

/* The TickRecord of one bs_tick_record struct d (a new reference, or NULL). */
static PyObject *make_record(const binding *b, const double *d) {
    PyObject *f[MAX_FIELDS];
    Py_ssize_t n = b->n_fields;
    for (Py_ssize_t j = 0; j < n; j++) {
        const double *x = d + b->offset[j];
        switch (b->kind[j]) {
        case 0: f[j] = PyFloat_FromDouble(x[0]); break;
        case 1: f[j] = PyBool_FromLong(x[0] != 0.0); break;
        case 2: f[j] = PyLong_FromLong((long)x[0]); break;
        case 3: f[j] = name_at(b->mode_names, x[0]); break;
        case 4: f[j] = name_at(b->status_names, x[0]); break;
        default: f[j] = float_tuple(x, b->size[j]); break;
        }
    }
    PyObject *record = NULL;
    int failed = 0;
    for (Py_ssize_t j = 0; j < n; j++) failed |= f[j] == NULL;
    if (!failed) record = PyObject_Vectorcall(b->record_type, f, (size_t)n, NULL);
    for (Py_ssize_t j = 0; j < n; j++) Py_XDECREF(f[j]);
    return record;
}

static PyObject *step(PyObject *capsule, PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 4) {
        PyErr_Format(PyExc_TypeError, "step(q, v, force, t) takes 4 arguments, got %zd", nargs);
        return NULL;
    }
    binding *b = (binding *)PyCapsule_GetPointer(capsule, "bs_tick_binding");
    if (b == NULL) return NULL;
    Py_ssize_t nq = b->nq;
    if (!PyFloat_Check(args[3]) || !read_vector(args[0], b->inputs, nq) ||
        !read_vector(args[1], b->inputs + nq, nq) || !read_vector(args[2], b->inputs + 2 * nq, 2))
        Py_RETURN_NONE;
    b->inputs[2 * nq + 2] = PyFloat_AS_DOUBLE(args[3]);
    b->fn(b->state, b->inputs, b->tau, b->record);

    const double *d = b->record;
    PyObject *record = make_record(b, d), *tau = NULL, *info = NULL, *out = NULL;
    if (record == NULL) return NULL;
    tau = PyObject_CallNoArgs(b->tau_copy);
    if (d[b->i_status] != b->invalid) { /* a QP was assembled (not an invalid input) */
        info = Py_BuildValue("(iiii)", (int)d[b->i_mode], (int)d[b->i_ok], (int)d[b->i_status],
                             (int)d[b->i_iterations]);
    } else {
        info = Py_None;
        Py_INCREF(info);
    }
    if (tau != NULL && info != NULL) out = PyTuple_Pack(3, tau, record, info);
    Py_DECREF(record);
    Py_XDECREF(tau);
    Py_XDECREF(info);
    return out;
}

static PyMethodDef step_def = {"step", (PyCFunction)(void (*)(void))step, METH_FASTCALL,
                               "step(q, v, force, t) -> (tau, record, info) or None (see the module)"};

static void *address(PyObject *o, const char *what) {
    void *p = PyLong_AsVoidPtr(o);
    if (p == NULL && !PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "bind: %s is a null address", what);
    return p;
}

static PyObject *bind(PyObject *self, PyObject *args) {
    PyObject *fn, *state, *inputs, *tau, *record, *spec, *info, *record_type, *mode_names, *status_names, *tau_array;
    PyObject *owner;
    Py_ssize_t nq, n_act, n_record;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOOOOnnnO!O!OO!O!OO", &fn, &state, &inputs, &tau, &record, &nq, &n_act, &n_record,
                          &PyTuple_Type, &spec, &PyTuple_Type, &info, &record_type, &PyTuple_Type, &mode_names,
                          &PyTuple_Type, &status_names, &tau_array, &owner))
        return NULL;
    Py_ssize_t n_fields = PyTuple_GET_SIZE(spec);
    if (n_fields > MAX_FIELDS || PyTuple_GET_SIZE(info) != 5) {
        PyErr_Format(PyExc_ValueError, "bind: %zd record fields (at most %d), 4 info offsets and a code expected",
                     n_fields, MAX_FIELDS);
        return NULL;
    }
    binding *b = (binding *)PyMem_Calloc(1, sizeof(binding));
    if (b == NULL) return PyErr_NoMemory();
    for (Py_ssize_t j = 0; j < n_fields; j++) {
        int kind, offset, size;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(spec, j), "iii", &kind, &offset, &size) || offset < 0 || size < 1 ||
            offset + size > n_record) {
            if (!PyErr_Occurred()) PyErr_Format(PyExc_ValueError, "bind: record field %zd is out of the record", j);
            PyMem_Free(b);
            return NULL;
        }
        b->kind[j] = kind, b->offset[j] = offset, b->size[j] = size;
    }
    int invalid;
    if (!PyArg_ParseTuple(info, "iiiii", &b->i_mode, &b->i_ok, &b->i_status, &b->i_iterations, &invalid)) {
        PyMem_Free(b);
        return NULL;
    }
    b->invalid = (double)invalid;
    b->fn = (packed_step)address(fn, "the step function");
    b->state = address(state, "the state");
    b->inputs = (double *)address(inputs, "the input buffer");
    b->tau = (double *)address(tau, "the torque buffer");
    b->record = (double *)address(record, "the record buffer");
    if (PyErr_Occurred()) {
        PyMem_Free(b);
        return NULL;
    }
    b->nq = nq;
    b->n_act = n_act;
    b->n_record = n_record;
    b->n_fields = n_fields;
    b->tau_copy = PyObject_GetAttrString(tau_array, "copy");
    if (b->tau_copy == NULL) {
        PyMem_Free(b);
        return NULL;
    }
    Py_INCREF(record_type);
    Py_INCREF(mode_names);
    Py_INCREF(status_names);
    Py_INCREF(owner);
    b->owner = owner;
    b->record_type = record_type;
    b->mode_names = mode_names;
    b->status_names = status_names;
    PyObject *capsule = PyCapsule_New(b, "bs_tick_binding", binding_free);
    if (capsule == NULL) {
        Py_DECREF(record_type);
        Py_DECREF(mode_names);
        Py_DECREF(status_names);
        Py_DECREF(owner);
        Py_DECREF(b->tau_copy);
        PyMem_Free(b);
        return NULL;
    }
    PyObject *function = PyCFunction_New(&step_def, capsule);
    Py_DECREF(capsule);
    return function;
}


/* records(step, address, count): the TickRecords of `count` consecutive bs_tick_record structs at
 * `address` (a buffer the caller owns), built as step() builds its record: the log of ticks run in C by
 * another loop (a compiled engine's). */
static PyObject *records(PyObject *self, PyObject *args) {
    PyObject *fn, *where;
    Py_ssize_t count;
    (void)self;
    if (!PyArg_ParseTuple(args, "OOn", &fn, &where, &count)) return NULL;
    if (!PyCFunction_Check(fn) || PyCFunction_GET_SELF(fn) == NULL ||
        !PyCapsule_IsValid(PyCFunction_GET_SELF(fn), "bs_tick_binding")) {
        PyErr_SetString(PyExc_TypeError, "records: the first argument must be a step function made by bind()");
        return NULL;
    }
    if (count < 0) {
        PyErr_Format(PyExc_ValueError, "records: count must be >= 0, got %zd", count);
        return NULL;
    }
    const binding *b = (const binding *)PyCapsule_GetPointer(PyCFunction_GET_SELF(fn), "bs_tick_binding");
    if (count == 0) return PyList_New(0);
    const double *base = (const double *)address(where, "the records");
    if (base == NULL) return NULL;
    PyObject *list = PyList_New(count);
    if (list == NULL) return NULL;
    for (Py_ssize_t k = 0; k < count; k++) {
        PyObject *record = make_record(b, base + k * b->n_record);
        if (record == NULL) {
            Py_DECREF(list);
            return NULL;
        }
        PyList_SET_ITEM(list, k, record);
    }
    return list;
}

static PyMethodDef methods[] = {
    {"bind", bind, METH_VARARGS,
     "bind(fn, state, inputs, tau, record, nq, n_act, n_record, spec, (info offsets..., invalid code), record_type, "
     "mode_names, "
     "status_names, tau_array, owner) -> step"},
    {"records", records, METH_VARARGS, "records(step, address, count) -> list of records (see the function)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_bs_tick_python",
                                    "The C tick called from Python without ctypes.", -1, methods};

PyMODINIT_FUNC PyInit__bs_tick_python(void) { return PyModule_Create(&module); }
