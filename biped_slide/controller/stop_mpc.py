"""A receding-horizon stop: the whole-body plan of the stop, replanned as the robot moves and tracked between.

The stopping phase of :mod:`~biped_slide.controller.stopping` plans the end of a slide on a point mass (the
capture rate) and lets the QP find the joints.  :class:`StopMPC` asks the whole robot instead: when the
balance controller enters its stopping phase, it plans the stop from the measured state with
:func:`~biped_slide.controller.stop_planner.plan_stop` (Eq. 38 through the CasADi mirror, the ground's
profile, Coulomb's law; a slide that ends, then a stance that comes to rest standing), and every
``replan_period`` it plans again from the state the robot has reached, warm-started from the last plan
(:func:`resampled_guess`), with a cost that settles the torso along the way (``settle_weight``).  Between
two plans :class:`PlanTracker` turns the plan into torques: a small QP that tracks the plan's accelerations
with PD feedback on its configuration, under Eq. (38), the contact the foot is in (sliding on the friction
cone's edge, or still inside the cone) and the torque limits.  Once the robot has stood still for
``settle_time`` with its torso within ``still_torso_deg`` of upright (or ``max_stance`` after the foot
stopped), the balance controller's torque takes over again; it has run every tick meanwhile, so its mode
switch, friction estimate and integrators are current.

What it is for: an answer to "would a stop planned with the whole body's dynamics have held this run?", in
closed loop, in any engine.  It is not a 1 kHz controller: each plan takes IPOPT tenths of a second to
seconds (the first, cold, several seconds), which the simulated robot does not wait for (its summary
reports them).  It reads the ground's profile and friction as the scenario has them (an oracle of the
ground), and its plans take the foot's sphere centre as the point foot (the reference simulator's model).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from biped_slide.config import settings_from_keys
from biped_slide.controller.balance import BalanceController
from biped_slide.controller.formulation import QPProblem
from biped_slide.controller.record import TickRecord
from biped_slide.controller.solvers import ProxSuiteSolver
from biped_slide.controller.stop_planner import StopPlan, StopProblem, plan_stop
from biped_slide.conventions import N_BASE
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel

__all__ = ["GroundProfile", "PlanTracker", "StopMPC", "StopMPCConfig", "resampled_guess"]


@dataclass(frozen=True)
class StopMPCConfig:
    """The receding-horizon stop's settings (scenario keys ``stop_mpc.<name>``; off by default).

    Attributes
    ----------
    enabled : bool
        Run the stop with :class:`StopMPC`.
    replan_period : float
        s between two plans.
    slide_knots, stance_knots : int
        Knots of each plan's slide (while the foot slides) and stance.
    settle_weight : float
        :attr:`~biped_slide.controller.stop_planner.StopProblem.settle_weight`.
    max_iter : int
        IPOPT's iterations for a replan (the first plan, cold, may take six times as many).
    kp, kd : float
        The tracker's feedback on the plan's configuration (1/s^2) and velocity (1/s).
    still_speed : float
        |qd| (the whole velocity vector, m/s and rad/s) below which the robot counts as still.
    still_torso_deg : float
        |theta| within which a still robot is handed back, degrees.
    settle_time : float
        s the foot must have stood before the robot is handed back.
    max_stance : float
        s after the foot stopped when the robot is handed back whatever its state.
    stop_speed : float
        m/s of the foot's sphere centre along the ground below which the tracker takes the foot as standing.
    slide_plan_speed : float
        m/s of the foot below which a plan has no slide (the foot stops at once): a slide of a foot at a crawl
        leaves IPOPT a nearly degenerate problem (a slide step of zero length), which it may not leave in
        thousands of iterations, where a stance-only plan takes tens.
    """

    enabled: bool = False
    replan_period: float = 0.05
    slide_knots: int = 20
    stance_knots: int = 25
    settle_weight: float = 1.0
    max_iter: int = 500
    kp: float = 400.0
    kd: float = 40.0
    still_speed: float = 0.1
    still_torso_deg: float = 3.0
    settle_time: float = 0.3
    max_stance: float = 2.5
    stop_speed: float = 0.02
    slide_plan_speed: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise BipedSlideError(f"stop_mpc.enabled must be true or false, got {self.enabled!r}")
        for name in ("slide_knots", "stance_knots", "max_iter"):
            value = getattr(self, name)
            least = 2 if name == "stance_knots" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < least:
                raise BipedSlideError(f"stop_mpc.{name} must be an integer >= {least}, got {value!r}")
        positive = ("replan_period", "kp", "kd", "still_speed", "still_torso_deg", "max_stance", "stop_speed",
                    "slide_plan_speed")  # fmt: skip
        for name in (*positive, "settle_weight", "settle_time"):
            value, strict = getattr(self, name), name in positive
            number = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
            if not (number and (value > 0 if strict else value >= 0)):
                kind = "a positive number" if strict else "a number >= 0"
                raise BipedSlideError(f"stop_mpc.{name} must be {kind}, got {value!r}")

    @classmethod
    def from_values(cls, values: dict[str, object]) -> StopMPCConfig:
        """From a scenario's flat keys (``stop_mpc.<name>``); absent keys keep their default."""
        return settings_from_keys(cls, "stop_mpc", values, "stop_mpc")


