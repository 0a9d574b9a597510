"""What one tick of the controller gives: its record, and its C tick's handle for a loop in C."""

from __future__ import annotations

from dataclasses import asdict, dataclass

__all__ = ["NativeTick", "TickRecord"]


@dataclass(slots=True)
class TickRecord:
    """Everything one tick computed, as the paper plots it (SI units).

    ``mu_est`` is mu* of Eq. (15); ``mu_used`` the coefficient the QP used;
    ``mu_equation`` the one the equation used (``mu_used`` but while a slide
    turns, :class:`~biped_slide.controller.stopping.ReversalBlend`, and around
    a slope change of the ground map, :class:`~biped_slide.controller.preview.SlopePreview`);
    ``E``, ``U``, ``U_ref`` the mode's criterion, equilibrium variable and
    target; ``delta_U`` the torso offset of Eq. (25); ``beta_E``, ``beta_U``
    Eqs. (21)-(22) (``torso_coefficient`` their product); ``*_ref`` the PD
    references (``posture_*`` one per posture joint, in the order of the
    robot's description); ``slack_U``, ``slack_posture`` the QP relaxations;
    ``fx_pred``, ``fy_pred`` the contact force the QP solution implies;
    ``tau`` the torque returned, one per actuated joint; ``force_held``
    True when the contact force given was not finite (a lost sample) and
    the last finite one was used in its place.
    """

    t: float
    mode: str
    switched: bool
    foot_speed: float
    mu_est: float
    mu_used: float
    mu_equation: float
    E: float
    U: float
    U_dot: float
    U_ref: float
    delta_U: float
    beta_E: float
    beta_U: float
    torso_coefficient: float
    U_dot_ref: float
    U_ddot_ref: float
    posture_ref: tuple[float, ...]
    posture_dot_ref: tuple[float, ...]
    posture_ddot_ref: tuple[float, ...]
    qp_ok: bool
    qp_status: str
    qp_iterations: int
    fallback: bool
    slack_U: float
    slack_posture: tuple[float, ...]
    fx_pred: float
    fy_pred: float
    tau: tuple[float, ...]
    flight: bool
    force_held: bool

    def as_dict(self) -> dict:
        """The record as a plain dict."""
        return asdict(self)



@dataclass(frozen=True)
class NativeTick:
    """A controller's C tick, for a closed loop that calls it from C (a compiled engine's loop).

    The addresses stay valid while the controller lives and keeps its tick
    (a new :attr:`~biped_slide.controller.BalanceController.config` builds a new one: ask again).

    Attributes
    ----------
    function, state : int
        Addresses of ``bs_tick_step_packed`` and of the controller's tick state.
    inputs, tau : int
        Addresses of a packed input buffer [q, v, F_x, F_y, t] (2 nq + 3 doubles) and of a torque
        buffer (n_act doubles) the loop may use.
    record_size : int
        Bytes of one ``bs_tick_record``; a loop writes one per tick, one after the other, and
        :meth:`~biped_slide.controller.BalanceController.native_records` reads them.
    """

    function: int
    state: int
    inputs: int
    tau: int
    record_size: int
