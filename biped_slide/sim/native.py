"""What the engines' loops in C share: the :class:`NativeLoop` protocol, the controller's C tick, the buffers.

An engine that can also run the closed loop itself in compiled code
implements :class:`NativeLoop` (besides :class:`~biped_slide.sim.engine.Engine`).
``native_loop.h`` is the C side (``bs_loop_tick``, the sensor faults),
included by ``mujoco_step.c``, ``pybullet_step.c`` and ``reference.c``.
The structs it shares with Python are defined once here
(:mod:`biped_slide.cstruct`): :data:`LOOP_IO` and :data:`LOOP_FAULTS`, and
:data:`FRICTION_ALONG` of ``terrain_friction.h``; :data:`LAYOUT` is the
header ``bs_native_layout.h`` that declares them for C, which each
engine's build generates (:func:`~biped_slide.cstruct.write_headers`), and
:class:`LoopIO` the ``ctypes`` class Python fills.  :class:`LoopBuffers`
holds the NumPy arrays a :class:`LoopIO` points into, from which a
:class:`LoopChunk` is made.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from biped_slide.cstruct import CHeader, CStruct, CTypedef
from biped_slide.errors import BipedSlideError
from biped_slide.sim.faults import FaultConfig, Sensors

if TYPE_CHECKING:
    from biped_slide.controller.balance import BalanceController
    from biped_slide.controller.record import NativeTick, TickRecord

#: The C side of this module, included by the engines' compiled loops.
HEADER = Path(__file__).with_name("native_loop.h")

#: The most coordinates a loop in C measures with sensor faults (``BS_LOOP_MAX_NQ``, its scratch arrays).
MAX_NQ = 64

#: A C controller's tick, as a loop in C calls it.
TICK_FN = CTypedef(
    "bs_loop_tick_fn",
    "int (*)(void *state, const double *in, double *tau, void *record)",
    "A C controller's tick (bs_tick_step_packed of a generated tick library): its state, the packed input\n"
    "[q (nq), v (nq), F_x, F_y, t], the torque it writes and its record (bs_tick_record).",
)

#: ``bs_loop_faults``: the sensor and actuator faults of a loop in C.
LOOP_FAULTS = CStruct(
    "bs_loop_faults",
    [
        ("sensors", "int", "the measurement differs from the truth (Sensors.measure)"),
        ("clip", "int", "the torque is clipped to +-limit (torque_scale < 1)"),
        ("noise_rel", "double"), ("noise_abs", "double"), ("bias_x", "double"), ("bias_y", "double"),
        ("dropout", "double"), ("noise_q", "double"), ("noise_v", "double"),
        ("force_len", "int", "the rings' lengths: the delays + 1"), ("state_len", "int"),
        ("force_ring", "double *", "force_len x 2"),
        ("q_ring", "double *", "state_len x nq"), ("v_ring", "double *", "state_len x nq"),
        ("rings", "int *", "the force ring's next slot and fill, the state ring's"),
        ("draws", "const double *", "ticks x (5 + 2 nq): Sensors.draws"),
        ("log_q", "double *", "ticks x nq: the q the controller was given"),
        ("log_v", "double *", "ticks x nq: the v it was given"),
        ("log_force", "double *", "ticks x 2: the force it was given"),
        ("limit", "const double *", "n_act"),
        ("log_tau", "double *", "ticks x n_act: the torque applied"),
    ],
    "The sensor and actuator faults of a loop (sim/faults.py: FaultConfig, Sensors), NULL without any.",
)  # fmt: skip

#: ``bs_loop_io``: what a loop in C calls the controller's tick with and logs into.
LOOP_IO = CStruct(
    "bs_loop_io",
    [
        ("tick", TICK_FN), ("tick_state", "void *"),
        ("inputs", "double *", "the tick's packed input (2 nq + 3)"), ("tau", "double *", "the tick's torque"),
        ("records", "char *", "one record of record_size bytes per tick"), ("record_size", "long"),
        ("log_q", "double *", "ticks x nq: the engine's state at each tick"), ("log_v", "double *", "ticks x nq"),
        ("log_force", "double *", "ticks x 2: the force of the step before it"),
        ("log_mu", "double *", "ticks: the friction at the foot then"),
        ("faults", LOOP_FAULTS.pointer(), "or NULL"), ("n_act", "int"),
    ],
    "The controller's tick a loop calls and the buffers it logs each tick into (LoopBuffers).",
)  # fmt: skip

#: ``bs_friction_along`` (``terrain_friction.h``): the friction along the ground, for the engines' steps in C.
FRICTION_ALONG = CStruct(
    "bs_friction_along",
    [
        ("n", "int", "the vertices"), ("mean", "double"), ("amplitude", "double"), ("wavelength", "double"),
        ("phase", "double"),
        ("x", "const double *", "n: the vertices' x"), ("s", "const double *", "n: their arc length"),
        ("h", "const double *", "n - 1: each piece's hypot(1, slope)"),
    ],
    "The friction along the ground (Friction.on(terrain), FrictionAlong.__call__): mu = mean + amplitude\n"
    "sin(2 pi s / wavelength + phase), s the arc length at x (Terrain.arc_length) from the n vertices' x and\n"
    "arc length and the n - 1 pieces' hypot(1, slope).",
)  # fmt: skip

#: ``bs_native_layout.h``: the shared structs' declarations, included by ``native_loop.h`` and
#: ``terrain_friction.h`` (from the folder :func:`~biped_slide.cstruct.write_headers` gives).
LAYOUT = CHeader(
    "bs_native_layout.h",
    (TICK_FN, LOOP_FAULTS, LOOP_IO, FRICTION_ALONG),
    doc="The structs the engines' loops in C share with Python (native_loop.h, terrain_friction.h).",
    source="biped_slide.sim.native",
    defines={"BS_LOOP_MAX_NQ": MAX_NQ},
)

#: The ``ctypes`` classes of :data:`LOOP_FAULTS` and :data:`LOOP_IO`.
LoopFaults = LOOP_FAULTS.ctypes()
LoopIO = LOOP_IO.ctypes()


@dataclass(frozen=True)
class FaultSetup:
    """The faults a run puts between the engine and the controller (``sim/faults.py``), tick by tick.

    The runner's Python tick and the loops in C (:meth:`NativeLoop.run_native`) both apply it.

    Attributes
    ----------
    faults : FaultConfig
    sensors : Sensors or None
        The measurement (its rings are the loop's; its generator draws each chunk's numbers).
    limit : numpy.ndarray
        The torque the actuators deliver at most, ``torque_scale`` times the controller's limits.
    """

    faults: FaultConfig
    sensors: Sensors | None
    limit: np.ndarray

    @property
    def clip(self) -> bool:
        """Whether the torque is clipped to :attr:`limit` (``torque_scale`` < 1)."""
        return self.faults.torque_scale < 1.0


@dataclass(frozen=True)
class LoopChunk:
    """Ticks of the closed loop an engine ran in compiled code (:meth:`NativeLoop.run_native`).

    Attributes
    ----------
    records : list of TickRecord
        The controller's record of each tick.
    q, v : numpy.ndarray
        (ticks, nq): the state each tick's controller was given.
    force : numpy.ndarray
        (ticks, 2): the contact force it was given, N.
    mu_true : numpy.ndarray
        (ticks,): the friction under the foot at each tick.
    next_force : numpy.ndarray
        The force the next tick is given (that of the last step), N.
    sensed_q, sensed_v, sensed_force : numpy.ndarray or None
        With sensor faults, what the controller was given instead.
    tau_applied : numpy.ndarray or None
        With a torque scale, the torque the actuators delivered.
    """

    records: list[TickRecord]
    q: np.ndarray
    v: np.ndarray
    force: np.ndarray
    mu_true: np.ndarray
    next_force: np.ndarray
    sensed_q: np.ndarray | None = None
    sensed_v: np.ndarray | None = None
    sensed_force: np.ndarray | None = None
    tau_applied: np.ndarray | None = None


@runtime_checkable
class NativeLoop(Protocol):
    """An engine that can also run the closed loop itself, with a controller's C tick, in compiled code.

    :func:`~biped_slide.sim.runner.run_closed_loop` uses it when the
    controller has a C tick (:meth:`BalanceController.native_tick`) and
    :meth:`can_run_native` says yes; the log is the same, bit for bit, as
    that of its Python loop over :meth:`Engine.step`.
    """

    def can_run_native(self) -> bool:
        """Whether :meth:`run_native` can run now (the engine's compiled step, no Python callback per step)."""
        ...

    def run_native(
        self, controller: BalanceController, n: int, force: np.ndarray, faults: FaultSetup | None = None
    ) -> LoopChunk:
        """At most ``n`` ticks from the force ``force``: fewer when the robot fell in the last one.

        ``faults`` puts sensor faults and a torque scale between the engine and the controller, as
        the runner's Python loop does (not a push: the runner runs those ticks in Python).
        """
        ...


def checked_tick(controller: BalanceController, n: int, ready: bool, needs: str) -> NativeTick:
    """The controller's C tick for ``n`` ticks of an engine's loop in C, after the checks.

    Raises
    ------
    BipedSlideError
        When the engine is not ``ready`` (``needs`` says what it needs), the
        controller has no C tick, or ``n`` is not a positive number of ticks.
    """
    tick = controller.native_tick()
    if tick is None or not ready:
        raise BipedSlideError(
            f"run_native needs {needs} and a controller with a C tick (engine ready {ready}, C tick {tick is not None})"
        )
    if not (isinstance(n, int | np.integer) and n >= 1):
        raise BipedSlideError(f"n must be a positive number of ticks, got {n!r}")
    return tick


@dataclass(frozen=True)
class LoopBuffers:
    """The arrays a loop in C logs ``n`` ticks in, and the :class:`LoopIO` that points into them.

    Attributes
    ----------
    q, v, force, mu_true : numpy.ndarray
        (n, nq), (n, nq), (n, 2), (n,): the engine's state and force at each tick, and the friction.
    records : numpy.ndarray
        Room for n ``bs_tick_record`` structs.
    io : LoopIO
    sensed : dict of numpy.ndarray
        With sensor faults, ``q``, ``v`` and ``force`` as the controller was given them.
    tau_applied : numpy.ndarray or None
        With a torque scale, (n, n_act): the torque the actuators delivered.
    """

    q: np.ndarray
    v: np.ndarray
    force: np.ndarray
    mu_true: np.ndarray
    records: np.ndarray
    io: LoopIO
    sensed: dict[str, np.ndarray]
    tau_applied: np.ndarray | None
    _keep: tuple

    @classmethod
    def allocate(cls, tick: NativeTick, n: int, nq: int, n_act: int, faults: FaultSetup | None = None) -> LoopBuffers:
        """Buffers for ``n`` ticks of a robot of ``nq`` coordinates and ``n_act`` actuators, wired to ``tick``.

        With ``faults``, the next n ticks' random numbers are drawn from its sensors here.
        """
        q, v, force, mu = np.empty((n, nq)), np.empty((n, nq)), np.empty((n, 2)), np.empty(n)
        records = np.empty(n * tick.record_size // 8)  # a record is a multiple of 8 bytes (controller.ctick)
        io = LoopIO(
            tick=tick.function, tick_state=tick.state, inputs=tick.inputs, tau=tick.tau,
            records=records.ctypes.data, record_size=tick.record_size, log_q=q.ctypes.data, log_v=v.ctypes.data,
            log_force=force.ctypes.data, log_mu=mu.ctypes.data, n_act=n_act,
        )  # fmt: skip
        sensed: dict[str, np.ndarray] = {}
        tau_applied = None
        keep: tuple = ()
        if faults is not None:
            f, sensors = faults.faults, faults.sensors
            lf = LoopFaults(
                clip=int(faults.clip), noise_rel=f.force_noise_rel, noise_abs=f.force_noise_abs,
                bias_x=f.force_bias_x, bias_y=f.force_bias_y, dropout=f.force_dropout, noise_q=f.state_noise_q,
                noise_v=f.state_noise_v,
            )  # fmt: skip
            limit = np.ascontiguousarray(faults.limit, dtype=float)
            lf.limit = limit.ctypes.data
            keep = (lf, limit)
            if faults.clip:
                tau_applied = np.empty((n, n_act))
                lf.log_tau = tau_applied.ctypes.data
            if sensors is not None:
                if nq > MAX_NQ:
                    raise BipedSlideError(f"a loop in C measures at most {MAX_NQ} coordinates, the robot has {nq}")
                sensors.allocate(nq)
                draws = sensors.draws(n, nq)
                sensed = {"q": np.empty((n, nq)), "v": np.empty((n, nq)), "force": np.empty((n, 2))}
                lf.sensors = 1
                lf.force_len, lf.state_len = len(sensors.force_ring), len(sensors.q_ring)
                lf.force_ring, lf.q_ring = sensors.force_ring.ctypes.data, sensors.q_ring.ctypes.data
                lf.v_ring, lf.rings = sensors.v_ring.ctypes.data, sensors.rings.ctypes.data
                lf.draws = draws.ctypes.data
                lf.log_q, lf.log_v = sensed["q"].ctypes.data, sensed["v"].ctypes.data
                lf.log_force = sensed["force"].ctypes.data
                keep = (*keep, draws)
            io.faults = ctypes.pointer(lf)
        return cls(q, v, force, mu, records, io, sensed, tau_applied, keep)

    def chunk(self, controller: BalanceController, done: int, next_force: np.ndarray) -> LoopChunk:
        """The first ``done`` ticks as a chunk of the log (the controller reads its records)."""
        return LoopChunk(
            records=controller.native_records(self.records, done), q=self.q[:done], v=self.v[:done],
            force=self.force[:done], mu_true=self.mu_true[:done], next_force=np.array(next_force, dtype=float),
            sensed_q=self.sensed["q"][:done] if self.sensed else None,
            sensed_v=self.sensed["v"][:done] if self.sensed else None,
            sensed_force=self.sensed["force"][:done] if self.sensed else None,
            tau_applied=None if self.tau_applied is None else self.tau_applied[:done],
        )  # fmt: skip
