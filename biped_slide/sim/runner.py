"""Closed loop: a controller and a simulator stepped together at the control rate."""

from __future__ import annotations

import gc
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from biped_slide.controller.balance import BalanceController, TickRecord
from biped_slide.model import N_BASE


@dataclass
class RunLog:
    """Per-tick controller records and simulator states of one run."""

    records: list[TickRecord] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    force: list[np.ndarray] = field(default_factory=list)
    mu_true: list[float] = field(default_factory=list)
    fall_reason: str | None = None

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
    sim,
    duration: float,
    progress: Callable[[int, int], None] | None = None,
) -> RunLog:
    """Run ``duration`` seconds; stop early at a fall.

    Each tick the controller sees the simulator's state and the contact force
    of the previous period, and its torque is held for the next period.
    """
    log = RunLog()
    n = round(duration / controller.dt)
    # The log keeps every tick's record; the cyclic garbage collector would walk
    # them all every few thousand allocations (ms-long pauses in a 1 kHz loop).
    # Nothing in the loop makes reference cycles, so it is paused for the run.
    gc_enabled = gc.isenabled()
    gc.disable()
    try:
        _loop(controller, sim, n, log, progress)
    finally:
        if gc_enabled:
            gc.enable()
    return log


def _loop(controller: BalanceController, sim, n: int, log: RunLog, progress) -> None:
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
