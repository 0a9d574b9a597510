"""The whole-body QP of Section 3 (Eqs. 28-35, 39-51) as small constraint objects stacked into a problem.

The optimisation variable is u = [qdd, tau, (F), delta_U, delta_q]:

* the paper's **eliminated** form (Eqs. 39-47) substitutes the contact force
  F = m [-mu; 1] (J_y qdd_p + Jdot_y qd_p + g) (sliding) or
  F = m [J_x qdd_p + Jdot_x qd_p; J_y qdd_p + Jdot_y qd_p + g] (standing) into
  Eq. (38), so u = [qdd, tau, delta_U, delta_q] (Eq. 28);
* the **explicit-force** form keeps F as two variables and adds the contact
  rows the substitution implies (``docs/paper-equations.md``): Coulomb
  F_x = -mu F_y and zero vertical acceleration of the contact point while
  sliding, zero acceleration of the contact point while standing.

Both give the same torques (tested).  Each block of rows is a
:class:`Constraint` with a row count and a ``fill`` method that writes its
rows; a constraint may also bring variables of its own (the tasks bring
their relaxations delta_U and delta_q, with their weights, Eqs. 30-31).
:class:`Formulation` only stacks them into a :class:`QPProblem`
(``min 1/2 u^T H u + g^T u`` subject to ``A u = b``, ``l <= C u <= u_up``
and the box ``lower <= u <= upper``), which any solver of
:mod:`biped_slide.controller.solvers` takes.  A researcher adds a
constraint by writing one class and passing it in the list.

The same ``fill`` code, run on object arrays of CasADi expressions, is how
the compiled assembly is generated (:mod:`biped_slide.controller.compiled_qp`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from biped_slide.conventions import N_BASE
from biped_slide.terms import EquationTerms, ModelTerms


@dataclass
class QPContext:
    """Per-tick numbers the constraints read (arrays are overwritten in place).

    Attributes
    ----------
    D, h : numpy.ndarray
        Inertia matrix and h = C qd + G of Eq. (38).
    B : numpy.ndarray
        Actuation matrix.
    J, J_pc, drift_pc : numpy.ndarray
        Material contact Jacobian (force), contact-point Jacobian (constraint)
        and its drift Jdot_pc qd.
    Jdot_v : numpy.ndarray
        The material point's drift Jdot qd (the rolling contact's row).
    J_rel, drift_rel : numpy.ndarray
        [J_x; J_y] (2 x n_posture) and [Jdot_x qd_p, Jdot_y qd_p].
    J_U : numpy.ndarray
        The equilibrium task's row (n_posture): J_U of Eq. (5) for the
        paper's equations, dU/d qd_p for one tracked in velocity.
    Jdot_U_dqp : float
        Its drift.
    U_ddot_ref : float
        The equilibrium task's reference from the PD: Udd_ref (Eqs. 36-37),
        or Ud_ref (Eq. 36) for an equation tracked in velocity.
    posture_ddot_ref : numpy.ndarray
        The posture task's accelerations from the PD, one per posture joint (Eqs. 36-37).
    mu : float
        Friction coefficient of the mode (mu* sliding, the margin-scaled mu_0 standing).
    alpha_min, alpha_max : float
        Normal-force proportions (Eq. 48).
    mass, gravity : float
        Total mass (kg) and gravity (m/s^2).
    model : ModelTerms or None
        This tick's model terms as a named record, for a researcher's
        constraint that reads any of them (``ctx.model.com_rel`` ...).
    equation : EquationTerms or None
        The mode's equation's terms, likewise.
    q, v : numpy.ndarray or None
        This tick's configuration and velocity.
    """

    D: np.ndarray
    h: np.ndarray
    B: np.ndarray
    J: np.ndarray
    J_pc: np.ndarray
    drift_pc: np.ndarray
    J_rel: np.ndarray
    drift_rel: np.ndarray
    J_U: np.ndarray
    Jdot_U_dqp: float = 0.0
    U_ddot_ref: float = 0.0
    posture_ddot_ref: np.ndarray = field(default_factory=lambda: np.zeros(0))
    mu: float = 0.0
    alpha_min: float = 0.5
    alpha_max: float = 2.5
    mass: float = 1.0
    gravity: float = 9.81
    model: ModelTerms | None = None
    equation: EquationTerms | None = None
    q: np.ndarray | None = None
    v: np.ndarray | None = None
    Jdot_v: np.ndarray = field(default_factory=lambda: np.zeros(2))

    @classmethod
    def zeros(cls, nq: int, n_act: int, n_posture_task: int = 1) -> QPContext:
        """A context of the right shapes, filled with zeros (``n_posture_task`` posture-task joints)."""
        npost = nq - N_BASE
        return cls(
            D=np.eye(nq),
            h=np.zeros(nq),
            B=np.zeros((nq, n_act)),
            J=np.zeros((2, nq)),
            J_pc=np.zeros((2, nq)),
            drift_pc=np.zeros(2),
            J_rel=np.zeros((2, npost)),
            drift_rel=np.zeros(2),
            J_U=np.zeros(npost),
            posture_ddot_ref=np.zeros(n_posture_task),
        )

    def set_terms(self, model: ModelTerms, equation: EquationTerms) -> None:
        """Overwrite the model's and the mode's equation terms in place (named records of :mod:`biped_slide.terms`)."""
        self.D[:] = model.D
        self.h[:] = model.Cv + model.G
        self.J[:] = model.J
        self.J_pc[:] = model.J_pc
        self.drift_pc[:] = model.drift_pc
        self.Jdot_v[:] = model.Jdot_v
        self.J_rel[:] = model.J_com_rel
        self.drift_rel[:] = model.com_rel_drift
        self.J_U[:] = equation.task_row
        self.Jdot_U_dqp = equation.task_drift
        self.model, self.equation = model, equation

    def force_map(self, standing: bool, rolling: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """F = S qdd + s0 (N) of the eliminated form: returns (S, s0), S of shape (2, nq).

        F = m (a_com + g) (Newton's law for the CoM), a_com the CoM's acceleration relative to the contact
        point plus the contact point's own.  Standing, the contact point is held (the paper's Eqs. 43-46), or,
        with ``rolling``, the sphere foot rolls on flat ground without slipping: the material point at the
        contact has no horizontal acceleration (J_x qdd + Jdot_x qd = 0) and the sphere's lowest point
        moves with the centre, a_pc,x = (J_pc - J)_x qdd + (Jdot_pc - Jdot)_x qd (-r times the foot's
        angular acceleration).  Substituted into Eq. (38), either map makes the dynamics imply that contact.
        Sliding, F_x = -mu F_y (Eqs. 39-42).
        """
        nq = self.D.shape[0]
        m, g = self.mass, self.gravity
        S = np.zeros((2, nq), dtype=self.D.dtype)  # object dtype when traced symbolically
        if standing:
            S[:, N_BASE:] = m * self.J_rel
            s0 = m * (self.drift_rel + np.array([0.0, g]))
            if rolling:
                S[0, :] = S[0, :] + m * (self.J_pc[0] - self.J[0])
                s0 = s0 + np.array([m * (self.drift_pc[0] - self.Jdot_v[0]), 0.0])
        else:
            row = m * self.J_rel[1]
            S[0, N_BASE:] = -self.mu * row
            S[1, N_BASE:] = row
            fy0 = m * (self.drift_rel[1] + g)
            s0 = np.array([-self.mu * fy0, fy0])
        return S, s0


@dataclass(frozen=True)
class Variable:
    """A block of QP variables a constraint brings (a task's relaxation, for example).

    Attributes
    ----------
    name : str
        Unique among the QP's variables.
    size : int
        Number of entries.
    bound : float
        Box |u| <= bound (inf for none).
    weight : float
        Cost weight w of w |u|^2 (the rho of Eqs. 30-31); 0 for none.
    """

    name: str
    size: int = 1
    bound: float = np.inf
    weight: float = 0.0


@dataclass(frozen=True)
class Layout:
    """Where each block of u lives: qdd, tau, (F), then the constraints' own variables, in order."""

    nq: int
    n_act: int
    explicit_force: bool
    extra: tuple[Variable, ...] = ()
    qdd: slice = field(init=False)
    tau: slice = field(init=False)
    force: slice | None = field(init=False)
    blocks: dict[str, slice] = field(init=False)
    n: int = field(init=False)

    def __post_init__(self) -> None:
        k = self.nq + self.n_act
        blocks = {"qdd": slice(0, self.nq), "tau": slice(self.nq, k)}
        if self.explicit_force:
            blocks["force"] = slice(k, k + 2)
            k += 2
        for var in self.extra:
            if var.name in blocks:
                raise ValueError(f"QP variable {var.name!r} is declared twice")
            blocks[var.name] = slice(k, k + var.size)
            k += var.size
        object.__setattr__(self, "qdd", blocks["qdd"])
        object.__setattr__(self, "tau", blocks["tau"])
        object.__setattr__(self, "force", blocks.get("force"))
        object.__setattr__(self, "blocks", blocks)
        object.__setattr__(self, "n", k)

    def index(self, name: str) -> int:
        """Index of the first entry of variable block ``name``."""
        try:
            return self.blocks[name].start
        except KeyError:
            raise KeyError(f"no QP variable {name!r}; the layout has {list(self.blocks)}") from None

    @property
    def delta_U(self) -> int:
        """Index of the U task's relaxation (Eq. 30)."""
        return self.index("delta_U")

    @property
    def delta_q(self) -> int:
        """Index of the knee task's relaxation (Eq. 31)."""
        return self.index("delta_q")


class Constraint:
    """One block of QP rows: equalities A u = b or inequalities l <= C u <= u, or a weighted task.

    Subclasses set ``name`` and ``equality`` and implement :meth:`size` and
    :meth:`fill`, which writes the rows into views of the stacked matrices;
    :meth:`variables` declares variables of the constraint's own.

    A task (equality rows A u = b) is hard by default.  With ``weight`` set
    to a number w > 0 it becomes a cost instead, w |A u - b|^2 added to the
    QP's objective (the task's rows are then not constraints: ``H`` and
    ``g`` change with them every tick).  ``weight`` may be a class attribute
    or set by the constructor.
    """

    name = "constraint"
    equality = True
    weight: float | None = None

    def variables(self) -> Sequence[Variable]:
        """Variables this constraint brings into the QP (none by default)."""
        return ()

    def size(self, layout: Layout) -> int:
        raise NotImplementedError

    def fill(self, ctx: QPContext, layout: Layout, A: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        raise NotImplementedError


class EliminatedDynamics(Constraint):
    """Eq. (47): [D_X, -B] [qdd; tau] = -C_X qd - G_X, with F substituted (Eqs. 39-46)."""

    name = "dynamics"

    def __init__(self, standing: bool, rolling: bool = False) -> None:
        self.standing = standing
        self.rolling = rolling

    def size(self, layout: Layout) -> int:
        return layout.nq

    def fill(self, ctx, layout, A, lo, hi) -> None:
        S, s0 = ctx.force_map(self.standing, self.rolling)
        JT = ctx.J.T
        A[:, layout.qdd] = ctx.D - JT @ S
        A[:, layout.tau] = -ctx.B
        lo[:] = -ctx.h + JT @ s0
        hi[:] = lo


class ExplicitDynamics(Constraint):
    """Eq. (38): D qdd - B tau - J^T F = -C qd - G with F as variables."""

    name = "dynamics"

    def size(self, layout: Layout) -> int:
        return layout.nq

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[:, layout.qdd] = ctx.D
        A[:, layout.tau] = -ctx.B
        A[:, layout.force] = -ctx.J.T
        lo[:] = -ctx.h
        hi[:] = lo


class CoulombSliding(Constraint):
    """Eq. (13): F_x + mu* F_y = 0 (explicit form)."""

    name = "coulomb"

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, layout.force] = (1.0, ctx.mu)
        lo[0] = hi[0] = 0.0


class FootOnGround(Constraint):
    """Zero vertical acceleration of the contact point (explicit form)."""

    name = "foot_on_ground"

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, layout.qdd] = ctx.J_pc[1]
        lo[0] = hi[0] = -ctx.drift_pc[1]


