"""Simulation: the engines (PyBullet, the model-consistent reference simulator), terrain, postures, the closed loop.

The names below load on first use (importing ``biped_slide.sim.terrain`` does not load the engines).
"""

from __future__ import annotations

from biped_slide.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "Engine": "biped_slide.sim.engine",
    "balanced_posture": "biped_slide.sim.posture",
    "release_state": "biped_slide.sim.posture",
    "ReferenceSimulator": "biped_slide.sim.reference",
    "RunLog": "biped_slide.sim.runner",
    "run_closed_loop": "biped_slide.sim.runner",
    "Friction": "biped_slide.sim.terrain",
    "Terrain": "biped_slide.sim.terrain",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
