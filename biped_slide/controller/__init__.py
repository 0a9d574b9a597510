"""The balance controller (paper Section 3): friction, torso recovery, PD, QP."""

from biped_slide.controller.balance import BalanceController, TickRecord
from biped_slide.controller.friction import FrictionEstimator, Mode, ModeSwitch
from biped_slide.controller.pd import saturated_pd
from biped_slide.controller.torso import equilibrium_offset, torso_recovery_coefficient

__all__ = [
    "BalanceController",
    "FrictionEstimator",
    "Mode",
    "ModeSwitch",
    "TickRecord",
    "equilibrium_offset",
    "saturated_pd",
    "torso_recovery_coefficient",
]
