"""A model-consistent reference simulator with an exact point contact.

It integrates the model's own dynamics, Eq. (38),

    D qdd + C qd + G = B tau + J_c^T F (+ J_p^T f_push),

with the controller's contact model (docs/conventions.md), on any
piecewise-linear terrain (:mod:`biped_slide.sim.terrain`).  The foot is a
sphere of radius r about the centre c; the ground point nearest to c gives
the normal n and tangent t, and the gap is phi = |c - ground| - r.  The
force acts on the foot's material point c - r n (J_c); the contact
conditions constrain the sphere's centre:

* **sliding**: phi stays zero (the centre follows the ground, or an arc of
  radius r around a convex kink), F = F_n (n - mu(s) sign(t . c_dot) t)
  (Coulomb, Eq. 7);
* **sticking**: c is fixed; kept while |t . F| <= mu n . F, else the foot
  slips opposite to the friction force;
* **flight**: F_n would be negative (the ground cannot pull), so F = 0
  until the sphere touches the ground again.

On flat ground, n = UP and c - r n is the contact point p_c, so this is the
model of the controller exactly.  A touchdown, or the sphere meeting a
concave kink (a new slope it moves into), is an inelastic impact: an
impulse through J_c along n - mu t (or, if that would reverse the slide, one
that stops the centre) removes the approach velocity.  A slide sticks when
t . c_dot changes sign within a step.  Torques are held over each control
period; the state is integrated with semi-implicit Euler at ``substeps``
internal steps; constraint drift is removed by Baumgarte stabilisation.
An optional external force f in the plane at a point of a link (a push,
:meth:`ReferenceSimulator.apply_external_force`) adds J_p^T f to the
dynamics, J_p the Jacobian of that point.

A fall: the torso beyond 90 degrees, a joint below the ground, or the foot
off the ground for longer than ``max_airborne``.

Two backends run the same physics:

* ``"compiled"`` (the default when a C compiler is found and mu is a
  constant or a :class:`~biped_slide.sim.terrain.Friction`): a whole
  control period is one call of ``reference.c``, compiled with the
  generated C of the model's terms, kinematics and push Jacobian
  (:mod:`biped_slide.sim.reference_compiled`);
* ``"python"``: the methods below, NumPy and Pinocchio, the readable twin
  the compiled step is tested against (``tests/test_reference_compiled.py``:
  the same state to 1e-12 after a step in every contact phase, the same
  closed loop to 1e-11 in q over 0.5 s, the same scenario metrics to the
  report's three digits).  They agree to rounding, not bit for bit (LAPACK's
  LU against plain elimination, Pinocchio's kinematics against the
  generated ones).

One control period (10 substeps) takes about 11 us in the compiled backend
against about 2 ms in the Python one (a shared 2-core machine; the
benchmarks' ``reference_step`` measures it on recorded states), so a
closed-loop run is bounded by the controller's tick (docs/experiments.md).

This isolates the controller from a physics engine's contact artefacts:
what the QP predicts is what happens, up to the integration step.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from biped_slide import build
from biped_slide.conventions import PLANE
from biped_slide.errors import BipedSlideError, CodegenError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.providers import compiled_provider
from biped_slide.sim.native import FaultSetup, LoopBuffers, LoopChunk, checked_tick
from biped_slide.sim.terrain import Closest, Friction, FrictionAlong, Terrain
from biped_slide.terms import ModelTerms, TermProvider

if TYPE_CHECKING:
    from biped_slide.controller.balance import BalanceController

#: Normal approach speed above which contact with a new face is an impact, m/s (slower
#: approaches, e.g. numerical drift, are left to the Baumgarte stabilisation).
IMPACT_SPEED = 0.05
#: The backends: ``auto`` is ``compiled`` when possible, else ``python``.
BACKENDS = ("auto", "compiled", "python")
#: The backend of a simulator constructed without one.
DEFAULT_BACKEND = "auto"


@dataclass
class ContactState:
    """Contact phase and, while sticking, the anchor of the sphere's centre."""

    sticking: bool = False
    direction: float = 1.0
    anchor: np.ndarray | None = None
    airborne: bool = False
    lifted: bool = False


