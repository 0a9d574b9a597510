"""BalanceController: one 1 kHz tick of the paper's control system (Fig. 4).

In order, each :meth:`BalanceController.step`:

1. evaluates the model terms (compiled C when available) at (q, qd);
2. estimates mu* = -F_x / F_y from the measured force (Eq. 15) and runs the
   friction switch (sliding while the foot slides, standing with mu_0 once it
   has stopped, with hysteresis);
3. evaluates the mode's convergence equation (Eqs. 10-12 or 18-20), the
   torso recovery coefficient and offset (Eqs. 21-25) and the equilibrium
   target U_ref = -epsilon E - Delta U (Eq. 27);
4. runs the saturated double-loop PD for U and the knee q2 (Eqs. 36-37);
5. solves the whole-body QP (Eqs. 28-35 with 39-51) with ProxSuite,
   warm-started, one QP object per mode created once.

A QP that fails, or an input that is not finite, never yields NaN: the
record says what happened and the torque falls back to the last good one
(zero before any), clipped to the torque limits.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from biped_slide.codegen import TermLibrary, load_terms
from biped_slide.config import ControllerConfig, ModeParams, load_config
from biped_slide.controller.friction import FrictionEstimator, Mode, ModeSwitch
from biped_slide.controller.pd import saturated_pd
from biped_slide.controller.qp import Layout, QPContext, WholeBodyQP, paper_constraints
from biped_slide.controller.stopping import should_prepare_stop
from biped_slide.controller.torso import equilibrium_offset, torso_recovery_coefficient
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel


@dataclass
class TickRecord:
    """Everything one tick computed, as the paper plots it (SI units).

    ``mu_est`` is mu* of Eq. (15); ``mu_used`` the coefficient the QP used;
    ``E``, ``U``, ``U_ref`` the mode's criterion, equilibrium variable and
    target; ``delta_U`` the torso offset of Eq. (25); ``beta_E``, ``beta_U``
    Eqs. (21)-(22) (``torso_coefficient`` their product); ``*_ref`` the PD
    references; ``slack_U``, ``slack_q`` the QP relaxations; ``force_pred``
    the contact force the QP solution implies; ``tau`` the torque returned.
    """

    t: float
    mode: str
    switched: bool
    foot_speed: float
    mu_est: float
    mu_used: float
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
    q2_ref: float
    q2_dot_ref: float
    q2_ddot_ref: float
    qp_ok: bool
    qp_status: str
    qp_iterations: int
    fallback: bool
    slack_U: float
    slack_q: float
    fx_pred: float
    fy_pred: float
    tau_hip: float
    tau_knee: float

    def as_dict(self) -> dict:
        """The record as a plain dict."""
        return asdict(self)


_NAN = float("nan")


class BalanceController:
    """The sliding/standing balance controller of Lu et al. (2021).

    Parameters
    ----------
    model : BipedModel, optional
        The robot (default: the shipped Table 1 biped).
    config : ControllerConfig, optional
        Parameters (default: the shipped Table 2/3 files).
    terms : TermLibrary, optional
        Compiled or in-process term functions (default:
        :func:`biped_slide.codegen.load_terms`, compiled when a C compiler
        is present).
    dt : float
        Control period, s (1 kHz in the paper).
    explicit_force : bool
        Use the explicit-force QP (F as variables) instead of the paper's
        eliminated form; the torques are the same.
    mode : Mode
        Initial mode.
    """

    def __init__(
        self,
        model: BipedModel | None = None,
        config: ControllerConfig | None = None,
        terms: TermLibrary | None = None,
        dt: float = 1e-3,
        explicit_force: bool = False,
        mode: Mode = Mode.SLIDING,
    ) -> None:
        self.model = model or BipedModel()
        self.config = config or load_config()
        if not (math.isfinite(dt) and dt > 0.0):
            raise BipedSlideError(f"dt must be a positive number of seconds, got {dt!r}")
        self.dt = dt
        m = self.model
        n_act = m.actuation_matrix().shape[1]
        limits = self.config.limits
        if len(limits.tau_max) != n_act:
            raise BipedSlideError(
                f"controller.limits.tau_max has {len(limits.tau_max)} entries, the robot has {n_act} actuated joints"
            )
        self.tau_max = np.array(limits.tau_max)
        self.terms = terms or load_terms(m)
        self._model_terms = self.terms["model_terms"]
        standing_terms = self.terms["standing_terms"]
        self._eq_terms = {
            Mode.SLIDING: self.terms["sliding_terms"],
            Mode.STOPPING: standing_terms,
            Mode.STANDING: standing_terms,
        }
        self.knee_index = m.nq - 1
        self.layout = Layout(m.nq, n_act, explicit_force)
        lower = np.concatenate(
            [
                np.full(m.nq, -limits.qdd_max),
                -self.tau_max,
                np.full(2 if explicit_force else 0, -np.inf),
                np.full(2, -limits.slack_max),
            ]
        )
        mg = m.total_mass * m.gravity
        if explicit_force:
            lower[self.layout.force] = (-10.0 * mg, -10.0 * mg)
        upper = -lower
        # One QP per mode, created once.  Stopping: standing weights, sliding contact.
        self.qps = {
            mode_: WholeBodyQP(
                self.layout,
                paper_constraints(mode_ is Mode.STANDING, explicit_force),
                self.params(mode_).qp.rho_U,
                self.params(mode_).qp.rho_q,
                lower,
                upper,
            )
            for mode_ in Mode
        }
        self.ctx = QPContext.zeros(m.nq, n_act)
        self.ctx.B = m.actuation_matrix().copy()
        self.ctx.mass, self.ctx.gravity = m.total_mass, m.gravity
        self.ctx.knee_index = self.knee_index
        self.friction = FrictionEstimator(self.config.friction, m.total_mass, m.gravity, dt)
        self.switch = ModeSwitch(self.config.switch, mode)
        self.reset(mode)

    def params(self, mode: Mode) -> ModeParams:
        """The parameter set of a mode: Table 2 sliding, Table 3 stopping and standing."""
        return self.config.sliding if mode is Mode.SLIDING else self.config.standing

    @property
    def mode(self) -> Mode:
        """The current mode."""
        return self.switch.mode

    def reset(self, mode: Mode = Mode.SLIDING, mu: float | None = None) -> None:
        """Forget the history (filter, switch, last torque, previous U error)."""
        self.friction.reset(mu)
        self.switch.reset(mode)
        self._u_error_prev = math.inf
        self._tau_last = np.zeros(len(self.tau_max))

    # ------------------------------------------------------------------ tick
    def _fallback(self, t: float, status: str) -> tuple[np.ndarray, TickRecord]:
        """The safe answer to an unusable input: the last good torque, clipped."""
        tau = np.clip(self._tau_last, -self.tau_max, self.tau_max)
        values = {f.name: _NAN for f in fields(TickRecord)}
        values.update(
            t=t,
            mode=self.mode.value,
            switched=False,
            mu_est=self.friction.mu,
            q2_ref=self.config.knee.q2_ref,
            qp_ok=False,
            qp_status=status,
            qp_iterations=0,
            fallback=True,
            tau_hip=float(tau[0]),
            tau_knee=float(tau[-1]),
        )
        return tau, TickRecord(**values)

    def step(self, q: np.ndarray, v: np.ndarray, contact_force: np.ndarray, t: float) -> tuple[np.ndarray, TickRecord]:
        """One control tick.

        Parameters
        ----------
        q, v : numpy.ndarray
            Configuration and velocity (nq each).
        contact_force : numpy.ndarray
            Measured contact force [F_x, F_y] on the robot, N.
        t : float
            Time, s.

        Returns
        -------
        tau : numpy.ndarray
            Joint torques (hip, knee), N m, always finite and within limits.
        record : TickRecord
        """
        try:
            q = np.asarray(q, dtype=float).reshape(self.model.nq)
            v = np.asarray(v, dtype=float).reshape(self.model.nq)
            force = np.asarray(contact_force, dtype=float).reshape(2)
            t = float(t)
        except (TypeError, ValueError):
            return self._fallback(_NAN, "invalid_input")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v)) and math.isfinite(t)):
            return self._fallback(t, "invalid_input")

        m = self.model
        ctx = self.ctx
        D, Cv, G, J, _, J_pc, drift_pc, _, J_rel, drift_rel, _ = self._model_terms(q, v)
        foot_speed = float(J_pc[0] @ v)
        mu_est = self.friction.update(force[0], force[1])
        fy_meas = force[1] if self.friction.valid else m.total_mass * m.gravity
        decel = abs(mu_est) * fy_meas / m.total_mass
        prepare = should_prepare_stop(self.config.stopping, foot_speed, decel)
        switched = self.switch.update(foot_speed, t, prepare)
        if switched:
            self._u_error_prev = math.inf
        mode = self.switch.mode
        p = self.params(mode)
        fr = self.config.friction
        sliding_contact = mode is not Mode.STANDING
        mu_used = mu_est if sliding_contact else fr.friction_margin * fr.mu_0

        qp_, dqp = q[N_BASE:], v[N_BASE:]
        if mode is Mode.SLIDING:
            E, U, _, J_U, Jdot_U_dqp, *_ = self._eq_terms[mode](qp_, dqp, mu_used)
        else:
            E, U, _, J_U, Jdot_U_dqp, *_ = self._eq_terms[mode](qp_, dqp)
        E, U, Jdot_U_dqp = float(E[0, 0]), float(U[0, 0]), float(Jdot_U_dqp[0, 0])
        J_U = J_U[0]
        U_dot = float(J_U @ dqp)

        beta_E, beta_U = torso_recovery_coefficient(E, self._u_error_prev, p.torso)
        coefficient = beta_E * beta_U
        theta, thetadot = q[N_BASE], v[N_BASE]
        delta_U = equilibrium_offset(theta, thetadot, coefficient, p.torso)
        U_ref = -p.epsilon * E - delta_U
        self._u_error_prev = U_ref - U

        U_dot_ref, U_ddot_ref = saturated_pd(U_ref, U, U_dot, p.pd_U)
        q2_ref = self.config.knee.q2_ref
        q2_dot_ref, q2_ddot_ref = saturated_pd(q2_ref, q[self.knee_index], v[self.knee_index], p.pd_knee)

        ctx.D[:] = D
        ctx.h[:] = Cv[:, 0] + G[:, 0]
        ctx.J[:] = J
        ctx.J_pc[:] = J_pc
        ctx.drift_pc[:] = drift_pc[:, 0]
        ctx.J_rel[:] = J_rel
        ctx.drift_rel[:] = drift_rel[:, 0]
        ctx.J_U[:] = J_U
        ctx.Jdot_U_dqp = Jdot_U_dqp
        ctx.U_ddot_ref = U_ddot_ref
        ctx.q2_ddot_ref = q2_ddot_ref
        ctx.mu = mu_used
        ctx.alpha_min, ctx.alpha_max = p.qp.alpha_min, p.qp.alpha_max
        qp = self.qps[mode]
        qp.assemble(ctx)
        sol = qp.solve()
        lay = self.layout
        if sol.ok:
            x = sol.x
            tau = np.clip(x[lay.tau], -self.tau_max, self.tau_max)
            if lay.force is not None:
                fx_pred, fy_pred = x[lay.force]
            else:
                S, s0 = ctx.force_map(not sliding_contact)
                fx_pred, fy_pred = S @ x[lay.qdd] + s0
            self._tau_last = tau
            slack_U, slack_q = float(x[lay.delta_U]), float(x[lay.delta_q])
        else:
            tau = np.clip(self._tau_last, -self.tau_max, self.tau_max)
            fx_pred = fy_pred = slack_U = slack_q = _NAN
        rec = TickRecord(
            t=t,
            mode=mode.value,
            switched=switched,
            foot_speed=foot_speed,
            mu_est=mu_est,
            mu_used=mu_used,
            E=E,
            U=U,
            U_dot=U_dot,
            U_ref=U_ref,
            delta_U=delta_U,
            beta_E=beta_E,
            beta_U=beta_U,
            torso_coefficient=coefficient,
            U_dot_ref=U_dot_ref,
            U_ddot_ref=U_ddot_ref,
            q2_ref=q2_ref,
            q2_dot_ref=q2_dot_ref,
            q2_ddot_ref=q2_ddot_ref,
            qp_ok=sol.ok,
            qp_status=sol.status,
            qp_iterations=sol.iterations,
            fallback=not sol.ok,
            slack_U=slack_U,
            slack_q=slack_q,
            fx_pred=float(fx_pred),
            fy_pred=float(fy_pred),
            tau_hip=float(tau[0]),
            tau_knee=float(tau[-1]),
        )
        return tau, rec
