"""The three providers of the per-tick terms: Pinocchio/NumPy, in-process CasADi, compiled C.

Each fills the named records of :mod:`biped_slide.terms`
(:class:`~biped_slide.terms.ModelTerms`, :class:`~biped_slide.terms.EquationTerms`)
and nothing outside a provider reads a term by its position:

* :class:`PinocchioProvider`: the model's terms from Pinocchio's algorithms
  (:meth:`BipedModel.terms`), an equation's from its NumPy twin
  (``ConvergenceEquation.numeric``), written from Pinocchio's quantities
  independently of the CasADi derivation;
* :class:`LibraryProvider` over a :class:`~biped_slide.codegen.TermLibrary`:
  the generated functions, compiled C called through ``ctypes`` (kind
  ``"compiled"``) or in-process ``casadi.Function`` (kind ``"casadi"``).

The compiled provider allocates nothing per call: it returns the same
record every time, its arrays views of the library's output buffers and its
scalars read from them when accessed, so a record is valid until the next
call of the same function.  :func:`casadi_provider` and :func:`compiled_provider` build the
last two from a model and its equations.  ``tests/test_providers.py`` runs
every term of every provider against the others at seeded random states.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import fields
from pathlib import Path

import numpy as np

from biped_slide.codegen import TermLibrary, load_terms
from biped_slide.convergence import ConvergenceEquation
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.terms import (
    MODEL_FUNCTION,
    EquationTerms,
    ModelTerms,
    equation_function_name,
    term_shape,
)


class PinocchioProvider:
    """Terms from Pinocchio and NumPy (the independent twin of the generated code).

    Parameters
    ----------
    model : BipedModel
        The robot.
    equations : sequence of ConvergenceEquation
        Equations whose NumPy twins (``numeric``) this provider evaluates;
        those without one are not offered.
    """

    kind = "pinocchio"

    def __init__(self, model: BipedModel, equations: Sequence[ConvergenceEquation] = ()) -> None:
        self.model = model
        self._equations = {eq.name: eq for eq in equations if eq.numeric is not None}

    @property
    def equations(self) -> tuple[str, ...]:
        """Names of the equations with a NumPy twin."""
        return tuple(self._equations)

    def model_terms(self, q: np.ndarray, v: np.ndarray) -> ModelTerms:
        """Every model term at (q, qd), from Pinocchio."""
        return self.model.terms(q, v)

    def equation(self, name: str) -> _TwinEvaluator:
        """The NumPy twin of equation ``name``."""
        try:
            eq = self._equations[name]
        except KeyError:
            raise BipedSlideError(
                f"no NumPy twin for equation {name!r}; the Pinocchio provider has {sorted(self._equations)}"
            ) from None
        return _TwinEvaluator(self.model, eq)


class _TwinEvaluator:
    def __init__(self, model: BipedModel, equation: ConvergenceEquation) -> None:
        self.model = model
        self.name = equation.name
        self.parameters = equation.parameter_names
        self._equation = equation

    def __call__(self, qp: np.ndarray, dqp: np.ndarray, params: dict[str, float] | None = None) -> EquationTerms:
        values = _checked_params(self.name, self.parameters, params)
        return self._equation.numeric(self.model, np.asarray(qp, float), np.asarray(dqp, float), values)


def _checked_params(name: str, expected: tuple[str, ...], params: dict[str, float] | None) -> dict[str, float]:
    params = params or {}
    if set(params) != set(expected):
        raise BipedSlideError(f"equation {name!r} takes the parameters {list(expected)}, got {sorted(params)}")
    return params


def _shaped(buffer: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """A view of a generated function's (column-major) output buffer in the term's shape."""
    return buffer.reshape(shape, order="F") if shape else buffer


def _buffer_backed(cls: type, scalars: tuple[str, ...]) -> type:
    """A subclass of the record ``cls`` whose scalar fields read the generated function's (1, 1) output buffers.

    The compiled provider's record then needs no work per call: its arrays
    are views of the output buffers and its scalars are read when accessed.
    """

    def reader(name: str) -> property:
        return property(lambda self: self._buffers[name].item(), doc=f"{name}, read from the output buffer")

    return type(f"Compiled{cls.__name__}", (cls,), {name: reader(name) for name in scalars})


class _Binding:
    """Maps one generated function's outputs, by name, onto the fields of a terms record."""

    def __init__(self, cls: type, function, nq: int, n_posture: int) -> None:
        self.cls = cls
        self.function = function
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in function.output_names]
        if missing:
            raise BipedSlideError(f"generated function {function.name!r} lacks the term(s) {missing}")
        self.shapes = {n: term_shape(cls, n, nq, n_posture) for n in names}
        self.record = None
        if function.compiled:  # one record for every call: array views and buffer-backed scalars
            scalars = tuple(n for n, shape in self.shapes.items() if shape == ())
            rec = object.__new__(_buffer_backed(cls, scalars))
            rec.__dict__.update(
                {n: _shaped(function.named[n], shape) for n, shape in self.shapes.items() if shape != ()}
            )
            rec._buffers = {n: function.named[n] for n in scalars}
            self.record = rec

    def new_record(self, named: dict[str, np.ndarray]):
        """A record of its own from a call's outputs (the in-process CasADi functions)."""
        values = {}
        for name, shape in self.shapes.items():
            buf = named[name]
            values[name] = buf.item() if shape == () else _shaped(buf, shape)
        return self.cls(**values)