class FootFixed(Constraint):
    """Zero acceleration of the contact point (explicit form, standing)."""

    name = "foot_fixed"

    def size(self, layout: Layout) -> int:
        return 2

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[:, layout.qdd] = ctx.J_pc
        lo[:] = -ctx.drift_pc
        hi[:] = lo


class FootRolling(Constraint):
    """The sphere foot rolls on flat ground without slipping (explicit form, standing with ``contact.rolling``).

    The material point at the contact has no horizontal acceleration, J_x qdd = -Jdot_x qd; stacked with
    :class:`FootOnGround`, which keeps the sphere's lowest point on the ground.
    """

    name = "foot_rolling"

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, layout.qdd] = ctx.J[0]
        lo[0] = hi[0] = -ctx.Jdot_v[0]


class EquilibriumTask(Constraint):
    """First row of Eqs. (33)-(35): J_U qdd_p - delta_U = U_ddot_ref - Jdot_U qd_p.

    Brings the relaxation delta_U, weighted by rho_U (Eq. 30).
    """

    name = "U_task"

    def __init__(self, weight: float = 1.0, bound: float = np.inf) -> None:
        self.variable = Variable("delta_U", 1, bound, weight)

    def variables(self) -> Sequence[Variable]:
        return (self.variable,)

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        A[0, N_BASE : layout.nq] = ctx.J_U
        A[0, layout.index("delta_U")] = -1.0
        lo[0] = hi[0] = ctx.U_ddot_ref - ctx.Jdot_U_dqp


