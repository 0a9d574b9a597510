"""Simulation: the model-consistent reference simulator and initial postures."""

from biped_slide.sim.posture import balanced_posture, release_state
from biped_slide.sim.reference import ReferenceSimulator

__all__ = ["ReferenceSimulator", "balanced_posture", "release_state"]
