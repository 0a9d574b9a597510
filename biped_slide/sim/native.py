"""What the engines' loops in C share: the controller's C tick and the buffers a chunk of ticks is logged in.

``native_loop.h`` is the C side (``bs_loop_io``, ``bs_loop_tick``), included
by ``mujoco_step.c`` and ``pybullet_step.c``; :class:`LoopIO` is its
``ctypes`` mirror, and :class:`LoopBuffers` the NumPy arrays it points into,
from which a :class:`~biped_slide.sim.engine.LoopChunk` is made.
"""

from __future__ import annotations

import ctypes
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from biped_slide.errors import BipedSlideError
from biped_slide.sim.engine import LoopChunk

if TYPE_CHECKING:
    from biped_slide.controller.balance import BalanceController, NativeTick

#: The C side of this module, included by the engines' compiled loops.
HEADER = Path(__file__).with_name("native_loop.h")

_P = ctypes.c_void_p


class LoopIO(ctypes.Structure):
    """ctypes mirror of ``bs_loop_io`` (``native_loop.h``)."""

    _fields_ = [
        ("tick", _P), ("tick_state", _P), ("inputs", _P), ("tau", _P), ("records", _P),
        ("record_size", ctypes.c_long), ("log_q", _P), ("log_v", _P), ("log_force", _P), ("log_mu", _P),
    ]  # fmt: skip


def native_tick(controller: BalanceController, n: int, ready: bool, needs: str) -> NativeTick:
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
        (n, nq), (n, nq), (n, 2), (n,): what each tick's controller was given, and the friction.
    records : numpy.ndarray
        Room for n ``bs_tick_record`` structs.
    io : LoopIO
    """

    q: np.ndarray
    v: np.ndarray
    force: np.ndarray
    mu_true: np.ndarray
    records: np.ndarray
    io: LoopIO

    @classmethod
    def allocate(cls, tick: NativeTick, n: int, nq: int) -> LoopBuffers:
        """Buffers for ``n`` ticks of a robot of ``nq`` coordinates, wired to ``tick``."""
        q, v, force, mu = np.empty((n, nq)), np.empty((n, nq)), np.empty((n, 2)), np.empty(n)
        records = np.empty(n * tick.record_size // 8)  # a record is a multiple of 8 bytes (controller.ctick)
        io = LoopIO(
            tick=tick.function, tick_state=tick.state, inputs=tick.inputs, tau=tick.tau,
            records=records.ctypes.data, record_size=tick.record_size, log_q=q.ctypes.data, log_v=v.ctypes.data,
            log_force=force.ctypes.data, log_mu=mu.ctypes.data,
        )  # fmt: skip
        return cls(q, v, force, mu, records, io)

    def chunk(self, controller: BalanceController, done: int, next_force: np.ndarray) -> LoopChunk:
        """The first ``done`` ticks as a chunk of the log (the controller reads its records)."""
        return LoopChunk(
            records=controller.native_records(self.records, done), q=self.q[:done], v=self.v[:done],
            force=self.force[:done], mu_true=self.mu_true[:done], next_force=np.array(next_force, dtype=float),
        )  # fmt: skip
