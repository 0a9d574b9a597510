"""Sweeps: the controller's operating envelope over grids and seeded samples of any key, in any engine.

A sweep specification (``biped_slide/config/sweeps/*.toml``, or a file of
one's own; ``docs/sweeps.md``) names base scenarios, engines, a grid, seeded
distributions, the success rule and the heat maps.  The flow: the spec
(:mod:`~biped_slide.sweep.spec`) expands into runs with stable ids
(:mod:`~biped_slide.sweep.expand`); each run is one pure function call
(:mod:`~biped_slide.sweep.run`) on a backend, a local process pool or Ray
(:mod:`~biped_slide.sweep.backends`); finished runs go to a journal at once
(:mod:`~biped_slide.sweep.journal`, resume); the results become a table, a
summary and success maps (:mod:`~biped_slide.sweep.outputs`).
:func:`run_sweep` (:mod:`~biped_slide.sweep.driver`) does all of it.
"""

from __future__ import annotations

from biped_slide.lazy import lazy_exports

_EXPORTS: dict[str, str] = {
    "SweepSpec": "biped_slide.sweep.spec",
    "SweepSpecError": "biped_slide.sweep.spec",
    "load_spec": "biped_slide.sweep.spec",
    "sweep_names": "biped_slide.sweep.spec",
    "RunTask": "biped_slide.sweep.expand",
    "expand": "biped_slide.sweep.expand",
    "run_task": "biped_slide.sweep.run",
    "task_scenario": "biped_slide.sweep.run",
    "outcome": "biped_slide.sweep.run",
    "simulate_command": "biped_slide.sweep.run",
    "BACKENDS": "biped_slide.sweep.backends",
    "BackendError": "biped_slide.sweep.backends",
    "execute": "biped_slide.sweep.backends",
    "Journal": "biped_slide.sweep.journal",
    "wilson_interval": "biped_slide.sweep.outputs",
    "write_outputs": "biped_slide.sweep.outputs",
    "SweepResult": "biped_slide.sweep.driver",
    "run_sweep": "biped_slide.sweep.driver",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
