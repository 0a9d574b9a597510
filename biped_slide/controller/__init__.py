"""The balance controller (paper Section 3): friction, torso recovery, PD, the QP formulation and its solvers."""

from biped_slide.controller.balance import BalanceController, TickRecord
from biped_slide.controller.formulation import Constraint, Formulation, Layout, QPContext, QPProblem, Variable
from biped_slide.controller.friction import FrictionEstimator, ModeSwitch
from biped_slide.controller.modes import Mode
from biped_slide.controller.pd import saturated_pd
from biped_slide.controller.solvers import QPSolution, QPSolver, make_solver
from biped_slide.controller.torso import equilibrium_offset, torso_recovery_coefficient

__all__ = [
    "BalanceController",
    "Constraint",
    "Formulation",
    "FrictionEstimator",
    "Layout",
    "Mode",
    "ModeSwitch",
    "QPContext",
    "QPProblem",
    "QPSolution",
    "QPSolver",
    "TickRecord",
    "Variable",
    "equilibrium_offset",
    "make_solver",
    "saturated_pd",
    "torso_recovery_coefficient",
]
