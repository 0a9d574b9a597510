"""Torso recovery strategy, Eqs. (21)-(27)."""

from __future__ import annotations

from biped_slide.config import TorsoParams


def clamp(x: float, low: float, high: float) -> float:
    """Eq. (26)."""
    return low if x < low else high if x > high else x


def torso_recovery_coefficient(E: float, u_error_prev: float, params: TorsoParams) -> tuple[float, float]:
    """beta_E and beta_U of Eqs. (21)-(22); their product is the torso recovery coefficient.

    Parameters
    ----------
    E : float
        Posture stability criterion E_n of this tick.
    u_error_prev : float
        U_ref - U of the previous tick (Eq. 22 uses n - 1).
    params : TorsoParams
        rho_E, delta_rho_E, rho_U, delta_rho_U.
    """
    beta_E = clamp((params.rho_E - abs(E)) / params.delta_rho_E, 0.0, 1.0)
    beta_U = clamp((params.rho_U - abs(u_error_prev)) / params.delta_rho_U, 0.0, 1.0)
    return beta_E, beta_U


#: Sign between the paper's torso angle and biped_slide's (counter-clockwise
#: positive) theta in Eqs. (23)-(24): theta_paper = TORSO_SIGN * theta.  See
#: docs/controller.md for how it was determined.
TORSO_SIGN = -1.0


def equilibrium_offset(theta: float, thetadot: float, coefficient: float, params: TorsoParams) -> float:
    """Delta U_n of Eqs. (23)-(25).

    Delta U = beta_E beta_U (beta_theta Delta U_theta + beta_thetadot Delta U_thetadot) with
    Delta U_theta = clamp((theta_ref - theta) / Delta_theta, -1, 1) and
    Delta U_thetadot = clamp(thetadot / Delta_thetadot, -1, 1), the angles
    in the paper's sign (``TORSO_SIGN``).
    """
    th = TORSO_SIGN * theta
    th_ref = TORSO_SIGN * params.theta_ref
    thd = TORSO_SIGN * thetadot
    du_theta = clamp((th_ref - th) / params.delta_theta, -1.0, 1.0)
    du_thetadot = clamp(thd / params.delta_thetadot, -1.0, 1.0)
    return coefficient * (params.beta_theta * du_theta + params.beta_thetadot * du_thetadot)