def resampled_guess(plan: StopPlan, elapsed: float, slide_knots: int, stance_knots: int) -> StopPlan:
    """``plan`` ``elapsed`` seconds on, on new knots: a replan's warm start.

    The rest of the plan's slide is spread over ``slide_knots`` knots (none when 0: the foot stands) and its
    stance over ``stance_knots`` (at least 0.25 s of it, the plan's last state held beyond its end); every
    trajectory is interpolated linearly in time.
    """
    rest = max(plan.slide_time_s - elapsed, 0.0) if slide_knots else 0.0
    past = max(elapsed - plan.slide_time_s, 0.0)
    stance = max(plan.stance_time_s - past, 0.25)
    times = [elapsed + k * rest / slide_knots for k in range(slide_knots)] if slide_knots else []
    start = plan.slide_time_s + past
    times += [start + j * stance / stance_knots for j in range(stance_knots + 1)]
    ts = np.minimum(np.array(times), plan.t_s[-1])

    def at(values: np.ndarray) -> np.ndarray:
        values = np.asarray(values, dtype=float)
        if values.ndim == 1:
            return np.interp(ts, plan.t_s, values)
        return np.column_stack([np.interp(ts, plan.t_s, values[:, i]) for i in range(values.shape[1])])

    q = at(plan.q)
    return StopPlan(
        found=plan.found,
        status="guess",
        converged=False,
        max_violation=math.nan,
        iterations=0,
        slide_time_s=rest,
        stance_time_s=stance,
        t_s=ts - ts[0],
        q=q,
        v=at(plan.v),
        qdd=at(plan.qdd),
        tau=at(plan.tau),
        force_tangential_N=at(plan.force_tangential_N),
        force_normal_N=at(plan.force_normal_N),
        torso_peak_deg=float(np.degrees(np.max(np.abs(q[:, N_BASE])))),
    )


class GroundProfile(Protocol):
    """The ground as the stop reads it (a simulation's terrain has both): its profile and its angle."""

    @property
    def vertices(self) -> np.ndarray:
        """The piecewise-linear profile's vertices (x, z), m, x increasing."""
        ...

    def slope_angle(self, x: float) -> float:
        """The ground's angle at x, rad (positive uphill)."""
        ...


