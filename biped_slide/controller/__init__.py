"""The balance controller (paper Section 3): friction, torso recovery, PD, the QP formulation and its solvers.

The names below load on first use: importing one module of the package
(``biped_slide.controller.formulation``, say) does not load the others.
"""

from __future__ import annotations

from biped_slide.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "BalanceController": "biped_slide.controller.balance",
    "TickRecord": "biped_slide.controller.record",
    "Constraint": "biped_slide.controller.formulation",
    "Formulation": "biped_slide.controller.formulation",
    "Layout": "biped_slide.controller.formulation",
    "QPContext": "biped_slide.controller.formulation",
    "QPProblem": "biped_slide.controller.formulation",
    "Variable": "biped_slide.controller.formulation",
    "FrictionEstimator": "biped_slide.controller.friction",
    "ModeSwitch": "biped_slide.controller.friction",
    "Mode": "biped_slide.controller.modes",
    "saturated_pd": "biped_slide.controller.pd",
    "QPSolution": "biped_slide.controller.solvers",
    "QPSolver": "biped_slide.controller.solvers",
    "make_solver": "biped_slide.controller.solvers",
    "equilibrium_offset": "biped_slide.controller.torso",
    "torso_recovery_coefficient": "biped_slide.controller.torso",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
