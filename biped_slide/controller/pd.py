"""Double-loop saturated PD of Eqs. (36)-(37)."""

from __future__ import annotations

from biped_slide.config import PDParams
from biped_slide.controller.ops import FLOAT, Ops


def saturated_pd(x_ref: float, x: float, xdot: float, params: PDParams, *, o: Ops = FLOAT) -> tuple[float, float]:
    """Reference rate and acceleration of a task X (U_sl, U_st or q2).

    Xdot_ref  = Kp1 clamp((X_ref - X) / Delta_X, -1, 1) - Kd1 clamp(k_c Xdot, -1, 1)   (Eq. 36)
    Xddot_ref = Kp2 clamp((Xdot_ref - Xdot) / Delta_Xdot, -1, 1)                       (Eq. 37)

    So |Xdot_ref| <= Kp1 + Kd1 and |Xddot_ref| <= Kp2.
    """
    xdot_ref = params.kp1 * o.clamp((x_ref - x) / params.delta_x, -1.0, 1.0) - params.kd1 * o.clamp(
        params.kc * xdot, -1.0, 1.0
    )
    xddot_ref = params.kp2 * o.clamp((xdot_ref - xdot) / params.delta_xdot, -1.0, 1.0)
    return xdot_ref, xddot_ref


def saturated_rate(params: PDParams, *, o: Ops = FLOAT) -> float:
    """The steady rate |Xdot| of Eq. (36) with the position error saturated: the fastest the PD carries X.

    Xdot_ref = Kp1 - Kd1 clamp(k_c Xdot, -1, 1) has the fixed point
    Xdot = Kp1 / (1 + Kd1 k_c) while k_c Xdot < 1, else Kp1 - Kd1 (0 when Kd1 >= Kp1: no steady rate).
    """
    rate = params.kp1 / (1.0 + params.kd1 * params.kc)
    return o.where(params.kc * rate <= 1.0, rate, lambda: o.max(params.kp1 - params.kd1, 0.0))
