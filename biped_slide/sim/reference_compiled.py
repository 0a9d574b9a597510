"""The reference simulator's compiled backend: ``reference.c`` and generated model functions, bound by ``ctypes``.

:class:`CompiledReference` runs one control period of
:class:`~biped_slide.sim.reference.ReferenceSimulator` in a single foreign
call: the contact dynamics (sliding, sticking, flight), the impacts, the
semi-implicit Euler substeps with Baumgarte stabilisation, the terrain
query, the friction lookup and the fall checks.  ``reference.c`` is
hand-written and mirrors the Python backend line for line; it is compiled
together with the CasADi-generated C of three functions of the model:

* ``model_terms(q, v)``: the terms of Eq. (38) and the contact point's
  Jacobian and drift (:meth:`biped_slide.symbolic.SymbolicModel.model_terms_function`,
  the same function the controller's compiled provider calls);
* ``reference_kinematics(q)``: the foot sphere's centre and the positions
  of the joints that must stay above the ground (:func:`kinematics_function`);
* ``reference_push(q, select, point)``: the Jacobian of a point fixed to a
  joint's body, for an external force (:func:`push_function`).

Every output is bound to its buffer by name, never by position.  The
library is built on first use into the build cache (:mod:`biped_slide.build`)
under a folder named by the hash of all its sources and flags, and loaded
once per robot per process.  The structs the two sides share are defined
once here (:data:`CALL`, :data:`REF`, :data:`REF_LOOP`; with
:mod:`biped_slide.cstruct`): the build writes their C declarations into the
generated header ``bs_reference_layout.h`` beside ``reference.c``, and the
library's layout of each is checked against ``ctypes`` on loading.
"""

from __future__ import annotations

import ctypes
import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin

from biped_slide import build
from biped_slide.codegen import generate_sources
from biped_slide.conventions import PLANE
from biped_slide.cstruct import CHeader, CStruct, CTypedef, check_layout
from biped_slide.errors import BipedSlideError, CodegenError
from biped_slide.files import write_bytes_atomic
from biped_slide.model import N_BASE, BipedModel
from biped_slide.sim.native import HEADER, LOOP_FAULTS, LOOP_IO
from biped_slide.sim.native import LAYOUT as NATIVE_LAYOUT
from biped_slide.sim.terrain import Friction, Terrain
from biped_slide.symbolic import SymbolicModel
from biped_slide.terms import MODEL_FUNCTION

SOURCE = Path(__file__).with_name("reference.c")
#: Compiler flags: those of the term library, so that the shared ``model_terms`` gives the same bits.
CFLAGS: tuple[str, ...] = build.DEFAULT_CFLAGS
STEM = "bs_reference"
KINEMATICS_FUNCTION = "reference_kinematics"
PUSH_FUNCTION = "reference_push"
#: The model terms reference.c reads (by name).
TERMS_READ = ("D", "Cv", "G", "J_pc", "drift_pc")


def kinematics_function(symbolic: SymbolicModel) -> ca.Function:
    """``reference_kinematics(q)``: ``foot_centre`` [x, y] and ``joints`` (2 x n), paper plane, m.

    ``joints`` holds the origins of the joints after the base (Pinocchio
    joints N_BASE + 1, ...), the points the fall rule keeps above the ground.
    """
    model = symbolic.biped
    P = ca.SX(PLANE)
    foot = symbolic.bodies[model.foot_joint - 1]
    centre = P @ (foot.origin + foot.rotation @ ca.SX(model.foot_placement_translation))
    joints = ca.horzcat(*[P @ b.origin for b in symbolic.bodies[N_BASE:]])
    return ca.Function(
        KINEMATICS_FUNCTION, [symbolic.q], [ca.densify(centre), ca.densify(joints)], ["q"], ["foot_centre", "joints"]
    )