class PlanTracker:
    """The torques that follow a plan: one small QP per tick (ProxSuite, dense).

    Variables u = (qdd, tau, F_t, F_n); minimised: |W (qdd - qdd_ref)|^2 with qdd_ref = qdd_plan + kp (q_plan - q) +
    kd (qd_plan - qd) (the base coordinates weighted 1e-4: once the foot's contact is set, the posture and the
    torso fix them), plus 1e-6 |tau|^2 and 1e-8 |F|^2; subject to Eq. (38) with the force F_t t + F_n n on the
    ground's tangent and normal, the foot's sphere centre kept on the ground (sliding: its normal acceleration
    zero and F_t = -s mu F_n against its motion) or still (standing: its acceleration -20 its velocity and
    |F_t| <= mu F_n), the torque limits and F_n >= 0.
    """

    def __init__(self, model: BipedModel, kp: float, kd: float) -> None:
        self.model = model
        self.kp, self.kd = float(kp), float(kd)
        self.B = np.asarray(model.actuation_matrix(), dtype=float)
        nq, na = model.nq, self.B.shape[1]
        self._nq, self._na = nq, na
        n = nq + na + 2
        weights = np.ones(nq)
        weights[:N_BASE] = 1e-4
        self._weights = weights
        H = np.zeros((n, n))
        H[:nq, :nq] = np.diag(weights)
        H[nq : nq + na, nq : nq + na] = 1e-6 * np.eye(na)
        H[nq + na :, nq + na :] = 1e-8 * np.eye(2)
        limits = np.asarray(model.torque_limits, dtype=float)
        lower = np.concatenate([np.full(nq, -1e20), -limits, [-1e20, 0.0]])
        upper = np.concatenate([np.full(nq, 1e20), limits, [1e20, 1e20]])
        self.problem = QPProblem(
            H=np.asfortranarray(H), g=np.zeros(n), A=np.asfortranarray(np.zeros((nq + 2, n))), b=np.zeros(nq + 2),
            C=np.asfortranarray(np.zeros((2, n))), l=np.full(2, -1e20), u=np.zeros(2), lower=lower, upper=upper,
            variable_cost=True,
        )  # fmt: skip
        self.solver = ProxSuiteSolver(n, nq + 2, 2, hot_start=False)

    def torque(
        self, q: np.ndarray, v: np.ndarray, reference: tuple[np.ndarray, np.ndarray, np.ndarray], angle: float,
        mu: float, sliding: bool,
    ) -> np.ndarray | None:  # fmt: skip
        """Joint torques toward ``reference`` = (q, qd, qdd) of the plan, or None when the QP fails."""
        m, nq, na = self.model, self._nq, self._na
        t_hat = np.array([math.cos(angle), math.sin(angle)])
        n_hat = np.array([-math.sin(angle), math.cos(angle)])
        J = m.contact_jacobian(q)
        J_c, drift_c = m.contact_point_jacobian(q), m.contact_point_drift(q, v)
        q_ref, v_ref, a_ref = reference
        target = a_ref + self.kp * (q_ref - q) + self.kd * (v_ref - v)
        p = self.problem
        p.g[:] = 0.0
        p.g[:nq] = -self._weights * target
        A, b, C = p.A, p.b, p.C  # refilled in place each tick
        A[:] = 0.0
        A[:nq, :nq] = m.mass_matrix(q)
        A[:nq, nq : nq + na] = -self.B
        A[:nq, nq + na] = -(J.T @ t_hat)
        A[:nq, nq + na + 1] = -(J.T @ n_hat)
        b[:] = 0.0
        b[:nq] = -(m.coriolis_vector(q, v) + m.gravity_vector(q))
        C[:] = 0.0
        speed = float(t_hat @ (J_c @ v))
        if sliding:
            A[nq, :nq] = n_hat @ J_c
            b[nq] = -(n_hat @ drift_c)
            A[nq + 1, nq + na] = 1.0
            A[nq + 1, nq + na + 1] = (1.0 if speed >= 0.0 else -1.0) * mu
            p.u[:] = 1e20  # no cone rows: the force is on its edge
        else:
            centre_v = J_c @ v
            for row, d in ((nq, t_hat), (nq + 1, n_hat)):
                A[row, :nq] = d @ J_c
                b[row] = -(d @ drift_c) - 20.0 * (d @ centre_v)
            C[0, nq + na], C[0, nq + na + 1] = 1.0, -mu  # F_t - mu F_n <= 0
            C[1, nq + na], C[1, nq + na + 1] = -1.0, -mu  # -F_t - mu F_n <= 0
            p.u[:] = 0.0
        solution = self.solver.solve(p)
        if not solution.ok or not np.all(np.isfinite(solution.x)):
            return None
        return np.clip(solution.x[nq : nq + na], -np.asarray(m.torque_limits), np.asarray(m.torque_limits))


