"""Simulation: the engines (PyBullet, the model-consistent reference simulator), terrain, postures, the closed loop."""

from biped_slide.sim.engine import Engine
from biped_slide.sim.posture import balanced_posture, release_state
from biped_slide.sim.reference import ReferenceSimulator
from biped_slide.sim.runner import RunLog, run_closed_loop
from biped_slide.sim.terrain import Friction, Terrain

__all__ = [
    "Engine",
    "Friction",
    "ReferenceSimulator",
    "RunLog",
    "Terrain",
    "balanced_posture",
    "release_state",
    "run_closed_loop",
]