def push_function(symbolic: SymbolicModel) -> ca.Function:
    """``reference_push(q, select, point)``: ``position`` [x, y] and Jacobian ``J`` (2 x nq) of a body point.

    The point is ``point`` (3, m) in the frame of the joint that ``select``
    (one weight per Pinocchio joint 1, 2, ...; one-hot) picks; a one-hot
    weight selects exactly (x 1 and + 0 are exact in floating point).
    """
    bodies = symbolic.bodies
    select = ca.SX.sym("select", len(bodies))
    point = ca.SX.sym("point", 3)
    world = ca.SX.zeros(3)
    for k, b in enumerate(bodies):
        world += select[k] * (b.origin + b.rotation @ point)
    position = ca.SX(PLANE) @ world
    J = ca.jacobian(position, symbolic.q)
    return ca.Function(
        PUSH_FUNCTION,
        [symbolic.q, select, point],
        [ca.densify(position), ca.densify(J)],
        ["q", "select", "point"],
        ["position", "J"],
    )


# ------------------------------------------------------------------ the structs shared with reference.c
#: ``bs_int``: CasADi's ``casadi_int`` of the generated functions.
BS_INT = CTypedef("bs_int", "long long", "casadi_int")
#: ``bs_fn``: a generated function's entry point.
BS_FN = CTypedef("bs_fn", "int (*)(const double **arg, double **res, bs_int *iw, double *w, int mem)")

#: ``bs_call``: one generated function, its entry point and its argument, result and work arrays.
CALL = CStruct(
    "bs_call",
    [("fn", BS_FN), ("arg", "const double **"), ("res", "double **"), ("iw", "bs_int *"), ("w", "double *")],
    "One generated function: its entry point and its argument, result and work arrays.",
)

#: ``bs_ref``: everything one simulator holds (:class:`CompiledReference`).
REF = CStruct(
    "bs_ref",
    [
        # generated functions and the outputs read here (by name, set up in Python)
        ("terms", CALL, "model_terms(q, v)"), ("kin", CALL, "reference_kinematics(q)"),
        ("push", CALL, "reference_push(q, select, point)"),
        ("D", "const double *", "(nq x nq)"), ("Cv", "const double *", "(nq)"), ("G", "const double *", "(nq)"),
        ("J_pc", "const double *", "(2 x nq)"), ("drift_pc", "const double *", "(2)"),
        ("foot_centre", "const double *", "(2)"),
        ("joints", "const double *", "(2 x n_joints): the joints that must stay above ground"),
        ("push_J", "const double *", "(2 x nq): Jacobian of the pushed point"),
        # model and integration constants
        ("B", "const double *", "(nq x n_act) actuation matrix"),
        ("J_w", "const double *", "(nq) angular-velocity row of the calf"),
        ("h", "double"), ("kp", "double"), ("kd", "double"), ("r", "double"), ("impact_speed", "double"),
        ("dt", "double"), ("max_airborne", "double"),
        # terrain: n_seg straight pieces from (seg_x0, seg_z0) along (seg_dx, seg_dz) for seg_len; vertex x; slopes
        ("seg_x0", "const double *"), ("seg_z0", "const double *"), ("seg_dx", "const double *"),
        ("seg_dz", "const double *"), ("seg_len", "const double *"), ("vert_x", "const double *"),
        ("slope", "const double *"),
        # friction: mu = mean (kind 0) or mean + amplitude sin(2 pi s / wavelength + phase) (kind 1), with the arc
        # length s = fric_s0[k] + (x - fric_x[k]) * fric_stretch[k] on piece k of the friction's own terrain
        ("mu_mean", "double"), ("mu_amplitude", "double"), ("mu_wavelength", "double"), ("mu_phase", "double"),
        ("fric_x", "const double *"), ("fric_s0", "const double *"), ("fric_stretch", "const double *"),
        # sizes and switches
        ("nq", "int"), ("n_act", "int"), ("n_seg", "int"), ("n_fric", "int"), ("n_joints", "int"),
        ("substeps", "int"), ("theta_index", "int"), ("friction_kind", "int"), ("push_on", "int"),
        # contact state
        ("sticking", "int"), ("airborne", "int"), ("lifted", "int"), ("terms_valid", "int"), ("fall", "int"),
        ("direction", "double"), ("airborne_time", "double"), ("anchor", "double[2]"),
        # geometry of the current configuration: the sphere's centre, the nearest ground point, mu there
        ("c", "double[2]"), ("ground", "double[2]"), ("normal", "double[2]"), ("distance", "double"),
        ("mu", "double"), ("at_vertex", "int"),
        # state and inputs (caller's buffers)
        ("q", "double *", "(nq)"), ("v", "double *", "(nq)"), ("tau", "double *", "(n_act)"),
        ("force", "double *", "(2)"), ("push_force", "double *", "(2)"),
        ("work", "double *", "bs_ref_work_size(nq)"),
    ],
    "Everything one simulator holds: the generated functions and the outputs read (set up by name in\n"
    "Python), the model's and the integration's constants, the terrain (n_seg straight pieces from\n"
    "(seg_x0, seg_z0) along (seg_dx, seg_dz) for seg_len), the friction (mu = mu_mean, or mu_mean +\n"
    "mu_amplitude sin(2 pi s / mu_wavelength + mu_phase) with s = fric_s0[k] + (x - fric_x[k]) fric_stretch[k]\n"
    "on piece k of the friction's own terrain), the sizes and switches, the contact state, the geometry of\n"
    "the current configuration (the sphere's centre, the nearest ground point, mu there) and the caller's\n"
    "buffers.",
)  # fmt: skip