def _reference(plan: StopPlan, tp: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The plan at time ``tp``: q and qd interpolated linearly, qdd of the knot interval (held past the end)."""
    t = plan.t_s
    tp = min(max(tp, 0.0), float(t[-1]))
    i = min(int(np.searchsorted(t, tp, side="right")) - 1, len(t) - 2)
    a = (tp - t[i]) / max(t[i + 1] - t[i], 1e-12)
    return (1 - a) * plan.q[i] + a * plan.q[i + 1], (1 - a) * plan.v[i] + a * plan.v[i + 1], plan.qdd[i]


class StopMPC:
    """A balance controller whose stopping phase is planned with the whole body and replanned as it goes.

    It has the controller's ``step``, ``dt``, ``model`` and ``tau_max``, so that
    :func:`~biped_slide.sim.runner.run_closed_loop` runs it as it runs the controller (in Python: it has no
    C tick).  The balance controller runs every tick; its torque is applied except from its first stopping
    tick, where a plan is found, until the robot is handed back (see the module docstring).

    Parameters
    ----------
    controller : BalanceController
        The balance controller.
    ground : GroundProfile
        The ground: its profile's vertices and its angle at a point (a scenario's terrain).
    friction : callable
        mu(x): the ground's friction at the contact point's x.
    config : StopMPCConfig
    """

    def __init__(
        self,
        controller: BalanceController,
        ground: GroundProfile,
        friction: Callable[[float], float],
        config: StopMPCConfig,
    ) -> None:
        vertices = np.asarray(ground.vertices, dtype=float)
        if vertices.ndim != 2 or vertices.shape[1] != 2 or len(vertices) < 2 or np.any(np.diff(vertices[:, 0]) <= 0.0):
            raise BipedSlideError(
                f"stop_mpc: the ground must be (n >= 2, 2) vertices with x increasing, got {vertices!r}"
            )
        self.controller = controller
        self.model: BipedModel = controller.model
        self.dt = controller.dt
        self.tau_max = controller.tau_max
        self.ground = vertices
        self.slope_angle = ground.slope_angle
        self._straight = bool(np.allclose(np.diff(np.diff(vertices[:, 1]) / np.diff(vertices[:, 0])), 0.0))
        self.friction = friction
        self.config = config
        self.tracker = PlanTracker(self.model, config.kp, config.kd)
        self.state = "waiting"  # -> "tracking" -> "done"
        self.plan: StopPlan | None = None
        self._origin = 0.0  # when the current plan's clock read 0
        self._first_stop: float | None = None  # when the foot stopped
        self._last_plan = -math.inf
        self.summary: dict = {"plans": 0, "plans_found": 0, "plan_wall_s": [], "start_s": None, "end_s": None,
                              "tracker_failures": 0, "first_plan_found": None}  # fmt: skip

    def native_tick(self) -> None:
        """No C tick: the loop runs in Python."""
        return None

    def _problem(self, q: np.ndarray, v: np.ndarray, slide_knots: int, angle: float, mu: float) -> StopProblem:
        c = self.config
        return StopProblem(
            q0=q, v0=v, slope=angle, mu=mu, slide_knots=slide_knots, stick_knots=c.stance_knots,
            ground=None if self._straight else self.ground, settle_weight=c.settle_weight,
        )  # fmt: skip

    def _plan(self, q: np.ndarray, v: np.ndarray, t: float, speed: float, angle: float, mu: float) -> bool:
        c = self.config
        n1 = c.slide_knots if self._first_stop is None and abs(speed) > c.slide_plan_speed else 0
        start = time.perf_counter()
        # a foot at a crawl may stop at once: IPOPT finds that without a slide, so a plan with one is retried without
        for knots in (n1, 0) if n1 else (0,):
            guess = resampled_guess(self.plan, self._plan_time(t), knots, c.stance_knots) if self.plan else None
            max_iter = c.max_iter if guess is not None else 6 * c.max_iter
            plan = plan_stop(self.model, self._problem(q, v, knots, angle, mu), max_iter=max_iter, guess=guess)
            if plan.found:
                break
        self.summary["plan_wall_s"].append(time.perf_counter() - start)
        self.summary["plans"] += 1
        self._last_plan = t
        if not plan.found:
            return False
        self.summary["plans_found"] += 1
        self.plan, self._origin = plan, t
        return True

    def _plan_time(self, t: float) -> float:
        """Where on the current plan the robot is: its clock, held at the end of the plan's slide while the foot
        still slides beyond it (:meth:`step` moves the clock to the stance's start when the foot stops)."""
        assert self.plan is not None
        if self._first_stop is None and self.plan.slide_time_s > 0.0:
            return min(t - self._origin, self.plan.slide_time_s)
        return t - self._origin

    def step(self, q: np.ndarray, v: np.ndarray, contact_force: np.ndarray, t: float) -> tuple[np.ndarray, TickRecord]:
        """One tick: the balance controller's, then (while a plan holds the robot) the tracked plan's torque."""
        tau, record = self.controller.step(q, v, contact_force, t)
        if self.state == "done" or (self.state == "waiting" and record.mode != "stopping"):
            return tau, record
        q = np.asarray(q, dtype=float).reshape(self.model.nq)
        v = np.asarray(v, dtype=float).reshape(self.model.nq)
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            return tau, record
        x = float(self.model.contact_point(q)[0])
        angle, mu = float(self.slope_angle(x)), float(self.friction(x))
        speed = float(np.array([math.cos(angle), math.sin(angle)]) @ (self.model.contact_point_jacobian(q) @ v))
        sliding = self._first_stop is None and abs(speed) > self.config.stop_speed
        if not sliding and self._first_stop is None:
            self._first_stop = t
            if self.plan is not None:  # the plan's stance begins now, whenever its slide was to end
                self._origin = t - self.plan.slide_time_s
        if self.state == "waiting":
            self.summary["start_s"] = t
            found = self._plan(q, v, t, speed, angle, mu)
            self.summary["first_plan_found"] = found
            if not found:
                self.state = "done"
                self.summary["end_s"] = t
                return tau, record
            self.state = "tracking"
        elif t - self._last_plan >= self.config.replan_period - 1e-9:
            self._plan(q, v, t, speed, angle, mu)
        c = self.config
        if self._first_stop is not None and t - self._first_stop >= c.settle_time:
            still = abs(q[N_BASE]) < math.radians(c.still_torso_deg) and float(np.linalg.norm(v)) < c.still_speed
            if still or t - self._first_stop >= c.max_stance:
                self.state = "done"
                self.summary["end_s"] = t
                return tau, record
        reference = _reference(self.plan, self._plan_time(t))
        tracked = self.tracker.torque(q, v, reference, angle, mu, sliding)
        if tracked is None:
            self.summary["tracker_failures"] += 1
            return tau, record
        return tracked, replace(record, tau=tuple(float(x) for x in tracked))

    def report(self) -> dict:
        """The run's plans: how many, how many found, their wall times (s), and when the plans held the robot."""
        walls = np.asarray(self.summary["plan_wall_s"], dtype=float)
        out = {k: v for k, v in self.summary.items() if k != "plan_wall_s"}
        out["plan_wall_median_s"] = float(np.median(walls)) if walls.size else None
        out["plan_wall_max_s"] = float(walls.max()) if walls.size else None
        out["first_plan_wall_s"] = float(walls[0]) if walls.size else None
        out["state"] = self.state
        return out