class PostureTask(Constraint):
    """The other rows of Eqs. (33)-(35), one per posture joint j: qdd_j - delta_q,j = qdd_ref,j.

    For the paper's biped the one joint is the knee (Eq. 34's second row of
    A_i selects the knee acceleration, ``docs/paper-equations.md``); a robot's
    description names its posture joints.  Brings the relaxations delta_q
    (one per joint), weighted by rho_q (Eq. 31).

    Parameters
    ----------
    joints : sequence of int
        Velocity indices of the posture joints.
    weight : float
        rho_q.
    bound : float
        |delta_q| bound.
    """

    name = "posture_task"

    def __init__(self, joints: Sequence[int], weight: float = 1.0, bound: float = np.inf) -> None:
        self.joints = [int(j) for j in joints]
        if not self.joints:
            raise ValueError("the posture task needs at least one joint")
        self.variable = Variable("delta_q", len(self.joints), bound, weight)

    def variables(self) -> Sequence[Variable]:
        return (self.variable,)

    def size(self, layout: Layout) -> int:
        return len(self.joints)

    def fill(self, ctx, layout, A, lo, hi) -> None:
        first = layout.index("delta_q")
        for k, j in enumerate(self.joints):
            A[k, j] = 1.0
            A[k, first + k] = -1.0
            lo[k] = hi[k] = ctx.posture_ddot_ref[k]


