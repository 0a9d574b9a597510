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


def stage_gain(time_constant: float, dt: float) -> float:
    """Each low-pass stage's gain a = 1 - exp(-dt / T) after a period dt (0 for T = 0: no rate)."""
    return 0.0 if time_constant <= 0.0 else 1.0 - math.exp(-dt / time_constant)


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
        self._U_prev = math.nan
        self._U_dot_prev = math.nan
        self._stage1 = 0.0
        self.value = 0.0

    def update(self, U: float, U_dot: float, time_constant: float, restart: bool = False) -> float:
        """r after this tick, m/s (or U's unit per second).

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
        a = stage_gain(time_constant, self.dt)
        if a == 0.0:
            return 0.0
        if restart:
            self.reset()
        elif self._U_prev == self._U_prev:  # a previous tick of the same mode
            raw = (U - self._U_prev) / self.dt - 0.5 * (U_dot + self._U_dot_prev)
            if math.isfinite(raw):  # a garbage state leaves the filter as it was
                self._stage1 += a * (raw - self._stage1)
                self.value += a * (self._stage1 - self.value)
        self._U_prev, self._U_dot_prev = U, U_dot
        return self.value
