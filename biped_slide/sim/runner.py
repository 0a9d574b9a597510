"""Closed loop: a controller and an :class:`~biped_slide.sim.engine.Engine` stepped together at the control rate."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from biped_slide.controller.balance import BalanceController, TickRecord
from biped_slide.model import N_BASE
from biped_slide.sim.engine import Engine


@dataclass
class RunLog:
    """Per-tick controller records and simulator states of one run.

    Attributes
    ----------
    records : list of TickRecord
        The controller's record of each tick.
    q, v, force : list of numpy.ndarray
        The state the controller saw and the contact force it was given, per tick.
    mu_true : list of float
        The ground's friction under the foot, per tick.
    fall_reason : str or None
        Why the run ended early, or None.
    engine : str
        Which engine ran (``pybullet``, ``reference``, ...).
    wall_time_s : float
        Wall-clock time of the loop alone, s.
    """

    records: list[TickRecord] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    force: list[np.ndarray] = field(default_factory=list)
    mu_true: list[float] = field(default_factory=list)
    fall_reason: str | None = None
    engine: str = ""
    wall_time_s: float = 0.0

    def column(self, name: str) -> np.ndarray:
        """One record field over time."""
        return np.array([getattr(r, name) for r in self.records])

    @property
    def t(self) -> np.ndarray:
        return self.column("t")

    @property
    def theta(self) -> np.ndarray:
        return np.array([q[N_BASE] for q in self.q])


def run_closed_loop(
    controller: BalanceController,
    sim: Engine,
    duration: float,
    progress: Callable[[int, int], None] | None = None,
    engine: str = "",
) -> RunLog:
    """Run ``duration`` seconds; stop early at a fall.

    Each tick the controller sees the simulator's state and the contact force
    of the previous period, and its torque is held for the next period.
    ``engine`` names the simulator in the log.
    """
    log = RunLog(engine=engine)
    n = round(duration / controller.dt)
    # The log keeps every tick's record; the cyclic garbage collector would walk
    # them all every few thousand allocations (ms-long pauses in a 1 kHz loop).
    # Nothing in the loop makes reference cycles, so it is paused for the run.
    gc_enabled = gc.isenabled()
    gc.disable()
    start = time.perf_counter()
    try:
        _loop(controller, sim, n, log, progress)
    finally:
        log.wall_time_s = time.perf_counter() - start
        if gc_enabled:
            gc.enable()
    return log


def _loop(controller: BalanceController, sim: Engine, n: int, log: RunLog, progress) -> None:
    force = np.array(sim.force, dtype=float)
    for k in range(n):
        t = sim.t
        q, v = sim.q.copy(), sim.v.copy()
        tau, rec = controller.step(q, v, force, t)
        log.records.append(rec)
        log.q.append(q)
        log.v.append(v)
        log.force.append(force.copy())
        log.mu_true.append(sim.mu_at_foot())
        force = sim.step(tau)
        reason = sim.fall_reason()
        if reason is not None:
            log.fall_reason = reason
            break
        if progress is not None:
            progress(k + 1, n)
