"""The rate of the equilibrium variable U that the PD damps: J_U qdot and the part from the friction estimate.

The saturated PD of Eqs. (36)-(37) damps X with its rate Xdot. The paper's
rate of U is J_U qdot, U's rate at fixed parameters. In sliding the
equation's friction parameter follows the estimate mu* (Eq. 15), and mu*
changes along the ground: Section 4.2's sine, a change of slope, the turn of
a slide. U then changes by (dU/dmu) mu*_dot too (for the paper's sliding
equation dU/dmu = y_com, about 0.5 m), which J_U qdot does not see: the PD
brakes a rate that is not U's, and U lags its target.

:class:`ParameterRate` reads that part from U's own history, with no
derivative of the equation (so any researcher's equation gets it):

    r_raw,n = (U_n - U_{n-1}) / dt - (J_U qdot_n + J_U qdot_{n-1}) / 2,

the change of U less the trapezoid rule's change from q, low-passed by two
first-order stages of time constant T (exact discretisation,
a = 1 - exp(-dt / T)): the difference amplifies the force noise that mu*
carries, and two stages bound the derivative's noise by
sigma_U sqrt(dt / (4 T^3)). The PD then damps J_U qdot + r. A flight starts the
history again (no contact, no estimate to follow; the landing's impact is a
jump of mu*, which the PD's position loop takes), as does a new mode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from biped_slide.controller.ops import FLOAT, Ops


def stage_gain(time_constant: float, dt: float, *, o: Ops = FLOAT) -> float:
    """Each low-pass stage's gain a = 1 - exp(-dt / T) after a period dt (0 for T = 0: no rate)."""
    return o.where(time_constant <= 0.0, 0.0, lambda: 1.0 - o.exp(-dt / time_constant))


@dataclass(slots=True)
class RateState:
    """What :func:`parameter_rate` keeps between ticks: U and J_U qdot of the last tick (``has_prev``: there was
    one in this mode), the two filter stages."""

    has_prev: bool = False
    U_prev: float = 0.0
    U_dot_prev: float = 0.0
    stage1: float = 0.0
    value: float = 0.0


def parameter_rate(
    r: RateState, U: float, U_dot: float, time_constant: float, dt: float, restart: bool, *, o: Ops = FLOAT
) -> tuple[RateState, float]:
    """One tick of :class:`ParameterRate`: (the state after it, r in U's unit per second).

    The arguments are those of :meth:`ParameterRate.update`; ``dt`` is the control period [s].
    """
    a = stage_gain(time_constant, dt, o=o)

    def rate() -> tuple[RateState, float]:
        def filtered() -> tuple[float, float]:
            raw = (U - r.U_prev) / dt - 0.5 * (U_dot + r.U_dot_prev)

            def step() -> tuple[float, float]:
                stage1 = r.stage1 + a * (raw - r.stage1)
                return stage1, r.value + a * (stage1 - r.value)

            return o.where(o.isfinite(raw), step, (r.stage1, r.value))  # a garbage state leaves the filter

        stage1, value = o.where(restart, (0.0, 0.0), lambda: o.where(r.has_prev, filtered, (r.stage1, r.value)))
        return RateState(True, U, U_dot, stage1, value), value

    return o.where(a == 0.0, (r, 0.0), rate)


class ParameterRate:
    """The part r of U's rate that comes from the equation's parameters, low-passed.

    Parameters
    ----------
    dt : float
        Control period [s].
    """

    def __init__(self, dt: float) -> None:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = dt
        self.reset()

    def reset(self) -> None:
        """Forget U's history and the filter (a new mode, a new run)."""
        self.state = RateState()

    @property
    def value(self) -> float:
        """r after the last tick."""
        return self.state.value

    def update(self, U: float, U_dot: float, time_constant: float, restart: bool = False) -> float:
        """r after this tick, m/s (or U's unit per second) (:func:`parameter_rate`).

        Parameters
        ----------
        U : float
            The equilibrium variable of this tick, at this tick's parameters.
        U_dot : float
            J_U qdot of this tick.
        time_constant : float
            T [s] of each of the two low-pass stages; 0 turns it off (r = 0, the paper's rate; no history kept).
        restart : bool
            True in flight: the filter is forgotten and U's history starts again at this tick (r = 0). With no
            contact there is no friction estimate to follow, and the landing's impact makes mu* jump: a step
            for the PD's position loop, not a rate.
        """
        self.state, value = parameter_rate(self.state, U, U_dot, time_constant, self.dt, restart)
        return value