class NormalForceBounds(Constraint):
    """Eqs. (48)-(49): alpha_min m g <= F_y <= alpha_max m g."""

    name = "normal_force"
    equality = False

    def size(self, layout: Layout) -> int:
        return 1

    def fill(self, ctx, layout, A, lo, hi) -> None:
        mg = ctx.mass * ctx.gravity
        if layout.explicit_force:
            A[0, layout.force.start + 1] = 1.0
            lo[0], hi[0] = ctx.alpha_min * mg, ctx.alpha_max * mg
        else:  # divided by m, Eq. (49)
            A[0, N_BASE : layout.nq] = ctx.J_rel[1]
            base = ctx.drift_rel[1] + ctx.gravity
            lo[0] = ctx.alpha_min * ctx.gravity - base
            hi[0] = ctx.alpha_max * ctx.gravity - base


class FrictionCone(Constraint):
    """Eqs. (50)-(51): -mu F_y <= F_x <= mu F_y (standing)."""

    name = "friction_cone"
    equality = False

    def size(self, layout: Layout) -> int:
        return 2

    def fill(self, ctx, layout, A, lo, hi) -> None:
        mu = ctx.mu
        if layout.explicit_force:
            fx, fy = layout.force.start, layout.force.start + 1
            A[0, fx], A[0, fy] = 1.0, -mu  # F_x - mu F_y <= 0
            A[1, fx], A[1, fy] = -1.0, -mu  # -F_x - mu F_y <= 0
            lo[:] = -np.inf
            hi[:] = 0.0
        else:  # divided by m
            Jx, Jy = ctx.J_rel
            dx, dy = ctx.drift_rel
            A[0, N_BASE : layout.nq] = Jx - mu * Jy
            A[1, N_BASE : layout.nq] = -Jx - mu * Jy
            lo[:] = -np.inf
            hi[0] = -dx + mu * (dy + ctx.gravity)
            hi[1] = dx + mu * (dy + ctx.gravity)


