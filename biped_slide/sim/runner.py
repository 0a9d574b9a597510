"""Closed loop: a controller and an :class:`~biped_slide.sim.engine.Engine` stepped together at the control rate."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from biped_slide.controller.balance import BalanceController
from biped_slide.controller.record import TickRecord
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE
from biped_slide.sim.engine import Engine
from biped_slide.sim.faults import FaultConfig, Pusher, Sensors, push_point
from biped_slide.sim.native import MAX_NQ, FaultSetup, LoopChunk, NativeLoop

#: Ticks an engine's compiled loop runs between two progress reports (:class:`~biped_slide.sim.native.NativeLoop`).
NATIVE_CHUNK = 250


@dataclass
class RunLog:
    """Per-tick controller records and simulator states of one run.

    Attributes
    ----------
    records : list of TickRecord
        The controller's record of each tick.
    q, v, force : list of numpy.ndarray
        The engine's state and contact force at each tick (the truth; the
        controller saw them as they are unless sensor faults were set).
    mu_true : list of float
        The ground's friction under the foot, per tick.
    sensed_q, sensed_v, sensed_force : list of numpy.ndarray
        What the controller was given instead, per tick, when sensor faults
        were set (:class:`~biped_slide.sim.faults.FaultConfig`); empty otherwise.
    tau_applied : list of numpy.ndarray
        The torque the actuators delivered when ``faults.torque_scale`` clipped
        it below the controller's limits; empty otherwise.
    push : list of float
        The push's horizontal force on the torso per tick (N) when a push was set; empty otherwise.
    fall_reason : str or None
        Why the run ended early, or None.
    engine : str
        Which engine ran (``pybullet``, ``reference``, ...).
    wall_time_s : float
        Wall-clock time of the loop alone, s.
    tick_backend : str
        Where the controller's tick ran: ``"c"`` or ``"python"`` (:func:`tick_backend`).
    loop : str
        Which loop ran the ticks: ``"c"``, the engine's loop in compiled code
        (:class:`~biped_slide.sim.native.NativeLoop`; a push's ticks run in
        Python in between), or ``"python"``, the runner's loop over
        ``controller.step`` and ``Engine.step``.  Empty before a run.
    loop_reason : str
        Why the loop was not the one in C (:func:`native_loop_reason`); ``""`` when it was.
    """

    records: list[TickRecord] = field(default_factory=list)
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    force: list[np.ndarray] = field(default_factory=list)
    mu_true: list[float] = field(default_factory=list)
    sensed_q: list[np.ndarray] = field(default_factory=list)
    sensed_v: list[np.ndarray] = field(default_factory=list)
    sensed_force: list[np.ndarray] = field(default_factory=list)
    tau_applied: list[np.ndarray] = field(default_factory=list)
    push: list[float] = field(default_factory=list)
    fall_reason: str | None = None
    engine: str = ""
    wall_time_s: float = 0.0
    tick_backend: str = ""
    loop: str = ""
    loop_reason: str = ""

    def extend(self, chunk: LoopChunk, pushes: bool = False) -> None:
        """Append the ticks of a chunk an engine ran in C (with ``pushes``, no push in any of them)."""
        self.records.extend(chunk.records)
        self.q.extend(chunk.q)
        self.v.extend(chunk.v)
        self.force.extend(chunk.force)
        self.mu_true.extend(chunk.mu_true.tolist())
        if chunk.sensed_q is not None:
            self.sensed_q.extend(chunk.sensed_q)
            self.sensed_v.extend(chunk.sensed_v)
            self.sensed_force.extend(chunk.sensed_force)
        if chunk.tau_applied is not None:
            self.tau_applied.extend(chunk.tau_applied)
        if pushes:
            self.push.extend([0.0] * len(chunk.records))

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
    faults: FaultConfig | None = None,
    seed: int = 0,
    native: bool = True,
) -> RunLog:
    """Run ``duration`` seconds; stop early at a fall.

    Each tick the controller sees the simulator's state and the contact force
    of the previous period, and its torque is held for the next period.
    ``engine`` names the simulator in the log.  ``faults`` (with ``seed``
    for their noise) puts sensor faults between the engine and the
    controller, clips the delivered torque to ``torque_scale`` times the
    controller's limits, and pushes the torso (the engine must have
    ``apply_external_force`` and ``clear_external_force`` for a push).
    An engine that can run the loop itself in compiled code with the
    controller's C tick (:class:`~biped_slide.sim.native.NativeLoop`) does,
    the sensor faults and the torque scale included (a push's ticks run in
    Python), unless ``native`` is False; the log is the same, bit for bit.
    The log says which loop ran (``loop``, and ``loop_reason`` when it was
    not the one in C) and where the controller's tick ran (``tick_backend``).
    """
    faults = faults or FaultConfig()
    if faults.pushes and not hasattr(sim, "apply_external_force"):
        raise BipedSlideError(f"the engine {engine or type(sim).__name__!r} cannot push the robot (faults.push_force)")
    log = RunLog(engine=engine, tick_backend=tick_backend(controller))
    n = round(duration / controller.dt)
    # The log keeps every tick's record; the cyclic garbage collector would walk
    # them all every few thousand allocations (ms-long pauses in a 1 kHz loop).
    # Nothing in the loop makes reference cycles, so it is paused for the run.
    gc_enabled = gc.isenabled()
    gc.disable()
    start = time.perf_counter()
    try:
        _loop(controller, sim, n, log, progress, faults, seed, native)
    finally:
        log.wall_time_s = time.perf_counter() - start
        if gc_enabled:
            gc.enable()
    return log


def tick_backend(controller: object) -> str:
    """Where a controller's tick runs: its ``backend`` (``"c"`` or ``"python"``).

    A controller that wraps a balance controller without a ``backend`` of its
    own (:class:`~biped_slide.controller.stop_mpc.StopMPC`, which steps it
    every tick) has that controller's; any other controller's ``step`` is Python.

    Parameters
    ----------
    controller : object
        A :class:`BalanceController`, or another object with its ``step``.

    Returns
    -------
    str
    """
    backend = getattr(controller, "backend", None)
    if backend is None:
        backend = getattr(getattr(controller, "controller", None), "backend", None)
    return backend if isinstance(backend, str) and backend else "python"


def native_loop_reason(controller: BalanceController, sim: Engine, native: bool = True, sensors: bool = False) -> str:
    """Why :func:`run_closed_loop` runs its ticks in Python rather than in the engine's loop in C; ``""`` if in C.

    This is the one place the runner chooses its loop.

    Parameters
    ----------
    controller : BalanceController
        The controller (or another object with its ``step`` and ``native_tick``).
    sim : Engine
        The engine.
    native : bool
        The ``native`` argument of :func:`run_closed_loop` (False: the loop in Python).
    sensors : bool
        Whether the run has sensor faults (a loop in C measures at most :data:`MAX_NQ` coordinates).

    Returns
    -------
    str
        The first reason that applies, or ``""`` when the loop in C runs.
    """
    if not native:
        return "the loop in C was turned off (run_closed_loop with native=False)"
    if not isinstance(sim, NativeLoop):
        return f"the engine ({type(sim).__name__}) has no loop in C"
    if not sim.can_run_native():
        if getattr(sim, "backend", None) == "python":
            return "the engine's step runs in Python (its backend 'python'), so it has no loop in C"
        return (
            "the engine cannot run its loop in C now (its compiled loop is not built, or a push, a friction it "
            "does not compute, the PyBullet GUI or physics timing needs its Python step)"
        )
    if controller.native_tick() is None:
        backend = getattr(controller, "backend", None)
        if backend == "python":
            return f"the controller's tick runs in Python ({getattr(controller, 'backend_reason', '') or 'chosen'})"
        if backend == "c":
            binding = getattr(controller, "c_binding", "") or "ctypes"
            return f"the controller's C tick is called through {binding}; a loop in C needs the extension"
        return f"the controller ({type(controller).__name__}) has no C tick"
    if sensors and controller.model.nq > MAX_NQ:
        return f"sensor faults on a robot of {controller.model.nq} coordinates: a loop in C measures at most {MAX_NQ}"
    return ""


def _tick(
    controller: BalanceController, sim: Engine, log: RunLog, setup: FaultSetup, pusher: Pusher | None, force: np.ndarray
) -> np.ndarray:
    """One tick from the last step's ``force``, with the run's faults between the two; the step's force."""
    sensors = setup.sensors
    t = sim.t
    q, v = sim.q.copy(), sim.v.copy()
    if sensors is not None:
        qm, vm, fm = sensors.measure(q, v, force)
        log.sensed_q.append(qm)
        log.sensed_v.append(vm)
        log.sensed_force.append(fm)
    else:
        qm, vm, fm = q, v, force
    tau, rec = controller.step(qm, vm, fm, t)
    log.records.append(rec)
    log.q.append(q)
    log.v.append(v)
    log.force.append(force.copy())
    log.mu_true.append(sim.mu_at_foot())
    if setup.clip:
        tau = np.clip(tau, -setup.limit, setup.limit)
        log.tau_applied.append(tau)
    if pusher is not None:
        log.push.append(pusher.before_step(sim, t))
    return sim.step(tau)


