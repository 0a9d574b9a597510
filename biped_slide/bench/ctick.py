"""The C tick's benchmarks: the tick timed from C (the generated example), through Python, and in closed loop.

* ``c_tick``: the generated example (``main.c`` of ``biped-slide codegen --controller``, built with its
  Makefile) replays each recording, timing every ``bs_tick_step`` with ``clock_gettime`` (no Python at all);
* ``python_c_tick``: ``BalanceController(backend="c").step`` over the same recordings (the ctypes call, the
  copies and the :class:`~biped_slide.controller.balance.TickRecord`);
* ``pybullet_loop``: a closed-loop PyBullet run of a shipped scenario with the C controller through the
  runner (the loop in C, ``PyBulletWorld.run_native``, where it can run), and the same run in the Python
  loop with the controller's and the engine's share of each tick timed apart: PyBullet's physics alone
  bounds the realtime factor.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from biped_slide.bench.inputs import Recording
from biped_slide.bench.tick import replay_steps
from biped_slide.bench.timing import stats
from biped_slide.config import load_config
from biped_slide.controller import BalanceController
from biped_slide.controller.ctick import EXAMPLE, input_columns, load_tick
from biped_slide.model import BipedModel
from biped_slide.scenario import load_scenario, make_engine, release
from biped_slide.sim.runner import run_closed_loop
from biped_slide.terms import TermProvider


def write_recording_csv(rec: Recording, path: Path) -> None:
    """A recording as the example's input CSV (:func:`~biped_slide.controller.ctick.input_columns`)."""
    nq = len(rec.q[0])
    rows = [",".join(repr(float(x)) for x in (t, *q, *v, *f)) for q, v, f, t in rec.states()]
    path.write_text(",".join(input_columns(nq)) + "\n" + "\n".join(rows) + "\n")


def bench_c_tick(model: BipedModel, recordings: list[Recording], repeats: int) -> dict:
    """The example's per-tick times (``TIMES`` file of ``main.c``) over every recording, ``repeats`` passes each."""
    if shutil.which("make") is None:
        return {"error": "make not found"}
    library, _ = load_tick(model, load_config())  # the cached folder of the sources; the example is built beside
    example = library.parent / EXAMPLE
    if not example.is_file():
        proc = subprocess.run(["make", EXAMPLE], cwd=library.parent, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            return {"error": f"make failed: {proc.stderr.strip()[:200]}"}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        times: list[float] = []
        per: dict[str, dict] = {}
        for rec in recordings:
            src, out, tfile = work / f"{rec.name}.csv", work / f"{rec.name}.out.csv", work / f"{rec.name}.times"
            write_recording_csv(rec, src)
            subprocess.run(
                [str(example), str(src), str(out), rec.mode.value, repr(float(rec.mu)), str(repeats),
                 str(tfile)],
                capture_output=True, text=True, check=True,
            )  # fmt: skip
            ns = np.loadtxt(tfile) * 1e3
            times += ns.tolist()
            per[rec.name] = stats(ns)
    return {"step": stats(times), "recordings": per, "repeats": repeats}


def bench_python_c_tick(model: BipedModel, recordings: list[Recording], provider: TermProvider, repeats: int) -> dict:
    """``BalanceController(backend="c").step`` over the recordings (one warm-up pass, then ``repeats``)."""
    ctrl = BalanceController(model, provider=provider, backend="c")
    py = BalanceController(model, provider=provider, backend="python")
    step_ns: list[int] = []
    max_diff = 0.0
    for rec in recordings:
        replay_steps(ctrl, rec)
        for _ in range(repeats):
            times, taus, _ = replay_steps(ctrl, rec)
            step_ns += times
        _, want, _ = replay_steps(py, rec)
        max_diff = max(max_diff, float(np.max(np.abs(taus - want))))
    return {"step": stats(step_ns), "max_torque_diff_vs_python": max_diff}


def _pybullet_setup(model: BipedModel, scenario: str, backend: str):
    """A fresh controller and PyBullet world of the scenario, released."""
    sc = load_scenario(scenario)
    ctrl = BalanceController(model, sc.controller_config(), dt=sc["scenario.dt"], backend=backend)
    friction = sc.friction()
    ctrl.reset(ctrl.mode, mu=friction(0.0) if ctrl.mode.value == "sliding" else None)
    sim = make_engine(sc, "pybullet", model, sc.terrain())
    q0, v0 = release(sc, model)
    sim.reset(q0, v0)
    return sc, ctrl, sim


def bench_pybullet_loop(model: BipedModel, scenario: str, duration: float, backend: str = "c") -> dict:
    """A closed-loop PyBullet run with the C controller (or ``backend``'s), and its and PyBullet's time per tick.

    ``realtime_factor`` is what :func:`~biped_slide.sim.runner.run_closed_loop` reaches (``loop``:
    ``"native"`` when the world ran the loop in C, else ``"python"``).  The same run in the Python
    loop, timed stage by stage, gives ``python_loop_realtime_factor``, ``floor_realtime_factor`` (that
    loop with a controller that took no time: PyBullet's step through its Python bindings and the
    reading of its state alone) and ``physics_floor_realtime_factor`` (PyBullet's physics alone,
    ``stepSimulation`` inside each step), the bound of any loop.
    """
    sc, ctrl, sim = _pybullet_setup(model, scenario, backend)
    try:
        log = run_closed_loop(ctrl, sim, duration, engine="pybullet")
    finally:
        sim.close()
    whole = {"realtime_factor": len(log.records) * sc["scenario.dt"] / log.wall_time_s,
             "loop": "native" if log.loop == "c" else "python"}  # fmt: skip
    sc, ctrl, sim = _pybullet_setup(model, scenario, backend)
    try:
        sim.physics_ns = []  # stepSimulation alone, inside each step (the Python step)
        n = round(duration / sc["scenario.dt"])
        ctrl_ns, sim_ns, read_ns = [], [], []
        pc = time.perf_counter_ns
        force = np.array(sim.force, dtype=float)
        start = pc()
        for _ in range(n):
            t0 = pc()
            q, v, t = sim.q.copy(), sim.v.copy(), sim.t  # the engine's state (PyBullet's joint states)
            t1 = pc()
            tau, _ = ctrl.step(q, v, force, t)
            t2 = pc()
            force = sim.step(tau)
            sim_ns.append(pc() - t2)
            ctrl_ns.append(t2 - t1)
            read_ns.append(t1 - t0)
            if sim.fall_reason() is not None:
                break
        wall = (pc() - start) * 1e-9
    finally:
        sim.close()
    simulated = len(sim_ns) * sc["scenario.dt"]
    sim_s = (sum(sim_ns) + sum(read_ns)) * 1e-9
    physics = sim.physics_ns
    return {
        "physics_floor_realtime_factor": simulated / (sum(physics) * 1e-9),
        "pybullet_physics": stats(physics),
        "scenario": scenario,
        "backend": backend,
        "simulated_s": simulated,
        **whole,
        "python_loop_realtime_factor": simulated / wall,
        "floor_realtime_factor": simulated / sim_s,
        "controller": stats(ctrl_ns),
        "pybullet_step": stats(sim_ns),
        "pybullet_state_read": stats(read_ns),
    }