class JointAccelerationBounds(Constraint):
    """Extra per-joint acceleration bounds -limit_k <= qdd_{j_k} <= limit_k, one row each.

    Not part of the paper's QP: an example of the rows a researcher adds
    (``BalanceController(extra_constraints=[...])``), used by the scaling
    benchmark.  The limits are usually looser than the active ones, so the
    rows are present but inactive.

    Parameters
    ----------
    joints : sequence of int
        Velocity indices (0..nq-1) of the bounded accelerations.
    limits : sequence of float
        The bound of each row (positive).
    """

    name = "joint_acceleration"
    equality = False

    def __init__(self, joints: Sequence[int], limits: Sequence[float]) -> None:
        if len(joints) != len(limits) or any(not (lim > 0.0) for lim in limits):
            raise ValueError("JointAccelerationBounds needs one positive limit per joint")
        self.joints = [int(j) for j in joints]
        self.limits = [float(lim) for lim in limits]

    def size(self, layout: Layout) -> int:
        return len(self.joints)

    def fill(self, ctx, layout, A, lo, hi) -> None:
        for k, (j, lim) in enumerate(zip(self.joints, self.limits, strict=True)):
            A[k, layout.qdd.start + j] = 1.0
            lo[k] = -lim
            hi[k] = lim


def rolling_contact(constraints: Sequence[Constraint]) -> bool:
    """True when these rows hold the foot rolling (:class:`FootRolling`, or the eliminated dynamics' rolling map)."""
    return any(isinstance(c, FootRolling) or (isinstance(c, EliminatedDynamics) and c.rolling) for c in constraints)


def paper_constraints(
    standing: bool,
    posture_joints: Sequence[int],
    explicit_force: bool = False,
    rho_U: float = 1.0,
    rho_q: float = 1.0,
    slack_max: float = np.inf,
    rolling: bool = False,
) -> list[Constraint]:
    """The constraint list of the paper's QP for one mode (Eq. 29), the tasks weighted by rho_U, rho_q.

    ``rolling`` (standing only): the sphere foot rolls instead of its centre staying fixed
    (:meth:`QPContext.force_map`, :class:`FootRolling`).
    """
    tasks: list[Constraint] = [EquilibriumTask(rho_U, slack_max), PostureTask(posture_joints, rho_q, slack_max)]
    rolling = rolling and standing
    if explicit_force:
        if not standing:
            contact: list[Constraint] = [CoulombSliding(), FootOnGround()]
        else:
            contact = [FootRolling(), FootOnGround()] if rolling else [FootFixed()]
        dynamics: list[Constraint] = [ExplicitDynamics(), *contact]
    else:
        dynamics = [EliminatedDynamics(standing, rolling)]
    inequalities: list[Constraint] = [NormalForceBounds()]
    if standing:
        inequalities.append(FrictionCone())
    return [*dynamics, *tasks, *inequalities]


@dataclass
class QPProblem:
    """``min 1/2 u^T H u + g^T u`` s.t. ``A u = b``, ``l <= C u <= u``, ``lower <= u <= upper``.

    Matrices are column-major (what ProxSuite's Eigen and the compiled
    helpers take without a copy).  The arrays are owned by whoever
    assembles the problem and overwritten each tick.
    """

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    lower: np.ndarray
    upper: np.ndarray

    #: True when H and g change from tick to tick (a weighted task), so a solver must take them again.
    variable_cost: bool = False

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.H.shape[0]

    @property
    def n_eq(self) -> int:
        """Number of equality rows."""
        return self.A.shape[0]

    @property
    def n_in(self) -> int:
        """Number of inequality rows."""
        return self.C.shape[0]

    def residuals(self, x: np.ndarray) -> tuple[float, float]:
        """Largest equality residual and largest inequality or box violation at x."""
        eq_res = float(np.abs(self.A @ x - self.b).max(initial=0.0))
        cx = self.C @ x
        viol = max(
            float((self.l - cx).max(initial=0.0)),
            float((cx - self.u).max(initial=0.0)),
            float((self.lower - x).max(initial=0.0)),
            float((x - self.upper).max(initial=0.0)),
        )
        return eq_res, viol

    def dual_residual(self, x: np.ndarray, y: np.ndarray, z: np.ndarray, z_box: np.ndarray) -> float:
        """|H x + g + A^T y + C^T z + z_box|_inf, the stationarity residual of the KKT conditions."""
        r = self.H @ x + self.g + self.A.T @ y + self.C.T @ z + z_box
        return float(np.abs(r).max(initial=0.0))

    def finite(self) -> bool:
        """Are the stacks usable? (no NaN, no infinite or huge A, b, C; l, u may hold +-inf)."""
        return bool(
            np.abs(self.A).max(initial=0.0) < 1e150
            and np.abs(self.b).max(initial=0.0) < 1e150
            and np.isfinite(self.C).all()
            and not np.isnan(self.l).any()
            and not np.isnan(self.u).any()
        )

    def copy(self) -> QPProblem:
        """A snapshot of this problem's numbers (own arrays)."""
        arrays = (np.array(a, copy=True, order="F") for a in self._arrays())
        return QPProblem(*arrays, variable_cost=self.variable_cost)

    def assign(self, other: QPProblem) -> None:
        """Copy ``other``'s numbers into this problem's arrays, in place (same shapes)."""
        for mine, theirs in zip(self._arrays(), other._arrays(), strict=True):
            mine[...] = theirs

    def _arrays(self) -> tuple[np.ndarray, ...]:
        return (self.H, self.g, self.A, self.b, self.C, self.l, self.u, self.lower, self.upper)