#: ``bs_ref_loop``: the closed loop of :meth:`CompiledReference.run`.
REF_LOOP = CStruct(
    "bs_ref_loop",
    [("io", LOOP_IO), ("t0", "double", "t = t0 + ticks dt (ReferenceSimulator.t)"), ("dt", "double"),
     ("ticks", "long", "ticks since the reset (in and out)")],
    "The closed loop of bs_ref_run.",
)  # fmt: skip

#: The structs shared with ``reference.c``: the declarations it includes, and the layout it is checked on.
LAYOUT = CHeader(
    "bs_reference_layout.h",
    (BS_INT, BS_FN, CALL, REF, REF_LOOP),
    doc="The structs reference.c shares with Python, and their layout functions (for that file only).",
    source="biped_slide.sim.reference_compiled",
    includes=(f'"{NATIVE_LAYOUT.name}"',),
    layouts=(LOOP_FAULTS, LOOP_IO, CALL, REF, REF_LOOP),
)

_Call, _Ref = CALL.ctypes(), REF.ctypes()
#: The ``ctypes`` class of :data:`REF_LOOP`.
Loop = REF_LOOP.ctypes()


# ------------------------------------------------------------------ the library
@dataclass
class ReferenceLibrary:
    """The loaded library of one robot and the generated functions it holds (by name)."""

    lib: ctypes.CDLL
    functions: dict[str, ca.Function]
    path: Path


_LIBRARIES: dict[tuple, ReferenceLibrary] = {}


def reference_functions(model: BipedModel) -> list[ca.Function]:
    """The generated functions compiled with ``reference.c``: model terms, kinematics, push Jacobian."""
    symbolic = SymbolicModel(model)
    return [symbolic.model_terms_function(), kinematics_function(symbolic), push_function(symbolic)]


def library(model: BipedModel, cache_dir: str | Path | None = None, cc: str | None = None) -> ReferenceLibrary:
    """The compiled library of ``model``, built into the cache on first use and loaded once per process.

    Raises
    ------
    CodegenError
        If there is no C compiler, the build fails or the library cannot be loaded.
    """
    key = (build.sha256(model.urdf_path.read_bytes()), model.foot_frame, model.foot_radius, str(cache_dir), cc)
    if key in _LIBRARIES:
        return _LIBRARIES[key]
    functions = reference_functions(model)
    sources = generate_sources(functions)
    hand = SOURCE.read_bytes()
    headers = {h.name: h.text().encode() for h in (NATIVE_LAYOUT, LAYOUT)}
    digest = build.cache_key([*sources.values(), hand, HEADER.read_bytes(), *headers.values()], CFLAGS)
    directory = (Path(cache_dir) if cache_dir is not None else build.default_cache_dir()) / f"{STEM}-{digest}"
    path = directory / build.shared_library_name(STEM)
    if not path.is_file():
        try:
            directory.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CodegenError(f"cannot create build cache {directory}: {exc.strerror or exc}") from None
        for name, data in sources.items():
            write_bytes_atomic(directory / name, data)
        write_bytes_atomic(directory / SOURCE.name, hand)
        for name, data in headers.items():  # the generated headers, found beside reference.c's copy
            write_bytes_atomic(directory / name, data)
        generated = next(name for name in sources if name.endswith(".c"))
        build.compile_shared(
            [SOURCE.name, generated], path, cwd=directory, cc=cc, cflags=CFLAGS, include_dirs=[HEADER.parent, "."]
        )
    lib = build.load_library(path)
    for shared in LAYOUT.layouts:
        check_layout(lib, shared, path)
    lib.bs_ref_work_size.argtypes = [ctypes.c_int]
    lib.bs_ref_work_size.restype = ctypes.c_int
    for name in ("bs_ref_reset", "bs_ref_step", "bs_ref_geometry"):
        getattr(lib, name).argtypes = [ctypes.c_void_p]
        getattr(lib, name).restype = ctypes.c_int
    lib.bs_ref_push_force.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.bs_ref_push_force.restype = ctypes.c_int
    lib.bs_ref_closest.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
    lib.bs_ref_closest.restype = None
    lib.bs_ref_height.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.bs_ref_height.restype = ctypes.c_double
    lib.bs_ref_run.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_long]
    lib.bs_ref_run.restype = ctypes.c_long
    out = ReferenceLibrary(lib, {fn.name(): fn for fn in functions}, path)
    _LIBRARIES[key] = out
    return out


