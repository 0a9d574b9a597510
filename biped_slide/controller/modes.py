"""The controller's modes and what each one runs: equation, parameters, contact model and QP rows.

``SLIDING`` runs the sliding equation with Table 2 and the sliding contact
(Eqs. 10-12, 39-42, 48-49); ``STANDING`` the standing equation with
Table 3 and the fixed foot (Eqs. 18-20, 43-46, 48-51); ``STOPPING``, the end
of a slide (:mod:`biped_slide.controller.stopping`), the standing equation
and Table 3 with the sliding contact.  :func:`mode_formulations` builds one
QP formulation per mode; the controller and the code generator both use it,
so the compiled assembly is traced from the very rows the controller stacks.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum

import numpy as np

from biped_slide.config import ControllerConfig, ModeParams
from biped_slide.controller.formulation import Constraint, Formulation, Layout, paper_constraints
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.references import load_object


class Mode(Enum):
    """Which convergence equation and contact constraint the controller uses.

    ``STOPPING`` is the end of a slide: the standing equation and parameters
    with the sliding contact model (see :mod:`biped_slide.controller.stopping`).
    """

    SLIDING = "sliding"
    STOPPING = "stopping"
    STANDING = "standing"


def mode_params(config: ControllerConfig, mode: Mode) -> ModeParams:
    """The parameter set of a mode: Table 2 sliding, Table 3 stopping and standing."""
    return config.sliding if mode is Mode.SLIDING else config.standing


def standing_contact(mode: Mode) -> bool:
    """True when the mode's QP holds the foot fixed (standing), False for the sliding contact."""
    return mode is Mode.STANDING


def mode_role(mode: Mode) -> str:
    """Whose equation the mode runs: ``sliding`` (``sliding.equation``) or ``standing`` (stopping and standing)."""
    return "sliding" if mode is Mode.SLIDING else "standing"


def mode_constraints(config: ControllerConfig) -> dict[Mode, list[Constraint]]:
    """Each mode's extra constraints named in the config (``sliding.constraints``; ``standing.constraints`` for
    stopping and standing), each built from its reference ``module:Class`` and its parameters.

    Raises
    ------
    BipedSlideError
        Naming the entry: a reference that imports nothing, is not a
        ``Constraint`` class, or refuses its parameters.
    """
    built: dict[str, list[Constraint]] = {}
    for role in ("sliding", "standing"):
        rows: list[Constraint] = []
        for k, spec in enumerate(getattr(config, role).constraints):
            key = f"{role}.constraints[{k}]"
            cls = load_object(spec.reference, key)
            if not (isinstance(cls, type) and issubclass(cls, Constraint)):
                raise BipedSlideError(f"{key}: {spec.reference!r} is not a Constraint class (a subclass of "
                                      "biped_slide.controller.formulation.Constraint)")  # fmt: skip
            try:
                rows.append(cls(**spec.parameters))
            except Exception as exc:
                raise BipedSlideError(
                    f"{key}: {spec.reference}({spec.parameters}) raised {type(exc).__name__}: {exc}"
                ) from None
        built[role] = rows
    return {mode: built[mode_role(mode)] for mode in Mode}


def torque_limits(model: BipedModel, config: ControllerConfig) -> np.ndarray:
    """|tau| bounds: the robot description's limits times ``controller.limits.tau_scale``."""
    return model.torque_limits * config.limits.tau_scale


def core_bounds(model: BipedModel, config: ControllerConfig, explicit_force: bool) -> tuple[np.ndarray, np.ndarray]:
    """Box of qdd, tau and (F) of Eq. (29): |qdd| <= qdd_max, |tau| <= the torque limits, |F| <= 10 m g."""
    limits = config.limits
    lower = np.concatenate([np.full(model.nq, -limits.qdd_max), -torque_limits(model, config)])
    if explicit_force:
        mg = model.total_mass * model.gravity
        lower = np.concatenate([lower, [-10.0 * mg, -10.0 * mg]])
    return lower, -lower


def mode_formulations(
    model: BipedModel,
    config: ControllerConfig,
    explicit_force: bool = False,
    extra_constraints: Sequence[Constraint] | dict[Mode, Sequence[Constraint]] = (),
) -> dict[Mode, Formulation]:
    """One QP formulation per mode: the paper's rows (Eq. 29), then the extra constraints.

    ``extra_constraints`` are appended to every mode's rows, or, as a dict,
    to each mode's own.
    """
    n_act = model.actuation_matrix().shape[1]
    lower, upper = core_bounds(model, config, explicit_force)
    out = {}
    for mode in Mode:
        qp = mode_params(config, mode).qp
        rows = paper_constraints(
            standing_contact(mode),
            model.posture_joints,
            explicit_force,
            qp.rho_U,
            qp.rho_q,
            config.limits.slack_max,
            rolling=config.contact.rolling,
        )
        extra = extra_constraints.get(mode, ()) if isinstance(extra_constraints, dict) else extra_constraints
        out[mode] = Formulation(Layout(model.nq, n_act, explicit_force), [*rows, *extra], lower, upper)
    return out
