"""Torso recovery strategy, Eqs. (21)-(27)."""

from __future__ import annotations

from biped_slide.config import TorsoParams
from biped_slide.controller.ops import FLOAT, Ops


def clamp(x: float, low: float, high: float) -> float:
    """Eq. (26)."""
    return low if x < low else high if x > high else x


def torso_recovery_coefficient(
    E: float, u_error_prev: float, params: TorsoParams, *, o: Ops = FLOAT
) -> tuple[float, float]:
    """beta_E and beta_U of Eqs. (21)-(22); their product is the torso recovery coefficient.

    Parameters
    ----------
    E : float
        Posture stability criterion E_n of this tick.
    u_error_prev : float
        U_ref - U of the previous tick (Eq. 22 uses n - 1).
    params : TorsoParams
        rho_E, delta_rho_E, rho_U, delta_rho_U.
    o : Ops
        The arithmetic (:mod:`biped_slide.controller.ops`): floats, or traced into the C tick.
    """
    beta_E = o.clamp((params.rho_E - o.abs(E)) / params.delta_rho_E, 0.0, 1.0)
    beta_U = o.clamp((params.rho_U - o.abs(u_error_prev)) / params.delta_rho_U, 0.0, 1.0)
    return beta_E, beta_U


#: Sign between the paper's torso angle and biped_slide's (counter-clockwise
#: positive) theta in Eqs. (23)-(24): theta_paper = TORSO_SIGN * theta.  See
#: docs/controller.md for how it was determined.
TORSO_SIGN = -1.0


def torso_angle_error(theta: float, params: TorsoParams, *, o: Ops = FLOAT) -> float:
    """Delta U_theta of Eq. (23): clamp((theta_ref - theta) / Delta_theta, -1, 1), in the paper's sign."""
    return o.clamp(TORSO_SIGN * (params.theta_ref - theta) / params.delta_theta, -1.0, 1.0)


def equilibrium_offset(
    theta: float, thetadot: float, coefficient: float, params: TorsoParams, integral: float = 0.0, *, o: Ops = FLOAT
) -> float:
    """Delta U_n of Eqs. (23)-(25), with biped_slide's integral term.

    Delta U = beta_E beta_U (beta_theta Delta U_theta + beta_thetadot Delta U_thetadot + I) with
    Delta U_theta = clamp((theta_ref - theta) / Delta_theta, -1, 1) and
    Delta U_thetadot = clamp(thetadot / Delta_thetadot, -1, 1), the angles
    in the paper's sign (``TORSO_SIGN``).  ``integral`` is I of
    :func:`torso_integral` (zero in the paper).
    """
    du_theta = torso_angle_error(theta, params, o=o)
    du_thetadot = o.clamp(TORSO_SIGN * thetadot / params.delta_thetadot, -1.0, 1.0)
    return coefficient * (params.beta_theta * du_theta + params.beta_thetadot * du_thetadot + integral)


def torso_integral(
    integral: float,
    theta: float,
    coefficient: float,
    params: TorsoParams,
    dt: float,
    thetadot: float = 0.0,
    *,
    o: Ops = FLOAT,
) -> float:
    """The integral term I of the equilibrium offset after one period dt (s), m.

    I' = beta_E beta_U r_I Delta U_theta, |I| <= I_max (``integral_rate`` r_I,
    ``integral_max`` I_max).  The proportional term beta_theta Delta U_theta
    of Eq. (23) saturates at beta_theta (2 mm in standing, Table 3); a
    constant disturbance of the equilibrium larger than that (on a slope the
    contact point of a round foot sits r sin(slope) from below its centre,
    4.5 mm for r = 2 cm and 13 degrees; a biased force sensor; a CoM the
    model places wrong) leaves a steady E, and with it a torso that never
    stops drifting.  The integral grows while the torso is off its reference
    and beta_E beta_U lets the torso feedback act, so the offset ends where
    the torso is upright and still.  r_I = 0 keeps the paper's law.

    With ``integral_hold_time`` T > 0 the integral holds while the torso
    already returns towards theta_ref fast enough to get there within T
    (|theta_ref - theta| < T |theta_dot|, ``thetadot`` rad/s, moving towards
    it): after a push or a stop it would otherwise wind up on the way back
    and carry the torso past upright, while a slow return (a bias the
    integral has not met yet) keeps integrating.
    """
    error = params.theta_ref - theta
    returning = o.and_(error * thetadot > 0.0, o.abs(error) < params.integral_hold_time * o.abs(thetadot))

    def integrate() -> float:
        grown = integral + dt * coefficient * params.integral_rate * torso_angle_error(theta, params, o=o)
        return o.clamp(grown, -params.integral_max, params.integral_max)

    return o.where(params.integral_rate == 0.0, 0.0, lambda: o.where(returning, integral, integrate))