class _Bound:
    """One generated function's argument, result and work arrays; inputs and outputs as NumPy buffers by name.

    ``inputs`` may pass a buffer for an input (the simulator's q and v), so
    that the function reads the state where the C step writes it.
    """

    def __init__(self, lib: ctypes.CDLL, fn: ca.Function, inputs: dict[str, np.ndarray] | None = None) -> None:
        name = fn.name()
        try:
            entry = getattr(lib, name)
            work = getattr(lib, f"{name}_work")
        except AttributeError:
            raise CodegenError(f"the reference library has no function {name!r}") from None
        sizes = [ctypes.c_longlong(0) for _ in range(4)]
        work.argtypes = [ctypes.POINTER(ctypes.c_longlong)] * 4
        work(*(ctypes.byref(s) for s in sizes))
        sz_arg, sz_res, sz_iw, sz_w = (int(s.value) for s in sizes)
        given = inputs or {}
        self.inputs = {}
        for i in range(fn.n_in()):
            buf = given.get(fn.name_in(i))
            self.inputs[fn.name_in(i)] = buf if buf is not None else np.zeros(fn.numel_in(i))
        self.outputs = {
            fn.name_out(i): np.zeros((fn.size1_out(i), fn.size2_out(i)), order="F") for i in range(fn.n_out())
        }
        self._arg = (ctypes.c_void_p * max(sz_arg, fn.n_in()))(*(b.ctypes.data for b in self.inputs.values()))
        self._res = (ctypes.c_void_p * max(sz_res, fn.n_out()))(*(b.ctypes.data for b in self.outputs.values()))
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1))
        entry.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        entry.restype = ctypes.c_int
        self.entry = entry
        self.call = _Call(
            ctypes.cast(entry, ctypes.c_void_p),
            ctypes.addressof(self._arg),
            ctypes.addressof(self._res),
            self._iw.ctypes.data,
            self._w.ctypes.data,
        )

    def __call__(self) -> dict[str, np.ndarray]:
        """Evaluate on the current inputs; the outputs by name."""
        if self.entry(self.call.arg, self.call.res, self.call.iw, self.call.w, 0) != 0:
            raise CodegenError(f"{self.entry.__name__} returned an error")
        return self.outputs


def _f64(values: object) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=float)


