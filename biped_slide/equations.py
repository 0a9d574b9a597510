"""Which convergence equation each mode runs: shipped names and researchers' references, verified before use.

The controller parameters name the equations (``sliding.equation``,
``standing.equation``): ``sliding`` and ``standing`` are the paper's
(Eqs. 10-12 and 18-20, :mod:`biped_slide.convergence`); anything else is a
reference ``module:attribute`` or ``path/to/file.py:attribute``
(:mod:`biped_slide.references`) to a :class:`ConvergenceEquation` or to a
factory that takes the :class:`PostureSymbols` and returns one.

:func:`resolve_mode_equations` builds both and refuses, with one line that
names the key, an equation that cannot be imported, is not a
``ConvergenceEquation``, holds under the wrong contact (the sliding mode needs
``Contact.SLIDING``, the standing mode ``Contact.STANDING``), or fails the
identity dE/dt = U P (Eq. 1) beyond the tolerance at seeded random states.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass

from biped_slide.config import ControllerConfig
from biped_slide.convergence import (
    Contact,
    ConvergenceEquation,
    PostureSymbols,
    sliding_equation,
    standing_equation,
)
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.references import is_reference, load_object
from biped_slide.symbolic import SymbolicModel

#: The shipped equations by name.
SHIPPED: dict[str, Callable[[PostureSymbols], ConvergenceEquation]] = {
    "sliding": sliding_equation,
    "standing": standing_equation,
}
#: The contact each role's equation must hold under.
ROLE_CONTACT = {"sliding": Contact.SLIDING, "standing": Contact.STANDING}
#: Random states of the identity check of a researcher's equation, and its relative tolerance.
VERIFY_STATES = 100
VERIFY_TOLERANCE = 1e-9


class EquationError(BipedSlideError):
    """An equation that cannot drive the robot: not importable, not an equation, or not satisfying Eq. (1)."""


@dataclass(frozen=True)
class ModeEquations:
    """The equation of each role: ``sliding`` (the sliding mode) and ``standing`` (stopping and standing)."""

    sliding: ConvergenceEquation
    standing: ConvergenceEquation

    def role(self, name: str) -> ConvergenceEquation:
        """The equation of role ``sliding`` or ``standing``."""
        return self.sliding if name == "sliding" else self.standing

    def unique(self) -> list[ConvergenceEquation]:
        """Both equations, once each (the same object may serve both roles)."""
        return [self.sliding] if self.standing is self.sliding else [self.sliding, self.standing]


def equation_from_reference(reference: str, symbols: PostureSymbols, key: str) -> ConvergenceEquation:
    """The equation a config names: a shipped name, or a reference to an equation or a factory of one."""
    text = reference.strip()
    if text in SHIPPED:
        return SHIPPED[text](symbols)
    if not is_reference(text):
        raise EquationError(
            f"{key}: unknown equation {reference!r}; the shipped ones are {sorted(SHIPPED)}, "
            "or give 'module:attribute' or 'file.py:attribute'"
        )
    try:
        obj = load_object(text, key)
    except BipedSlideError as exc:
        raise EquationError(str(exc)) from None
    if not isinstance(obj, ConvergenceEquation) and callable(obj):
        try:
            obj = obj(symbols)
        except BipedSlideError as exc:
            raise EquationError(f"{key}: the factory {reference!r} refused the posture symbols: {exc}") from None
        except Exception as exc:
            raise EquationError(f"{key}: the factory {reference!r} raised {type(exc).__name__}: {exc}") from None
    if not isinstance(obj, ConvergenceEquation):
        raise EquationError(
            f"{key}: {reference!r} is a {type(obj).__name__}, not a ConvergenceEquation or a factory of one"
        )
    if obj.symbols.n != symbols.n:
        raise EquationError(
            f"{key}: {reference!r} is written for {obj.symbols.n} posture coordinates, the robot has {symbols.n}"
        )
    return obj


#: (reference, role, the robot's URDF bytes' hash, foot radius, parameters) of the equations verified here.
_VERIFIED: set[tuple] = set()


def verification_ranges(equation: ConvergenceEquation, values: dict[str, float]) -> dict[str, tuple[float, float]]:
    """The sampling range of each parameter in :meth:`ConvergenceEquation.verify`: the configured value where
    the config gives one (``sliding.parameters`` ...), the default range for the friction coefficient."""
    return {name: (float(values[name]), float(values[name])) for name in equation.parameters if name in values}


def _check(
    equation: ConvergenceEquation, model: BipedModel, role: str, key: str, reference: str, values: dict[str, float]
) -> None:
    want = ROLE_CONTACT[role]
    if equation.contact is not want:
        raise EquationError(
            f"{key}: {reference!r} holds under the {equation.contact.value} contact; the {role} mode needs {want.value}"
        )
    robot = hashlib.sha256(model.urdf_path.read_bytes()).hexdigest()
    done = (reference, role, robot, model.foot_radius, tuple(sorted(values.items())))
    if done in _VERIFIED:  # the same equation for the same robot: verified once per process
        return
    ranges = verification_ranges(equation, values)
    report = equation.verify(model, n_states=VERIFY_STATES, seed=0, tolerance=VERIFY_TOLERANCE, params=ranges)
    if not report.passed:
        raise EquationError(
            f"{key}: {reference!r} fails dE/dt = U P (Eq. 1): max relative residual {report.max_residual:.3e} "
            f"> {VERIFY_TOLERANCE:.0e} at {report.n_states} random states"
        )
    _VERIFIED.add(done)


def names_other_equations(config: ControllerConfig) -> bool:
    """True unless ``sliding.equation`` and ``standing.equation`` name the paper's own for their roles."""
    return any(getattr(config, role).equation.strip() != role for role in ("sliding", "standing"))


def resolve_mode_equations(
    config: ControllerConfig, model: BipedModel, symbols: PostureSymbols | None = None
) -> ModeEquations:
    """The equations ``config`` names for the sliding and standing roles, checked before they drive anything.

    A shipped equation is used as it is (the test suite verifies it); a
    researcher's is checked for its contact and verified against ``model``
    (:meth:`ConvergenceEquation.verify`, :data:`VERIFY_STATES` seeded states,
    relative tolerance :data:`VERIFY_TOLERANCE`).

    Raises
    ------
    EquationError
        One line naming the key, the reference and the reason.
    """
    symbols = symbols or PostureSymbols(SymbolicModel(model))
    by_reference: dict[str, ConvergenceEquation] = {}
    by_role: dict[str, ConvergenceEquation] = {}
    for role in ("sliding", "standing"):
        reference = getattr(config, role).equation
        key = f"{role}.equation"
        equation = by_reference.get(reference)  # the same reference for both roles: one equation
        if equation is None:
            equation = by_reference[reference] = equation_from_reference(reference, symbols, key)
        if reference.strip() not in SHIPPED:
            _check(equation, model, role, key, reference, getattr(config, role).parameters)
        elif equation.contact is not ROLE_CONTACT[role]:
            raise EquationError(
                f"{key}: the shipped {reference!r} equation holds under the {equation.contact.value} contact; "
                f"the {role} mode needs {ROLE_CONTACT[role].value}"
            )
        by_role[role] = equation
    sliding, standing = by_role["sliding"], by_role["standing"]
    if sliding is not standing and sliding.name == standing.name:
        raise EquationError(
            f"sliding.equation and standing.equation are two equations named {sliding.name!r}: "
            "give them different names (the generated functions are named after them)"
        )
    return ModeEquations(sliding=sliding, standing=standing)