class Formulation:
    """Stacks constraint objects into one :class:`QPProblem` (created once, refilled each tick).

    Parameters
    ----------
    layout : Layout
        Variable layout of qdd, tau and (F); the constraints' own variables
        are appended (:attr:`layout` is the full one).
    constraints : sequence of Constraint
        Equality and inequality blocks, stacked in order.
    lower, upper : numpy.ndarray
        Box of the layout's core variables (qdd, tau, F) of Eq. (29); the
        constraints' variables bring their own.
    regularization : float
        Tiny weight on tau (and F) that keeps the Hessian definite in
        degenerate states; 1e-9 by default, far below rho_U, rho_q.

    Notes
    -----
    The stacks ``A, b, C, l, u`` (and ``H``, ``g`` with weighted tasks) are
    written either by :meth:`assemble` (each constraint's ``fill``, the
    general path) or by a compiled function that writes them directly
    (:meth:`attach_compiled`); both give the same matrices up to rounding
    (tested).  A weighted task's rows A_c u = b_c add w |A_c u - b_c|^2 to
    the objective: H = H_0 + 2 A_c^T W A_c, g = -2 A_c^T W b_c (ProxSuite's
    1/2 u^T H u + g^T u convention).
    """

    def __init__(
        self,
        layout: Layout,
        constraints: Sequence[Constraint],
        lower: np.ndarray,
        upper: np.ndarray,
        regularization: float = 1e-9,
    ) -> None:
        self.constraints = list(constraints)
        extra = tuple(var for c in self.constraints for var in c.variables())
        layout = Layout(layout.nq, layout.n_act, layout.explicit_force, (*layout.extra, *extra))
        self.layout = layout
        n = layout.n
        self.eq_blocks: list[tuple[Constraint, slice]] = []
        self.in_blocks: list[tuple[Constraint, slice]] = []
        self.cost_blocks: list[tuple[Constraint, slice]] = []
        n_eq = n_in = n_cost = 0
        weights: list[float] = []
        for c in self.constraints:
            k = c.size(layout)
            if c.weight is not None:
                if not c.equality:
                    raise ValueError(f"constraint {c.name!r}: only a task (equality rows) can be weighted")
                if not (np.isfinite(c.weight) and c.weight > 0.0):
                    raise ValueError(f"constraint {c.name!r}: weight must be a positive number, got {c.weight!r}")
                self.cost_blocks.append((c, slice(n_cost, n_cost + k)))
                n_cost += k
                weights += [float(c.weight)] * k
            elif c.equality:
                self.eq_blocks.append((c, slice(n_eq, n_eq + k)))
                n_eq += k
            else:
                self.in_blocks.append((c, slice(n_in, n_in + k)))
                n_in += k
        self.n_eq, self.n_in, self.n_cost = n_eq, n_in, n_cost
        #: The weighted tasks' rows (A_c u = b_c) and their weights, refilled each tick.
        self.cost_A = np.zeros((n_cost, n), order="F")
        self.cost_b = np.zeros(n_cost)
        self.cost_weights = np.array(weights)
        H = np.zeros((n, n), order="F")
        H[layout.tau, layout.tau] = regularization * np.eye(layout.n_act)
        if layout.force is not None:
            H[layout.force, layout.force] = regularization * np.eye(2)
        box_lo = np.full(n, -np.inf)
        box_hi = np.full(n, np.inf)
        core = len(lower)
        box_lo[:core], box_hi[:core] = lower, upper
        for var in layout.extra:
            block = layout.blocks[var.name]
            H[block, block] = 2.0 * var.weight * np.eye(var.size)  # u^T H u / 2 convention of ProxSuite
            box_lo[block], box_hi[block] = -var.bound, var.bound
        #: The objective's constant part (the relaxations' weights, the regularisation).
        self.H0 = H.copy(order="F")
        self._own = QPProblem(
            H=H,
            g=np.zeros(n),
            A=np.zeros((n_eq, n), order="F"),
            b=np.zeros(n_eq),
            C=np.zeros((n_in, n), order="F"),
            l=np.zeros(n_in),
            u=np.zeros(n_in),
            lower=box_lo,
            upper=box_hi,
            variable_cost=n_cost > 0,
        )
        self.problem = self._own
        self.compiled = None

    # ------------------------------------------------------------ assembly
    def fill(self, ctx: QPContext, A: np.ndarray, b: np.ndarray, C: np.ndarray, l: np.ndarray, u: np.ndarray) -> None:
        """Write every constraint's rows into the given stacks (zeroed first).

        The stacks may be float arrays (:meth:`assemble`) or object arrays of
        CasADi expressions, which is how the compiled assembly is generated
        from the same constraint objects (:mod:`biped_slide.controller.compiled_qp`).
        """
        A[...] = 0.0
        C[...] = 0.0
        for c, rows in self.eq_blocks:
            c.fill(ctx, self.layout, A[rows], b[rows], b[rows])
        for c, rows in self.in_blocks:
            c.fill(ctx, self.layout, C[rows], l[rows], u[rows])

    def fill_costs(self, ctx: QPContext, cost_A: np.ndarray, cost_b: np.ndarray) -> None:
        """Write every weighted task's rows A_c u = b_c into the given arrays (zeroed first)."""
        cost_A[...] = 0.0
        for c, rows in self.cost_blocks:
            c.fill(ctx, self.layout, cost_A[rows], cost_b[rows], cost_b[rows])

    def objective(self, cost_A: np.ndarray, cost_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """H = H_0 + 2 A_c^T W A_c and g = -2 A_c^T W b_c (float or object arrays)."""
        weighted = cost_A * self.cost_weights[:, None]
        return self.H0 + 2.0 * (weighted.T @ cost_A), -2.0 * (weighted.T @ cost_b)

    def assemble(self, ctx: QPContext) -> QPProblem:
        """Write every constraint's rows for this tick into :attr:`problem` (no allocation of the stacks)."""
        p = self.problem
        with np.errstate(all="ignore"):  # garbage states are caught by the solver's checks, not warned about
            self.fill(ctx, p.A, p.b, p.C, p.l, p.u)
            if self.cost_blocks:
                self.fill_costs(ctx, self.cost_A, self.cost_b)
                H, g = self.objective(self.cost_A, self.cost_b)
                p.H[...] = H
                p.g[...] = g
        return p

    def attach_compiled(self, function) -> None:
        """Let ``function`` (a compiled ``qp_<mode>`` function) write the stacks.

        Its outputs A, b, C, l, u become the stacks of a new :attr:`problem`
        (the function's buffers, overwritten at each call);
        :meth:`assemble_compiled` then fills them in one foreign call.  The
        general :meth:`assemble` still works and writes into the same buffers.
        """
        out = function.named
        n = self.layout.n
        shapes = {"A": (self.n_eq, n), "b": (self.n_eq, 1), "C": (self.n_in, n)}
        shapes |= {"l": (self.n_in, 1), "u": (self.n_in, 1)}
        if self.cost_blocks:
            shapes |= {"H": (n, n), "g": (n, 1)}
        for key, shape in shapes.items():
            if key not in out or out[key].shape != shape:
                got = None if key not in out else out[key].shape
                raise ValueError(f"compiled QP function {function.name}: output {key} has shape {got}, need {shape}")
        own = self._own
        H, g = (out["H"], out["g"][:, 0]) if self.cost_blocks else (own.H, own.g)
        self.problem = QPProblem(
            H, g, out["A"], out["b"][:, 0], out["C"], out["l"][:, 0], out["u"][:, 0], own.lower, own.upper,
            variable_cost=own.variable_cost,
        )  # fmt: skip
        self.compiled = function

    def detach_compiled(self) -> None:
        """Go back to this formulation's own stacks (the general path only)."""
        self.problem = self._own
        self.compiled = None

    def assemble_compiled(self) -> QPProblem:
        """Run the attached compiled assembly on the current contents of its inputs."""
        self.compiled.call_raw()
        return self.problem