class CompiledReference:
    """One simulator's C state and buffers (see :class:`~biped_slide.sim.reference.ReferenceSimulator`).

    Parameters
    ----------
    model : BipedModel
        The robot.
    terrain : Terrain
        The ground profile.
    mu : float or tuple of (Friction, Terrain)
        The constant coefficient, or ``(friction, terrain)``: mu(s) of a
        :class:`~biped_slide.sim.terrain.Friction` along that terrain's arc
        length (what :class:`~biped_slide.sim.terrain.FrictionAlong` holds).
    dt, substeps, kp, kd, max_airborne, impact_speed
        As in the simulator (``kp = 1 / baumgarte^2``, ``kd = 2 / baumgarte``).

    Attributes
    ----------
    q, v, force : numpy.ndarray
        The state and the last substep's contact force: the buffers the C code writes.
    s : ctypes.Structure
        The struct (:data:`REF`: contact phase, geometry, mu, fall code ...).
    """

    def __init__(
        self,
        model: BipedModel,
        terrain: Terrain,
        mu: float | tuple[Friction, Terrain],
        *,
        dt: float,
        substeps: int,
        kp: float,
        kd: float,
        max_airborne: float,
        impact_speed: float,
        cache_dir: str | Path | None = None,
    ) -> None:
        ref = library(model, cache_dir)
        self._lib = ref.lib
        nq = model.nq
        self.q = np.zeros(nq)
        self.v = np.zeros(nq)
        self.force = np.zeros(2)
        self.tau = np.zeros(len(model.actuated))
        self.push_force = np.zeros(2)
        fns = ref.functions
        self.terms = _Bound(self._lib, fns[MODEL_FUNCTION], {"q": self.q, "v": self.v})
        self.kinematics = _Bound(self._lib, fns[KINEMATICS_FUNCTION], {"q": self.q})
        self.push = _Bound(self._lib, fns[PUSH_FUNCTION], {"q": self.q})
        # the calf's angular-velocity row, from the generated terms at q = 0 as the Python backend does
        t0 = self.terms()
        r = model.foot_radius
        self.J_w = _f64((t0["J"][0] - t0["J_pc"][0]) / r if r > 0 else np.zeros(nq))
        self.B = np.asfortranarray(model.actuation_matrix(), dtype=float)
        v = terrain.vertices
        d = np.diff(v, axis=0)
        lengths = np.hypot(d[:, 0], d[:, 1])
        dirs = d / lengths[:, None]
        self._terrain = {
            "seg_x0": _f64(v[:-1, 0]), "seg_z0": _f64(v[:-1, 1]), "seg_dx": _f64(dirs[:, 0]),
            "seg_dz": _f64(dirs[:, 1]), "seg_len": _f64(lengths), "vert_x": _f64(v[:, 0]),
            "slope": _f64(terrain.slopes),
        }  # fmt: skip
        if isinstance(mu, tuple):
            friction, along = mu
            fx = along.vertices[:, 0]
            self._friction = {
                "fric_x": _f64(fx),
                "fric_s0": _f64([along.arc_length(float(x)) for x in fx]),
                "fric_stretch": _f64([math.hypot(1.0, float(k)) for k in along.slopes]),
            }
            kind, mean, amplitude = 1, friction.mean, friction.amplitude
            wavelength, phase, n_fric = friction.wavelength, friction.phase, len(along.slopes)
        else:
            self._friction = {"fric_x": _f64([0.0, 1.0]), "fric_s0": _f64([0.0, 0.0]), "fric_stretch": _f64([1.0])}
            kind, mean, amplitude, wavelength, phase, n_fric = 0, float(mu), 0.0, 1.0, 0.0, 1
        self.work = np.zeros(self._lib.bs_ref_work_size(nq))
        self._closest_out = np.zeros(7)
        self._push_out = np.zeros(nq)
        s = _Ref()
        s.terms, s.kin, s.push = self.terms.call, self.kinematics.call, self.push.call
        for name in TERMS_READ:
            setattr(s, name, self.terms.outputs[name].ctypes.data)
        s.foot_centre = self.kinematics.outputs["foot_centre"].ctypes.data
        s.joints = self.kinematics.outputs["joints"].ctypes.data
        s.push_J = self.push.outputs["J"].ctypes.data
        s.B, s.J_w = self.B.ctypes.data, self.J_w.ctypes.data
        s.h, s.kp, s.kd, s.r = dt / substeps, kp, kd, r
        s.impact_speed, s.dt, s.max_airborne = impact_speed, dt, max_airborne
        for name, arr in {**self._terrain, **self._friction}.items():
            setattr(s, name, arr.ctypes.data)
        s.mu_mean, s.mu_amplitude, s.mu_wavelength, s.mu_phase = mean, amplitude, wavelength, phase
        s.nq, s.n_act, s.n_seg, s.n_fric = nq, len(self.tau), len(lengths), n_fric
        s.n_joints = self.kinematics.outputs["joints"].shape[1]
        s.substeps, s.theta_index, s.friction_kind, s.push_on = substeps, N_BASE, kind, 0
        s.direction = 1.0
        s.q, s.v, s.tau, s.force = self.q.ctypes.data, self.v.ctypes.data, self.tau.ctypes.data, self.force.ctypes.data
        s.push_force, s.work = self.push_force.ctypes.data, self.work.ctypes.data
        self.s = s
        self._ptr = ctypes.addressof(s)
        self._step = self._lib.bs_ref_step
        self.n_joints = int(s.n_joints)
        if self._lib.bs_ref_geometry(self._ptr) != 0:
            raise CodegenError("reference_kinematics returned an error")

    def reset(self, q: np.ndarray, v: np.ndarray) -> None:
        """Start at (q, v) (checked by the caller): geometry, contact phase, no force."""
        self.q[:] = q
        self.v[:] = v
        if self._lib.bs_ref_reset(self._ptr) != 0:
            raise CodegenError("a generated function of the reference library returned an error")

    def step(self) -> int:
        """One control period under the torques in :attr:`tau`; the C return code (0, 1 non-finite torque, -1)."""
        return self._step(self._ptr)

    def run(self, loop: Loop, n: int) -> int:
        """``bs_ref_run``: at most ``n`` ticks of ``loop``'s C controller and this step; the ticks run.

        Raises
        ------
        BipedSlideError
            For a torque that is not finite, or a contact system the step could not solve.
        """
        done = int(self._lib.bs_ref_run(self._ptr, ctypes.byref(loop), n))
        if done == -1:
            raise BipedSlideError(f"the reference loop in C was given a torque that is not finite: {self.tau.tolist()}")
        if done < 0:
            raise BipedSlideError(f"the contact system is singular in the reference loop in C (q = {self.q.tolist()})")
        return done

    def set_push(self, joint: int, point_in_joint: np.ndarray, force: np.ndarray) -> None:
        """A force ``force`` [F_x, F_y] (N) at ``point_in_joint`` (m, joint frame) of Pinocchio joint ``joint``."""
        select = self.push.inputs["select"]
        select[:] = 0.0
        select[joint - 1] = 1.0
        self.push.inputs["point"][:] = point_in_joint
        self.push_force[:] = force
        self.s.push_on = 1

    def clear_push(self) -> None:
        """No external force."""
        self.s.push_on = 0
        self.push_force[:] = 0.0

    def push_generalized_force(self) -> np.ndarray:
        """J_p(q)^T f of the push at the current q (zeros without one)."""
        if not self.s.push_on:
            return np.zeros_like(self.q)
        if self._lib.bs_ref_push_force(self._ptr, self._push_out.ctypes.data) != 0:
            raise CodegenError("reference_push returned an error")
        return self._push_out.copy()

    def closest(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, bool, float]:
        """The C terrain query at c: (point, normal, distance, at_vertex, mu at c_x)."""
        cc = _f64(c)
        out = self._closest_out
        self._lib.bs_ref_closest(self._ptr, cc.ctypes.data, out.ctypes.data)
        return out[:2].copy(), out[2:4].copy(), float(out[4]), bool(out[5]), float(out[6])

    def height(self, x: float) -> float:
        """The C terrain height at x."""
        return float(self._lib.bs_ref_height(self._ptr, float(x)))


def joint_of_link(model: BipedModel, link: str) -> tuple[int, int, pin.SE3]:
    """(frame id, parent joint, placement in that joint) of the link named ``link`` (a body moved by a joint).

    Raises
    ------
    BipedSlideError
        Naming the link and the robot's links, if it has no such link.
    """
    m = model.model
    names = [f.name for f in m.frames if f.type == pin.FrameType.BODY and f.parentJoint > 0]
    if link not in names:
        raise BipedSlideError(f"no link {link!r} moved by a joint; the robot's links are {names}")
    fid = m.getFrameId(link, pin.FrameType.BODY)
    frame = m.frames[fid]
    return fid, int(frame.parentJoint), frame.placement