@dataclass(frozen=True)
class _Push:
    """An external force [F_x, F_y] (N, world) at ``point`` (m, in the frame of link ``link``)."""

    link: str
    frame: int
    joint: int
    point: np.ndarray
    point_in_joint: np.ndarray
    force: np.ndarray


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def _vector(name: str, value: object, size: int) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise BipedSlideError(f"{name} must be {size} numbers, got {value!r}") from None
    if arr.shape != (size,) or not np.all(np.isfinite(arr)):
        raise BipedSlideError(f"{name} must be {size} finite numbers, got {np.asarray(value).tolist()!r}")
    return arr


class ReferenceSimulator:
    """Point-contact simulation of the model's own dynamics on a terrain.

    Parameters
    ----------
    model : BipedModel
        The robot.
    mu : float, Friction or callable
        Friction coefficient: a constant, a
        :class:`~biped_slide.sim.terrain.Friction` (mu(s) along this
        simulator's terrain), what :meth:`Friction.on` returns, or any
        function of the foot's ground coordinate x (m; Python backend only).
    dt : float
        Control period, s.
    substeps : int
        Internal integration steps per control period.
    provider : TermProvider, optional
        Where the Python backend's model terms come from (default: the
        compiled ones, :func:`biped_slide.providers.compiled_provider`).  A
        provider shared with the controller is fine: each use of its record
        ends before the next call.  The compiled backend calls the same
        generated ``model_terms`` in its own library.
    baumgarte : float
        Time constant of the constraint stabilisation, s.
    terrain : Terrain, optional
        Ground profile (default flat).
    max_airborne : float
        Longest flight before the run counts as a fall, s.
    backend : str, optional
        ``"compiled"``, ``"python"`` or ``"auto"`` (default
        :data:`DEFAULT_BACKEND`): ``auto`` compiles when there is a C compiler
        and mu is a constant or a Friction.  When ``compiled`` is asked for
        and is not possible, the Python backend runs, with a warning.

    Attributes
    ----------
    backend : str
        The backend in use, ``"compiled"`` or ``"python"``.
    """

    def __init__(
        self,
        model: BipedModel,
        mu: float | Friction | FrictionAlong | Callable[[float], float],
        dt: float = 1e-3,
        substeps: int = 10,
        provider: TermProvider | None = None,
        baumgarte: float = 0.01,
        terrain: Terrain | None = None,
        max_airborne: float = 0.3,
        backend: str | None = None,
    ) -> None:
        if isinstance(substeps, bool) or not isinstance(substeps, int | np.integer) or substeps < 1:
            raise BipedSlideError(f"substeps must be an integer >= 1, got {substeps!r}")
        if not (math.isfinite(dt) and dt > 0):
            raise BipedSlideError(f"dt must be positive, got {dt!r}")
        if not (math.isfinite(max_airborne) and max_airborne > 0):
            raise BipedSlideError(f"max_airborne must be positive, got {max_airborne!r}")
        if not (isinstance(baumgarte, int | float) and math.isfinite(baumgarte) and baumgarte > 0):
            raise BipedSlideError(f"baumgarte must be a positive time constant in s, got {baumgarte!r}")
        requested = DEFAULT_BACKEND if backend is None else backend
        if requested not in BACKENDS:
            raise BipedSlideError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
        self.model = model
        self.dt = dt
        self.substeps = int(substeps)
        self.h = dt / substeps
        self.terrain = terrain or Terrain.flat()
        self.max_airborne = max_airborne
        self.kp = 1.0 / baumgarte**2
        self.kd = 2.0 / baumgarte
        self.B = model.actuation_matrix()
        self.r = model.foot_radius
        self._n_act = self.B.shape[1]
        compiled_mu = self._friction_spec(mu)  # sets self.mu_fn
        self._t0, self._ticks = 0.0, 0  # t = t0 + ticks * dt, not a running sum
        self.t = 0.0
        self._push: _Push | None = None
        self._anchored = False
        self._engine = None
        self.backend = "python"
        if requested != "python":
            self._engine = self._compiled_engine(requested, compiled_mu)
        if self._engine is not None:
            self.backend = "compiled"
            self.provider = provider
            # read-only views of the buffers the C step writes (change the state with reset)
            self._q, self._v, self._force = (
                _read_only(a) for a in (self._engine.q, self._engine.v, self._engine.force)
            )
            self._tau = self._engine.tau
            return
        self.provider = provider if provider is not None else compiled_provider(model, ())
        self._f = self.provider.model_terms
        # Angular-velocity row of the calf: J (material point c - r UP) = J_pc + [r; 0] J_w.
        q0 = np.zeros(model.nq)
        t0 = self._f(q0, q0)
        self._J_w = (t0.J[0] - t0.J_pc[0]) / self.r if self.r > 0 else np.zeros(model.nq)
        self._q = np.zeros(model.nq)
        self._v = np.zeros(model.nq)
        self._force = np.zeros(2)
        self._contact = ContactState()
        self._airborne_time = 0.0
        self._update_geometry()

    # ----------------------------------------------------------------- set-up
    def _friction_spec(self, mu: object) -> float | tuple[Friction, Terrain] | None:
        """Set :attr:`mu_fn`; return what the compiled backend takes (None: a Python callable)."""
        if isinstance(mu, Friction):
            mu = mu.on(self.terrain)
        if isinstance(mu, FrictionAlong):
            self.mu_fn: Callable[[float], float] = mu
            return (mu.friction, mu.terrain)
        if callable(mu):
            self.mu_fn = mu
            return None
        try:
            value = float(mu)
        except (TypeError, ValueError):
            raise BipedSlideError(f"mu must be a number, a Friction or a function of x, got {mu!r}") from None
        if not (math.isfinite(value) and value >= 0.0):
            raise BipedSlideError(f"mu must be finite and >= 0, got {mu!r}")
        self.mu_fn = lambda _x, _m=value: _m
        return value

    def _compiled_engine(self, requested: str, spec: float | tuple | None):
        """The compiled backend, or None (with a warning when it was asked for or a build failed)."""
        if spec is None:
            reason = "mu is a Python function (only a constant or a Friction is compiled)"
        elif build.find_compiler() is None:
            reason = "no C compiler found"
        else:
            from biped_slide.sim.reference_compiled import CompiledReference

            try:
                return CompiledReference(
                    self.model, self.terrain, spec, dt=self.dt, substeps=self.substeps, kp=self.kp, kd=self.kd,
                    max_airborne=self.max_airborne, impact_speed=IMPACT_SPEED,
                )  # fmt: skip
            except CodegenError as exc:
                reason = f"the compiled step cannot be built ({exc})"
        if requested == "compiled" or spec is not None:
            warnings.warn(f"reference simulator: {reason}; using the Python backend (slower)", RuntimeWarning, 3)
        return None

    # ----------------------------------------------------------------- state
    @property
    def q(self) -> np.ndarray:
        """Configuration now (the compiled backend's: a read-only view of its buffer; change it with reset)."""
        return self._q

    @property
    def v(self) -> np.ndarray:
        """Velocity now (as :attr:`q`)."""
        return self._v

    @property
    def force(self) -> np.ndarray:
        """The contact force [F_x, F_y] (N) of the last internal step (zero after :meth:`reset`)."""
        return self._force

    @property
    def contact(self) -> ContactState:
        """The contact phase (the compiled backend's: a snapshot)."""
        e = self._engine
        if e is None:
            return self._contact
        s = e.s
        anchor = np.array(s.anchor[:]) if self._anchored else None
        return ContactState(bool(s.sticking), float(s.direction), anchor, bool(s.airborne), bool(s.lifted))

    @property
    def airborne_time(self) -> float:
        """How long the foot has been off the ground, s."""
        return self._airborne_time if self._engine is None else float(self._engine.s.airborne_time)

    # ----------------------------------------------------------------- geometry
    def centre(self) -> np.ndarray:
        """Centre of the foot sphere [x, z], m."""
        if self._engine is not None:
            return np.array(self._engine.s.c[:])
        return self._c.copy()

    def _update_geometry(self) -> None:
        """The sphere's centre and the nearest ground point, once per new configuration."""
        self._c = self.model.foot_centre(self._q)
        self._g = self.terrain.closest(self._c)
        self._mu = float(self.mu_fn(float(self._c[0])))

    def _ground(self) -> Closest:
        return self._g

    def _force_jacobian(self, J_pc: np.ndarray, n: np.ndarray) -> np.ndarray:
        """Jacobian of the material point c - r n (where the ground pushes)."""
        return J_pc + self.r * np.outer([n[1], -n[0]], self._J_w)

    def reset(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> None:
        """Start at (q, v); the contact sticks if the sphere's centre is at rest.  Removes any external force."""
        q = self.model.check_q(q)
        v = self.model.check_v(v)
        self.t = float(t)
        self._t0, self._ticks = self.t, 0
        self._anchored = True
        self.clear_external_force()
        if self._engine is not None:
            self._engine.reset(q, v)
            return
        self._q = q.copy()
        self._v = v.copy()
        self._reset_python()

    def _reset_python(self) -> None:
        self._update_geometry()
        g = self._ground()
        cdot = self._f(self._q, self._v).J_pc @ self._v
        s = float(g.tangent @ cdot)
        airborne = g.distance - self.r > 1e-6
        self._contact = ContactState(
            sticking=abs(s) < 1e-9 and not airborne,
            direction=1.0 if s >= 0 else -1.0,
            anchor=self.centre().copy(),
            airborne=airborne,
        )
        self._force = np.zeros(2)
        self._airborne_time = 0.0

    def contact_point(self) -> np.ndarray:
        """Current contact point [x, y], m (lowest point of the sphere)."""
        return self.model.contact_point(self._q)

    def mu_at_foot(self) -> float:
        """Friction coefficient under the foot now."""
        return self._mu if self._engine is None else self._engine.s.mu

    # ----------------------------------------------------------------- external force
    def apply_external_force(self, link: str, point: np.ndarray, force: np.ndarray) -> None:
        """Push: the force [F_x, F_y] (N, paper plane) at ``point`` (m, in the frame of ``link``) from now on.

        It adds J_p(q)^T f to the dynamics at every internal step, J_p the
        Jacobian (2 x nq) of the point, until it is changed,
        :meth:`clear_external_force` is called or the simulator is reset.

        Raises
        ------
        BipedSlideError
            For a link the robot does not have (the message lists its links),
            or a point or force that is not 3 (2) finite numbers.
        """
        from biped_slide.sim.reference_compiled import joint_of_link

        frame, joint, placement = joint_of_link(self.model, link)
        p = _vector("point", point, 3)
        f = _vector("force", force, 2)
        in_joint = np.asarray(placement.act(p), dtype=float)
        self._push = _Push(link, frame, joint, p, in_joint, f)
        if self._engine is not None:
            self._engine.set_push(joint, in_joint, f)

    def clear_external_force(self) -> None:
        """No external force from now on."""
        self._push = None
        if self._engine is not None:
            self._engine.clear_push()

    def external_generalized_force(self) -> np.ndarray:
        """J_p(q)^T f of the external force at the current q (zeros without one), N / N m."""
        if self._engine is not None:
            return self._engine.push_generalized_force()
        if self._push is None:
            return np.zeros(self.model.nq)
        return self._push_jacobian(self._q).T @ self._push.force

    def _push_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian (2 x nq) of the pushed point, from Pinocchio's frame Jacobian of its link."""
        m, push = self.model, self._push
        pin.computeJointJacobians(m.model, m.data, q)
        pin.updateFramePlacements(m.model, m.data)
        J6 = pin.getFrameJacobian(m.model, m.data, push.frame, pin.LOCAL_WORLD_ALIGNED)
        offset = m.data.oMf[push.frame].rotation @ push.point  # from the frame's origin to the point, world
        return PLANE @ (J6[:3] - pin.skew(offset) @ J6[3:])

    # ----------------------------------------------------------------- dynamics (Python backend)
    def _accelerations(self, tau: np.ndarray, terms: ModelTerms) -> tuple[np.ndarray, np.ndarray]:
        D, J_pc, drift_pc = terms.D, terms.J_pc, terms.drift_pc
        nq = self.model.nq
        rhs = self.B @ tau - terms.Cv - terms.G
        if self._push is not None:
            rhs = rhs + self._push_jacobian(self._q).T @ self._push.force
        c = self._contact
        if c.airborne:
            return np.linalg.solve(D, rhs), np.zeros(2)
        g = self._ground()
        n, tan = g.normal, g.tangent
        cpos = self._c
        cdot = J_pc @ self._v
        J_f = self._force_jacobian(J_pc, n)
        mu = self._mu
        if c.sticking:
            K = np.zeros((nq + 2, nq + 2))
            K[:nq, :nq] = D
            K[:nq, nq:] = -J_f.T
            K[nq:, :nq] = J_pc
            target = -drift_pc - self.kd * cdot - self.kp * (cpos - c.anchor)
            sol = np.linalg.solve(K, np.concatenate([rhs, target]))
            F = sol[nq:]
            fn, ft = float(n @ F), float(tan @ F)
            if fn < 0.0:
                return self._lift_off(rhs, D)
            if abs(ft) <= mu * fn + 1e-9:
                return sol[:nq], F
            c.sticking = False
            c.direction = -1.0 if ft > 0 else 1.0
        dirn = n - mu * c.direction * tan
        curvature = (float(tan @ cdot) ** 2 / g.distance) if g.at_vertex and g.distance > 0 else 0.0
        K = np.zeros((nq + 1, nq + 1))
        K[:nq, :nq] = D
        K[:nq, nq] = -J_f.T @ dirn
        K[nq, :nq] = n @ J_pc
        gap = g.distance - self.r
        target = -(n @ drift_pc) - curvature - self.kd * float(n @ cdot) - self.kp * gap
        sol = np.linalg.solve(K, np.concatenate([rhs, [target]]))
        if sol[nq] < 0.0:
            return self._lift_off(rhs, D)
        return sol[:nq], dirn * sol[nq]

    def _lift_off(self, rhs: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The ground would have to pull: the foot leaves it."""
        self._contact.airborne = True
        self._contact.sticking = False
        self._contact.lifted = True
        return np.linalg.solve(D, rhs), np.zeros(2)

    def _impulse(self, terms: ModelTerms, g: Closest, stop: bool) -> None:
        """Inelastic impact: remove the centre's approach velocity along n (stop=False) or all of it (stop=True)."""
        D, J_pc = terms.D, terms.J_pc
        n, tan = g.normal, g.tangent
        J_f = self._force_jacobian(J_pc, n)
        Dinv_JT = np.linalg.solve(D, J_f.T)
        A = J_pc @ Dinv_JT
        cdot = J_pc @ self._v
        c = self._contact
        mu = self._mu
        if not stop:
            s = float(tan @ cdot)
            direction = 1.0 if s >= 0 else -1.0
            dirn = n - mu * direction * tan
            p_n = -float(n @ cdot) / float(n @ A @ dirn)
            v_new = self._v + Dinv_JT @ (p_n * dirn)
            if float(tan @ (J_pc @ v_new)) * direction > 0.0:
                self._v = v_new
                c.sticking, c.direction, c.airborne = False, direction, False
                return
        P = np.linalg.solve(A, -cdot)
        self._v = self._v + Dinv_JT @ P
        c.sticking, c.airborne = True, False
        c.anchor = self.centre().copy()

    def step(self, tau: np.ndarray) -> np.ndarray:
        """Advance one control period under torques ``tau``; return the contact force.

        The returned force [F_x, F_y] (N, on the robot, world frame) is that of
        the last internal step, as a force sensor sampled at the tick would give it.
        """
        e = self._engine
        if e is None:
            self._step_python(self._checked_tau(tau))
        else:
            if type(tau) is np.ndarray and tau.shape == self._tau.shape:
                self._tau[:] = tau
            else:
                self._tau[:] = self._checked_tau(tau)
            rc = e.step()
            if rc != 0:
                if rc == 1:
                    self._checked_tau(tau)
                raise BipedSlideError(
                    f"the contact system is singular at t = {self.t + self.dt:.6g} s (q = {self._q.tolist()})"
                )
        self._ticks += 1
        self.t = self._t0 + self._ticks * self.dt
        return self._force.copy()

    def _checked_tau(self, tau: object) -> np.ndarray:
        try:
            arr = np.asarray(tau, dtype=float)
        except (TypeError, ValueError):
            raise BipedSlideError(f"torque must be {self._n_act} numbers, got {tau!r}") from None
        if arr.shape != (self._n_act,):
            raise BipedSlideError(f"torque must have shape ({self._n_act},), got {np.asarray(tau).tolist()!r}")
        if not np.all(np.isfinite(arr)):
            raise BipedSlideError(f"torque must be finite, got {arr.tolist()}")
        return arr

    def _step_python(self, tau: np.ndarray) -> None:
        """One control period of the Python backend (``reference.c``'s bs_ref_step mirrors it)."""
        terms = None  # model terms at the current (q, v), evaluated once per state
        c = self._contact
        for _ in range(self.substeps):
            if terms is None:
                terms = self._f(self._q, self._v)
            qdd, F = self._accelerations(tau, terms)
            self._v = self._v + self.h * qdd
            self._q = self._q + self.h * self._v
            self._update_geometry()
            self._force = F
            terms = self._f(self._q, self._v)
            g = self._ground()
            approach = float(g.normal @ (terms.J_pc @ self._v))
            if c.airborne:
                if g.distance - self.r <= 0.0 and approach < 0.0:
                    self._impulse(terms, g, stop=False)
                    terms = None
            elif approach < -IMPACT_SPEED:
                self._impulse(terms, g, stop=c.sticking)
                terms = None
            elif not c.sticking:
                s = float(g.tangent @ (terms.J_pc @ self._v))
                if s * c.direction <= 0.0:
                    self._impulse(terms, g, stop=True)
                    terms = None
        self._airborne_time = self._airborne_time + self.dt if c.airborne else 0.0

    # ----------------------------------------------------------------- the loop in C
    def can_run_native(self) -> bool:
        """Whether :meth:`run_native` can run: the compiled backend, no push."""
        return self._engine is not None and self._push is None

    def run_native(
        self, controller: BalanceController, n: int, force: np.ndarray, faults: FaultSetup | None = None
    ) -> LoopChunk:
        """The closed loop in C for at most ``n`` ticks: the controller's C tick, then this simulator's step.

        Each tick is what the runner's Python loop does over :meth:`step`,
        with ``faults`` between the two (``bs_ref_run`` in ``reference.c``,
        the same bits); it stops after the step from which :meth:`fall_reason`
        names a fall.  ``force`` must be :attr:`force` (the last internal
        step's, which the loop reads).

        Raises
        ------
        BipedSlideError
            When it cannot run (:meth:`can_run_native`, a controller without a C
            tick), or for a contact system the step could not solve.
        """
        from biped_slide.sim.reference_compiled import Loop

        tick = checked_tick(controller, n, self.can_run_native(), "the compiled reference simulator and no push")
        if not np.array_equal(np.asarray(force, dtype=float), self._force):
            raise BipedSlideError("run_native reads the last step's force: pass the simulator's own force")
        buffers = LoopBuffers.allocate(tick, n, self.model.nq, len(controller.tau_max), faults)
        loop = Loop(io=buffers.io, t0=self._t0, dt=self.dt, ticks=self._ticks)
        done = self._engine.run(loop, n)
        self._ticks = int(loop.ticks)
        self.t = self._t0 + self._ticks * self.dt
        return buffers.chunk(controller, done, self._force)

    def close(self) -> None:
        """Nothing to release (the protocol's :meth:`~biped_slide.sim.engine.Engine.close`)."""

    # ----------------------------------------------------------------- falls
    def fall_reason(self) -> str | None:
        """Why the robot has fallen, or None.

        The torso beyond 90 degrees, a joint below the ground, or the foot off
        the ground for longer than ``max_airborne``.
        """
        code = self._fall_code() if self._engine is None else int(self._engine.s.fall)
        if code == 0:
            return None
        if code == 1:
            return "torso beyond 90 degrees"
        if code == 2:
            return f"foot off the ground for more than {self.max_airborne} s"
        return f"joint {self.model.model.names[N_BASE + 1 + code - 3]} below the ground"

    def _fall_code(self) -> int:
        """0 standing, 1 torso, 2 airborne too long, 3 + k the k-th joint after the base below the ground."""
        theta = self._q[N_BASE]
        if abs(theta) > math.pi / 2:
            return 1
        if self._airborne_time > self.max_airborne + 1e-12:
            return 2
        m = self.model
        pin.forwardKinematics(m.model, m.data, self._q)
        for jid in range(N_BASE + 1, m.model.njoints):
            p = m.data.oMi[jid].translation
            if p[2] < self.terrain.height(p[0]):
                return 3 + jid - (N_BASE + 1)
        return 0