class LibraryProvider:
    """Terms from the generated functions of a :class:`~biped_slide.codegen.TermLibrary`.

    Parameters
    ----------
    library : TermLibrary
        Holds ``model_terms`` and one ``<equation>_terms`` per equation
        (compiled or in-process).
    model : BipedModel
        The robot the library was generated for (its sizes).
    equations : sequence of ConvergenceEquation
        The equations in the library (their parameter names).
    """

    def __init__(self, library: TermLibrary, model: BipedModel, equations: Sequence[ConvergenceEquation]) -> None:
        self.library = library
        self.kind = "compiled" if library.compiled else "casadi"
        self.model = model
        nq, npost = model.nq, model.n_posture
        self._model = _Binding(ModelTerms, library[MODEL_FUNCTION], nq, npost)
        self._q, self._v = self._model.function.inputs
        self._model_call = self._model.function.call_raw
        self._evaluators = {
            eq.name: _LibraryEvaluator(eq, _Binding(EquationTerms, library[equation_function_name(eq.name)], nq, npost))
            for eq in equations
        }

    @property
    def equations(self) -> tuple[str, ...]:
        """Names of the equations in the library."""
        return tuple(self._evaluators)

    def model_terms(self, q: np.ndarray, v: np.ndarray) -> ModelTerms:
        """Every model term at (q, qd): one call of ``model_terms``."""
        self._q[:] = q
        self._v[:] = v
        named = self._model_call()
        record = self._model.record
        return record if record is not None else self._model.new_record(named)

    def equation(self, name: str) -> _LibraryEvaluator:
        """The evaluator of equation ``name``."""
        try:
            return self._evaluators[name]
        except KeyError:
            raise BipedSlideError(
                f"no equation {name!r} in the term library; it has {sorted(self._evaluators)}"
            ) from None


class _LibraryEvaluator:
    def __init__(self, equation: ConvergenceEquation, binding: _Binding) -> None:
        self.name = equation.name
        self.parameters = equation.parameter_names
        self._binding = binding
        inputs = binding.function.inputs
        self._qp, self._dqp = inputs[0], inputs[1]
        self._slots = tuple(zip(self.parameters, inputs[2:], strict=True))
        self._call = binding.function.call_raw
        self._record = binding.record

    def __call__(self, qp: np.ndarray, dqp: np.ndarray, params: dict[str, float] | None = None) -> EquationTerms:
        self._qp[:] = qp
        self._dqp[:] = dqp
        if self._slots or params:
            if params is None or len(params) != len(self._slots):
                _checked_params(self.name, self.parameters, params)
            try:
                for key, slot in self._slots:
                    slot[0] = params[key]
            except KeyError:
                _checked_params(self.name, self.parameters, params)
        named = self._call()
        record = self._record
        return record if record is not None else self._binding.new_record(named)


def compiled_provider(
    model: BipedModel,
    equations: Sequence[ConvergenceEquation],
    *,
    cache_dir: str | Path | None = None,
    prefer_compiled: bool = True,
) -> LibraryProvider:
    """The generated terms of ``model`` and ``equations``, compiled into the build cache (CasADi without a compiler)."""
    library = load_terms(model, equations, cache_dir=cache_dir, prefer_compiled=prefer_compiled)
    return LibraryProvider(library, model, equations)


def casadi_provider(model: BipedModel, equations: Sequence[ConvergenceEquation]) -> LibraryProvider:
    """The generated terms of ``model`` and ``equations`` as in-process ``casadi.Function`` calls."""
    return compiled_provider(model, equations, prefer_compiled=False)
