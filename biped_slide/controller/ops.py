"""The arithmetic the control law is written in: one law, evaluated on numbers or traced into C.

Every stage of the controller's tick (the friction estimate, the mode
switch, the ground estimate, the stopping plan, the reversal blend, the
slope preview, the torso recovery, the saturated PD, the landing law) is a
Python function written once against an :class:`Ops` argument ``o``:

* with :data:`FLOAT` (the default) it runs on Python floats, exactly as
  plain Python would: ``o.where(c, a, b)`` evaluates only the branch it
  takes, so a branch may divide by zero or take the root of a negative
  number where the other is chosen;
* with :data:`SYMBOLIC` it runs on CasADi SX expressions, and the same
  function becomes an expression graph that
  :mod:`biped_slide.controller.law_codegen` generates as C, the C tick's
  law.  Both branches of ``o.where`` are traced and joined with CasADi's
  ``if_else``, so the unused one's value (inf, NaN) never reaches the result.

The rules that make a function traceable are few: no ``if``, ``and``,
``or``, ``not``, ``min``, ``max``, ``abs`` or ``math`` call on a value that
depends on a state, an input or a parameter; use ``o.where``, ``o.and_``,
``o.or_``, ``o.not_``, ``o.min``, ``o.max``, ``o.abs``, ``o.sqrt`` and ``o.bisect`` (a fixed number of
halvings) ...
instead.  Python ``if`` stays fine on what is fixed when the law is built
(a robot's size, which equation a mode runs).  ``o.min`` and ``o.max`` are
Python's ``min`` and ``max`` (the first argument unless the second is
smaller, or larger), not C's ``fmin``, so a NaN passes as it does in Python.
The state a stage keeps is passed in and returned, never mutated, so a
traced stage has its state as inputs and outputs.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

__all__ = ["FLOAT", "SYMBOLIC", "FloatOps", "Ops", "SymbolicOps"]


def _value(x: Any) -> Any:
    """A branch of ``where``: a zero-argument callable is called, anything else is the value."""
    return x() if callable(x) and not isinstance(x, (ca.SX, ca.MX, ca.DM)) else x


class Ops:
    """The operations a stage of the law may use on values that change (see the module docstring)."""

    #: True when the values are CasADi expressions (the law is being traced).
    symbolic = False
    inf = math.inf
    pi = math.pi


class FloatOps(Ops):
    """The law on Python floats: each operation is the plain Python one."""

    symbolic = False

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        """``a`` if ``cond`` else ``b``; a zero-argument callable branch is evaluated only when taken."""
        x = a if cond else b
        return x() if callable(x) else x

    @staticmethod
    def pick(index: Any, options: Sequence[Any]) -> Any:
        """``options[index]`` for an integral ``index`` (a mode's code)."""
        return options[int(index)]

    @staticmethod
    def and_(a: Any, b: Any) -> Any:
        return a and b

    @staticmethod
    def or_(a: Any, b: Any) -> Any:
        return a or b

    @staticmethod
    def not_(a: Any) -> bool:
        return not a

    @staticmethod
    def flag(a: Any) -> float:
        """A condition as the number 1.0 or 0.0 (to keep it in a state)."""
        return 1.0 if a else 0.0

    @staticmethod
    def truth(a: Any) -> bool:
        """A number kept in a state (1.0 or 0.0) as a condition."""
        return a != 0.0

    #: Python's ``min`` and ``max`` of two: the first unless the second is smaller (larger).
    min = staticmethod(min)
    max = staticmethod(max)

    @staticmethod
    def clamp(x: Any, low: Any, high: Any) -> Any:
        """``low`` if x < low, ``high`` if x > high, else x (Eq. 26; NaN passes through)."""
        return low if x < low else high if x > high else x

    abs = staticmethod(abs)
    sqrt = staticmethod(math.sqrt)
    exp = staticmethod(math.exp)
    atan = staticmethod(math.atan)
    tan = staticmethod(math.tan)
    copysign = staticmethod(math.copysign)
    isfinite = staticmethod(math.isfinite)
    isinf = staticmethod(math.isinf)

    @staticmethod
    def sign(x: Any) -> float:
        """1.0 for x > 0, else -1.0."""
        return 1.0 if x > 0.0 else -1.0

    @staticmethod
    def bisect(below: Callable[[Any], Any], low: Any, high: Any, steps: int) -> tuple[Any, Any]:
        """``steps`` halvings of [low, high]: the midpoint becomes ``low`` where ``below(mid)``, else ``high``."""
        for _ in range(steps):
            mid = 0.5 * (low + high)
            if below(mid):
                low = mid
            else:
                high = mid
        return low, high

    @staticmethod
    def dot(a: Any, b: Any) -> float:
        """The dot product of two vectors (arrays or sequences) as a float."""
        return float(np.dot(a, b))

    @staticmethod
    def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
        """A^-1 b (NaN for a singular A)."""
        try:
            return np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            return np.full(np.shape(b), math.nan)

    @staticmethod
    def all_finite(x: Any) -> bool:
        return bool(np.isfinite(x).all())

    @staticmethod
    def vector(items: Sequence[Any]) -> np.ndarray:
        """A vector of scalars."""
        return np.array(items, dtype=float)

    @staticmethod
    def column(x: Any) -> np.ndarray:
        """A vector as a column (n x 1)."""
        return np.reshape(np.asarray(x, dtype=float), (-1, 1))

    @staticmethod
    def row(x: Any) -> np.ndarray:
        """A vector as a row (1 x n)."""
        return np.reshape(np.asarray(x, dtype=float), (1, -1))

    @staticmethod
    def hcat(blocks: Sequence[Any]) -> np.ndarray:
        return np.hstack(blocks)

    @staticmethod
    def vcat(blocks: Sequence[Any]) -> np.ndarray:
        return np.vstack(blocks)

    @staticmethod
    def trace(M: np.ndarray) -> float:
        return float(np.trace(M))

    @staticmethod
    def eye(n: int) -> np.ndarray:
        return np.eye(n)


class SymbolicOps(Ops):
    """The law on CasADi SX expressions: the same operations, traced."""

    symbolic = True

    @staticmethod
    def where(cond: Any, a: Any, b: Any) -> Any:
        if isinstance(cond, (bool, np.bool_)):  # fixed when the law is built
            return _value(a) if cond else _value(b)
        return merge(cond, _value(a), _value(b))

    @staticmethod
    def pick(index: Any, options: Sequence[Any]) -> Any:
        if isinstance(index, (int, np.integer)):
            return options[int(index)]
        out = options[-1]
        for k in range(len(options) - 2, -1, -1):
            out = merge(index == k, options[k], out)
        return out

    @staticmethod
    def and_(a: Any, b: Any) -> Any:
        if isinstance(a, (bool, np.bool_)) and isinstance(b, (bool, np.bool_)):
            return bool(a) and bool(b)
        if isinstance(a, (bool, np.bool_)):
            return b if a else False
        if isinstance(b, (bool, np.bool_)):
            return a if b else False
        return ca.logic_and(a, b)

    @staticmethod
    def or_(a: Any, b: Any) -> Any:
        if isinstance(a, (bool, np.bool_)) and isinstance(b, (bool, np.bool_)):
            return bool(a) or bool(b)
        if isinstance(a, (bool, np.bool_)):
            return True if a else b
        if isinstance(b, (bool, np.bool_)):
            return True if b else a
        return ca.logic_or(a, b)

    @staticmethod
    def not_(a: Any) -> Any:
        if isinstance(a, (bool, np.bool_)):
            return not a
        return ca.logic_not(a)

    @staticmethod
    def flag(a: Any) -> Any:
        if isinstance(a, (bool, np.bool_)):
            return 1.0 if a else 0.0
        return ca.if_else(a, 1.0, 0.0)

    @staticmethod
    def truth(a: Any) -> Any:
        return a != 0.0

    @staticmethod
    def min(a: Any, b: Any) -> Any:
        return ca.if_else(b < a, b, a)

    @staticmethod
    def max(a: Any, b: Any) -> Any:
        return ca.if_else(b > a, b, a)

    @staticmethod
    def clamp(x: Any, low: Any, high: Any) -> Any:
        return ca.if_else(x < low, low, ca.if_else(x > high, high, x))

    abs = staticmethod(ca.fabs)
    sqrt = staticmethod(ca.sqrt)
    exp = staticmethod(ca.exp)
    atan = staticmethod(ca.atan)
    tan = staticmethod(ca.tan)

    @staticmethod
    def copysign(x: Any, y: Any) -> Any:
        return ca.copysign(x, y)

    @staticmethod
    def isfinite(x: Any) -> Any:
        return ca.fabs(x) < ca.inf

    @staticmethod
    def isinf(x: Any) -> Any:
        return ca.fabs(x) == ca.inf

    @staticmethod
    def sign(x: Any) -> Any:
        return ca.if_else(x > 0.0, 1.0, -1.0)

    @staticmethod
    def bisect(below: Callable[[Any], Any], low: Any, high: Any, steps: int) -> tuple[Any, Any]:
        for _ in range(steps):
            mid = 0.5 * (low + high)
            low, high = merge(below(mid), (mid, high), (low, mid))
        return low, high

    @staticmethod
    def dot(a: Any, b: Any) -> Any:
        out = 0.0
        for x, y in zip(_elements(a), _elements(b), strict=True):
            out = out + x * y
        return out

    @staticmethod
    def solve(A: Any, b: Any) -> Any:
        return ca.solve(ca.SX(A), ca.SX(b))

    @staticmethod
    def all_finite(x: Any) -> Any:
        out: Any = True
        for e in _elements(x):
            out = SymbolicOps.and_(out, SymbolicOps.isfinite(e))
        return out

    @staticmethod
    def vector(items: Sequence[Any]) -> Any:
        return ca.vertcat(*items)

    @staticmethod
    def column(x: Any) -> Any:
        x = _sx(x)
        return ca.reshape(x, x.numel(), 1)

    @staticmethod
    def row(x: Any) -> Any:
        x = _sx(x)
        return ca.reshape(x, 1, x.numel())

    @staticmethod
    def hcat(blocks: Sequence[Any]) -> Any:
        return ca.horzcat(*[_sx(b) for b in blocks])

    @staticmethod
    def vcat(blocks: Sequence[Any]) -> Any:
        return ca.vertcat(*[_sx(b) for b in blocks])

    @staticmethod
    def trace(M: Any) -> Any:
        return ca.trace(M)

    @staticmethod
    def eye(n: int) -> Any:
        return ca.SX.eye(n)


def _sx(x: Any) -> ca.SX:
    """A value as an SX matrix: an SX as it is, a sequence of scalars as a column, an array as a constant."""
    if isinstance(x, ca.SX):
        return x
    if isinstance(x, (tuple, list)):
        return ca.vertcat(*[e if isinstance(e, ca.SX) else ca.SX(float(e)) for e in x])
    return ca.SX(ca.DM(np.asarray(x, dtype=float)))


def _elements(x: Any) -> list:
    """The scalars of a vector: an SX column's elements, a sequence's items."""
    if isinstance(x, ca.SX):
        return [x[k] for k in range(x.numel())]
    return list(x)


def merge(cond: Any, a: Any, b: Any) -> Any:
    """``if_else(cond, a, b)`` over matching structures: scalars, tuples, lists, dataclasses, SX matrices."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        values = {f.name: merge(cond, getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)}
        return dataclasses.replace(a, **values)
    if isinstance(a, tuple) and hasattr(a, "_fields"):  # a NamedTuple
        return type(a)(*(merge(cond, x, y) for x, y in zip(a, b, strict=True)))
    if isinstance(a, (tuple, list)):
        return type(a)(merge(cond, x, y) for x, y in zip(a, b, strict=True))
    if a is b:
        return a
    if isinstance(a, (bool, np.bool_)):
        a = 1.0 if a else 0.0
    if isinstance(b, (bool, np.bool_)):
        b = 1.0 if b else 0.0
    return ca.if_else(cond, a, b)


#: The law on Python floats.
FLOAT = FloatOps()
#: The law traced on CasADi SX expressions.
SYMBOLIC = SymbolicOps()

