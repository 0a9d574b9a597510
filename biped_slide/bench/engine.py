"""Part of section 4 of the benchmarks: the reference engine's own step, compiled and Python backends."""

from __future__ import annotations

import time

import numpy as np

from biped_slide.bench.inputs import Recording
from biped_slide.bench.timing import stats
from biped_slide.controller import BalanceController
from biped_slide.model import BipedModel
from biped_slide.scenario import load_scenario, scenario_names
from biped_slide.sim.reference import ReferenceSimulator
from biped_slide.sim.terrain import Friction, Terrain
from biped_slide.terms import TermProvider


def bench_reference_step(
    model: BipedModel, recordings: list[Recording], provider: TermProvider, n_python: int = 200
) -> dict:
    """Time :meth:`ReferenceSimulator.step` (one control period, its default 10 substeps) on recorded states.

    Each recorded tick gives a state and, from a replay of the controller,
    the torque of that tick; each backend is reset to the state and timed
    over one step under the torque, on the recording's own terrain and
    friction (flat ground and the recording's mu if it is not a shipped
    scenario's).  The Python backend runs on every k-th tick (at most
    ``n_python`` in all).  ``max_velocity_diff`` is the largest difference
    of the two backends' velocities after those steps (they run the same
    physics; see ``tests/test_reference_compiled.py``).
    """
    pc = time.perf_counter_ns
    times: dict[str, list[int]] = {"compiled": [], "python": []}
    total = sum(len(rec) for rec in recordings)
    every = max(1, total // max(n_python, 1))
    max_diff = 0.0
    tick = 0
    ctrl = BalanceController(model, provider=provider)
    for rec in recordings:
        name = rec.name.removesuffix("-stop")
        if name in scenario_names():
            scenario = load_scenario(name)
            terrain, friction = scenario.terrain(), scenario.friction()
        else:  # a recording of the caller's own: flat ground, its friction
            terrain, friction = Terrain.flat(), Friction(rec.mu)
        sims = {
            "compiled": ReferenceSimulator(model, friction, terrain=terrain, backend="compiled"),
            "python": ReferenceSimulator(model, friction, terrain=terrain, provider=provider, backend="python"),
        }
        ctrl.reset(mode=rec.mode, mu=rec.mu)
        for q, v, f, t in rec.states():
            tau, _ = ctrl.step(q, v, f, t)
            for name in ("compiled", "python") if tick % every == 0 else ("compiled",):
                sim = sims[name]
                sim.reset(q, v)
                t0 = pc()
                sim.step(tau)
                times[name].append(pc() - t0)
            if tick % every == 0:
                max_diff = max(max_diff, float(np.max(np.abs(sims["compiled"].v - sims["python"].v))))
            tick += 1
    out = {name: stats(ns) for name, ns in times.items()}
    out["python_over_compiled"] = out["python"]["median_us"] / out["compiled"]["median_us"]
    out["max_velocity_diff"] = max_diff
    return out