def _loop(
    controller: BalanceController,
    sim: Engine,
    n: int,
    log: RunLog,
    progress,
    faults: FaultConfig,
    seed: int,
    native: bool,
) -> None:
    """The ticks of :func:`run_closed_loop` (the log keeps the truth): in C when the engine can, else in Python."""
    pusher = None
    if faults.pushes:
        link, point = push_point(controller.model)
        pusher = Pusher(faults, link=link, point=point)
    sensors = Sensors(faults, seed) if faults.sensors_faulty else None
    setup = FaultSetup(faults, sensors, faults.torque_scale * controller.tau_max)
    log.loop_reason = native_loop_reason(controller, sim, native, sensors is not None)
    log.loop = "python" if log.loop_reason else "c"
    if not log.loop_reason:
        assert isinstance(sim, NativeLoop)
        _native_loop(controller, sim, n, log, progress, setup, pusher)
        return
    force = np.array(sim.force, dtype=float)
    for k in range(n):
        force = _tick(controller, sim, log, setup, pusher, force)
        reason = sim.fall_reason()
        if reason is not None:
            log.fall_reason = reason
            break
        if progress is not None:
            progress(k + 1, n)


def _native_loop(
    controller: BalanceController,
    sim: NativeLoop,
    n: int,
    log: RunLog,
    progress,
    setup: FaultSetup,
    pusher: Pusher | None,
) -> None:
    """:func:`_loop` by the engine in compiled code (:class:`NativeLoop`), in chunks.

    A push's ticks run in Python (:func:`_tick`); the log is the same.
    """
    faults = setup.faults
    first = round(sim.t / sim.dt)
    ticks = (first + np.arange(n)) * sim.dt  # the ticks' times as the engines count them (k dt)
    start, end = faults.push_time - 5e-7, faults.push_time + faults.push_duration - 5e-7  # FaultConfig.push_at
    pushed = (ticks >= start) & (ticks < end) if faults.pushes else np.zeros(n, dtype=bool)
    in_c = setup if setup.sensors is not None or setup.clip else None  # the loop in C without any: no fault step
    force = np.array(sim.force, dtype=float)
    k = 0
    while k < n:
        if pushed[k] or not sim.can_run_native():  # a push's tick: the Python tick applies it
            force = _tick(controller, sim, log, setup, pusher, force)
            k += 1
        else:
            if pusher is not None:  # the push's end, as the Python tick after it does before its step
                pusher.release(sim)
            following = np.flatnonzero(pushed[k:])
            m = min(NATIVE_CHUNK, n - k, int(following[0]) if following.size else n - k)
            chunk = sim.run_native(controller, m, force, in_c)
            log.extend(chunk, pushes=faults.pushes)
            k += len(chunk.records)
            force = chunk.next_force
        reason = sim.fall_reason()
        if reason is not None:
            log.fall_reason = reason
            break
        if progress is not None:
            progress(k, n)
