"""Benchmarks of the 1 kHz loop (issue 5): where each microsecond of a tick goes, against the alternatives.

:func:`run_bench` measures, on recorded closed-loop states (:func:`recorded_inputs`):

1. a tick stage by stage (model terms, convergence terms, friction estimate
   and torso recovery, PD, QP assembly, QP solve, the rest) and the whole
   :meth:`BalanceController.step`, for the compiled path and the general path;
2. the code paths of the symbolic terms: the compiled library called
   directly, ``casadi.Function`` called from Python, and the pure
   Pinocchio/NumPy evaluation where one exists, with their ratios and an
   agreement check (1e-12, relative to max(1, |value|));
3. QP solvers on the same recorded QPs: the controller's solve (hot start,
   ProxSuite, polish), ProxSuite dense warm-started and cold, and OSQP,
   quadprog and DAQP when installed (``pip install biped_slide[bench]``),
   with the time per solve and the largest torque difference from the
   controller's answer;
4. the simulation's realtime factor, through the optional ``realtime``
   callable (filled by the scenario runner);
5. how the tick grows with extra inequality rows added through the
   constraint-object API (:class:`~biped_slide.controller.qp.JointAccelerationBounds`).

Times are ``time.perf_counter_ns`` around each call, after a warm-up pass, in
microseconds: median, 99th percentile and maximum.  The machine is shared and
has two cores, so p99 and max carry the neighbours' noise (the load average
is recorded).  It writes ``bench.json`` (every number) and ``bench.md``
(tables, ratios, targets and, for each target missed, by how much and where
the profile says the time goes).
"""

from __future__ import annotations

import gc
import importlib
import importlib.metadata
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from biped_slide.codegen import TermLibrary, controller_functions, load_terms
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.balance import STAGE_MARKS
from biped_slide.controller.compiled_qp import QP_PARAMETERS
from biped_slide.controller.qp import JointAccelerationBounds
from biped_slide.model import N_BASE, BipedModel

#: Targets of issue 5 (us, except the realtime factor).
TARGETS = {
    "tick_median_us": 50.0,
    "tick_p99_us": 150.0,
    "compiled_call_median_us": 2.0,
    "proxsuite_warm_median_us": 15.0,
    "qp_solve_median_us": 15.0,
    "pybullet_realtime_factor": 10.0,
}
#: Agreement tolerance of the code paths (relative to max(1, |value|)).
AGREEMENT_TOL = 1e-12
#: Extra inequality rows of the scaling benchmark.
EXTRA_ROWS = (0, 1, 2, 4, 8)
MU = 0.15

Progress = Callable[[str], None]


# ----------------------------------------------------------------- inputs
@dataclass
class Recording:
    """Recorded controller inputs of one closed-loop run, tick by tick.

    Attributes
    ----------
    name : str
        Which scenario's log (``trapezoid``, ``stand-recovery``).
    mode : Mode
        The controller's initial mode.
    mu : float
        The initial friction estimate.
    q, v, force, t : list
        Configuration, velocity, measured contact force [F_x, F_y] and time of each tick.
    """

    name: str
    mode: Mode
    mu: float
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    force: list[np.ndarray] = field(default_factory=list)
    t: list[float] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t)

    def states(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
        """(q, v, force, t) of each tick."""
        return list(zip(self.q, self.v, self.force, self.t, strict=True))


def recorded_inputs(quick: bool) -> list[Recording]:
    """Recorded (q, v, force, t) sequences on which every benchmark runs.

    The logs of two shipped scenarios run in PyBullet (issue 5: states and
    contact forces replayed from real runs, so each QP is one the controller
    meets):

    * ``trapezoid`` (Section 4.1): sliding over the slopes, the flights over
      the convex kinks, stopping, then standing (quick: the first 1.2 s, and
      as ``trapezoid-stop`` the 0.6 s around the stop, replayed from there
      with the logged mu*);
    * ``stand-recovery`` (Section 4.3): Table 3, the friction cone active
      (quick: the first 0.6 s).

    Full runs replay 10 s each.  Both use the shipped controller parameters,
    period and robot, as the replay does.
    """
    from biped_slide.scenario import load_scenario, run_scenario

    out = []
    for name, quick_duration in (("trapezoid", 1.2), ("stand-recovery", 0.6)):
        scenario = load_scenario(name)
        run = run_scenario(scenario, "pybullet")
        mode = Mode(scenario["scenario.initial_mode"])
        mu = run.friction(0.0) if mode is Mode.SLIDING else run.controller.config.friction.mu_0
        log = run.log
        n = round(quick_duration / scenario["scenario.dt"]) if quick else len(log.records)
        t = [float(x) for x in log.t]
        out.append(Recording(name, mode, mu, list(log.q[:n]), list(log.v[:n]), list(log.force[:n]), t[:n]))
        modes = log.column("mode")
        if quick and mode is Mode.SLIDING and np.any(modes == "standing"):
            k = int(np.argmax(modes != "sliding"))  # the stopping phase begins
            a, b = max(k - 300, 0), k + 300
            mu_k = float(log.records[a].mu_est)
            window = (list(log.q[a:b]), list(log.v[a:b]), list(log.force[a:b]), t[a:b])
            out.append(Recording(f"{name}-stop", Mode.SLIDING, mu_k, *window))
    return out


# ---------------------------------------------------------------- helpers
def _stats(ns: Sequence[float]) -> dict[str, float]:
    """Median, p99, max (us) of durations in ns."""
    a = np.asarray(ns, dtype=float) / 1e3
    if a.size == 0:
        return {"median_us": math.nan, "p99_us": math.nan, "max_us": math.nan, "n": 0}
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(np.max(a)),
        "n": int(a.size),
    }


def _rel_err(got: np.ndarray, want: np.ndarray) -> float:
    """max |got - want| / max(1, |want|), infinities required to match."""
    got = np.asarray(got, dtype=float).reshape(np.shape(want))
    want = np.asarray(want, dtype=float)
    finite = np.isfinite(want)
    if not np.array_equal(np.isfinite(got), finite) or not np.array_equal(got[~finite], want[~finite]):
        return math.inf
    if not finite.any():
        return 0.0
    return float(np.max(np.abs(got[finite] - want[finite])) / max(1.0, float(np.max(np.abs(want[finite])))))


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info(terms: TermLibrary | None = None) -> dict:
    """CPU model, core count, load, Python and library versions, C compiler of the terms."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    compiler = None
    if terms is not None and terms.directory is not None:
        try:
            compiler = json.loads((Path(terms.directory) / "manifest.json").read_text()).get("compiler")
        except (OSError, json.JSONDecodeError):
            compiler = None
    dists = ["numpy", "scipy", "casadi", "pin", "proxsuite", "osqp", "quadprog", "daqp", "pybullet"]
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "libraries": {d: _version(d) for d in dists},
        "compiler": compiler,
    }


# ----------------------------------------------------------- 1. the tick
STAGES = ("model_terms", "convergence_terms", "friction_torso", "pd", "qp_assembly", "qp_solve", "output")


def _staged_step(ctrl: BalanceController, q, v, force, t, acc: dict[str, list[int]]) -> np.ndarray:
    """One :meth:`BalanceController.step` with its stage marks (returns tau).

    The marks of ``step`` (:data:`~biped_slide.controller.balance.STAGE_MARKS`)
    are binned into :data:`STAGES`: the friction estimate, the mode switch
    and the torso recovery together make ``friction_torso``.  run_bench
    checks that the marked pass returns the unmarked pass's torques.
    """
    marks: list[int] = []
    tau, _ = ctrl.step(q, v, force, t, marks=marks)
    d = dict(zip(STAGE_MARKS, np.diff(marks).tolist(), strict=True))
    for key in STAGES:
        acc[key].append(d["friction_switch"] + d["torso"] if key == "friction_torso" else d[key])
    return tau


def _replay_steps(ctrl: BalanceController, rec: Recording) -> tuple[list[int], np.ndarray, list[str]]:
    """Time ctrl.step over a recording (after ctrl.reset); torques and QP statuses too."""
    ctrl.reset(mode=rec.mode, mu=rec.mu)
    pc = time.perf_counter_ns
    times, taus, statuses = [], [], []
    for q, v, f, t in rec.states():
        t0 = pc()
        tau, r = ctrl.step(q, v, f, t)
        times.append(pc() - t0)
        taus.append(tau)
        statuses.append(r.qp_status)
    return times, np.array(taus), statuses


def bench_tick(model: BipedModel, recordings: list[Recording], terms: TermLibrary, repeats: int) -> dict:
    """Section 1: whole step and stages, compiled and general path."""
    out: dict = {}
    for path, compiled in (("compiled", True), ("general", False)):
        ctrl = BalanceController(model, terms=terms, compiled_qp=compiled)
        step_ns: list[int] = []
        acc: dict[str, list[int]] = {k: [] for k in STAGES}
        statuses: list[str] = []
        max_diff = 0.0
        for rec in recordings:
            ctrl.reset(mode=rec.mode, mu=rec.mu)
            _replay_steps(ctrl, rec)  # warm-up pass
            for _ in range(repeats):
                times, taus, st = _replay_steps(ctrl, rec)
                step_ns += times
                statuses += st
                ctrl.reset(mode=rec.mode, mu=rec.mu)
                staged = np.array([_staged_step(ctrl, q, v, f, t, acc) for q, v, f, t in rec.states()])
                max_diff = max(max_diff, float(np.max(np.abs(staged - taus))))
        stages = {k: _stats(v) for k, v in acc.items()}
        out[path] = {
            "step": _stats(step_ns),
            "stages": stages,
            "sum_of_stage_medians_us": float(sum(s["median_us"] for s in stages.values())),
            "staged_matches_step_max_torque_diff": max_diff,
            "hot_start_fraction": float(np.mean([s == "HOT_START" for s in statuses])) if statuses else 0.0,
            "proxsuite_fraction": float(np.mean([s == "PROXQP_SOLVED" for s in statuses])) if statuses else 0.0,
            "compiled_path": ctrl.compiled_path,
        }
    return out


# ----------------------------------------------------- 2. the code paths
def _timed(fn: Callable[[], object], n_warm: int = 20) -> int:
    for _ in range(n_warm):
        fn()
    t0 = time.perf_counter_ns()
    fn()
    return time.perf_counter_ns() - t0


def _pinocchio_model_terms(model: BipedModel, q: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
    return {
        "D": model.mass_matrix(q),
        "Cv": model.coriolis_vector(q, v),
        "G": model.gravity_vector(q),
        "J": model.contact_jacobian(q),
        "Jdot_v": model.contact_drift(q, v),
        "J_pc": model.contact_point_jacobian(q),
        "drift_pc": model.contact_point_drift(q, v),
        "com_rel": model.com_relative(q),
        "J_com_rel": model.com_relative_jacobian(q),
        "com_rel_drift": model.com_relative_drift(q, v),
        "Lc": np.array([model.centroidal_angular_momentum(q, v)]),
    }


def bench_code_paths(model: BipedModel, recordings: list[Recording], terms: TermLibrary, n_states: int) -> dict:
    """Section 2: compiled direct call, casadi.Function, Pinocchio/NumPy, on recorded states."""
    functions = {fn.name(): fn for fn in controller_functions(model)}
    states = [s for rec in recordings for s in rec.states()]
    step = max(1, len(states) // n_states)
    states = states[::step][:n_states]
    ctrl = BalanceController(model, terms=terms, compiled_qp=False)  # general-path QPs to compare with
    cfg = ctrl.config
    out: dict = {}
    for name, fn in functions.items():
        compiled = terms[name]
        raw_ns, call_ns, casadi_ns, numpy_ns = [], [], [], []
        err_casadi = err_numpy = 0.0
        numpy_label = None
        for k, (q, v, _f, _t) in enumerate(states):
            if name == "model_terms":
                args: list = [q, v]
            elif name.startswith("qp_"):
                mode = Mode(name[3:])
                qpar = (cfg.sliding if mode is Mode.SLIDING else cfg.standing).qp
                mu = MU if mode is not Mode.STANDING else cfg.friction.friction_margin * cfg.friction.mu_0
                args = [q, v, np.array([mu, 0.5 * math.sin(k), 0.3 * math.cos(k), qpar.alpha_min, qpar.alpha_max])]
            else:
                args = [q[N_BASE:], v[N_BASE:], MU][: fn.n_in()]

            def raw(args=args, compiled=compiled):
                bufs = compiled.inputs
                for i, a in enumerate(args):
                    bufs[i][:] = a
                compiled.call_raw()

            raw_ns.append(_timed(raw))
            call_ns.append(_timed(lambda args=args, compiled=compiled: compiled(*args)))
            casadi_ns.append(_timed(lambda args=args, fn=fn: fn(*args)))
            got = [o.copy() for o in compiled(*args)]
            want = [np.array(x) for x in fn(*args)]
            err_casadi = max(err_casadi, *(_rel_err(g, w) for g, w in zip(got, want, strict=True)))
            named = dict(zip(compiled.output_names, got, strict=True))
            if name == "model_terms":
                numpy_label = "Pinocchio (BipedModel methods)"
                numpy_ns.append(_timed(lambda q=q, v=v: _pinocchio_model_terms(model, q, v)))
                ref = _pinocchio_model_terms(model, q, v)
                err_numpy = max(err_numpy, *(_rel_err(named[key], ref[key]) for key in ref))
            elif name.startswith("qp_"):
                numpy_label = "NumPy constraint objects (WholeBodyQP.assemble, context given)"
                qp = ctrl.qps[mode]
                ctx = _context(ctrl, terms, q, v, mode, args[2])
                numpy_ns.append(_timed(lambda qp=qp, ctx=ctx: qp.assemble(ctx)))
                qp.assemble(ctx)
                for key, arr in (("A", qp.A), ("b", qp.b), ("C", qp.C), ("l", qp.l), ("u", qp.u)):
                    err_numpy = max(err_numpy, _rel_err(named[key], arr))
        entry = {
            "compiled_direct": _stats(raw_ns),
            "compiled_call": _stats(call_ns),
            "casadi": _stats(casadi_ns),
            "numpy": _stats(numpy_ns) if numpy_ns else None,
            "numpy_label": numpy_label,
            "agreement_casadi": err_casadi,
            "agreement_numpy": err_numpy if numpy_ns else None,
        }
        med = entry["compiled_direct"]["median_us"]
        entry["ratio_casadi"] = entry["casadi"]["median_us"] / med
        entry["ratio_numpy"] = entry["numpy"]["median_us"] / med if numpy_ns else None
        entry["agrees"] = err_casadi <= AGREEMENT_TOL and (not numpy_ns or err_numpy <= AGREEMENT_TOL)
        out[name] = entry
    return out


def _context(ctrl: BalanceController, terms: TermLibrary, q, v, mode: Mode, p: np.ndarray):
    """A QPContext filled as the general path fills it (from the compiled terms)."""
    from copy import deepcopy

    D, Cv, G, J, _, J_pc, drift_pc, _, J_rel, drift_rel, _ = (o.copy() for o in terms["model_terms"](q, v))
    eq = terms["sliding_terms"] if mode is Mode.SLIDING else terms["standing_terms"]
    eq_args = (q[N_BASE:], v[N_BASE:], p[0]) if mode is Mode.SLIDING else (q[N_BASE:], v[N_BASE:])
    _, _, _, J_U, Jdot_U_dqp, *_ = (o.copy() for o in eq(*eq_args))
    ctx = deepcopy(ctrl.ctx)
    par = dict(zip(QP_PARAMETERS, p, strict=True))
    ctx.set_tick(
        D, Cv, G, J, J_pc, drift_pc, J_rel, drift_rel, J_U[0], float(Jdot_U_dqp[0, 0]),
        par["U_ddot_ref"], par["q2_ddot_ref"], par["mu"], par["alpha_min"], par["alpha_max"],
    )  # fmt: skip
    return ctx


# ------------------------------------------------------- 3. QP solvers
@dataclass
class RecordedQP:
    """One QP the controller met, with its answer."""

    mode: str
    H: np.ndarray
    g: np.ndarray
    A: np.ndarray
    b: np.ndarray
    C: np.ndarray
    l: np.ndarray
    u: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    x: np.ndarray


def recorded_qps(model: BipedModel, recordings: list[Recording], terms: TermLibrary, limit: int) -> list[RecordedQP]:
    """The QPs of the controller's ticks over the recordings (at most ``limit`` per recording)."""
    ctrl = BalanceController(model, terms=terms)
    out = []
    for rec in recordings:
        ctrl.reset(mode=rec.mode, mu=rec.mu)
        for q, v, f, t in rec.states()[:limit]:
            _, r = ctrl.step(q, v, f, t)
            qp = ctrl.qps[Mode(r.mode)]
            if not r.qp_ok:
                continue
            out.append(
                RecordedQP(
                    r.mode,
                    *(np.array(a, copy=True) for a in (qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u, qp.lower, qp.upper)),
                    x=qp.last_solution.x.copy(),
                )
            )
    return out


def _proxsuite(
    qps: list[RecordedQP], warm: bool, detail: dict | None = None
) -> tuple[list[int], list[np.ndarray | None]]:
    """ProxSuite dense with the controller's settings, one QP object per mode.

    ``detail`` (warm only) receives the update and solve times apart, the
    iterations, and the time of re-solving an unchanged, solved QP (the
    fixed cost of a call).
    """
    from proxsuite import proxqp

    solvers: dict[str, object] = {}
    times, xs = [], []
    t_update, t_solve, iters, t_again = [], [], [], []
    pc = time.perf_counter_ns
    for p in qps:
        s = solvers.get(p.mode)
        if s is None or not warm:
            if s is None:
                s = proxqp.dense.QP(p.H.shape[0], p.A.shape[0], p.C.shape[0], True)
                st = s.settings
                st.eps_abs, st.eps_rel, st.max_iter, st.max_iter_in = 1e-9, 0.0, 200, 200
                st.eps_primal_inf = st.eps_dual_inf = 1e-12
                solvers[p.mode] = s
            t0 = pc()
            s.settings.initial_guess = proxqp.InitialGuess.EQUALITY_CONSTRAINED_INITIAL_GUESS
            s.init(p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lower, p.upper)
            s.solve()
            times.append(pc() - t0)
            s.settings.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        else:
            t0 = pc()
            s.update(None, None, p.A, p.b, p.C, p.l, p.u, None, None, False)
            t1 = pc()
            s.solve()
            t2 = pc()
            times.append(t2 - t0)
            t_update.append(t1 - t0)
            t_solve.append(t2 - t1)
            iters.append(s.results.info.iter)
        ok = str(s.results.info.status).endswith("PROXQP_SOLVED")
        xs.append(np.array(s.results.x) if ok else None)
        if detail is not None and warm and ok:
            t0 = pc()
            s.solve()  # unchanged and solved: the fixed cost of a call
            t_again.append(pc() - t0)
    if detail is not None and warm:
        detail["update_median_us"] = _stats(t_update)["median_us"]
        detail["solve_median_us"] = _stats(t_solve)["median_us"]
        detail["iterations_median"] = float(np.median(iters)) if iters else math.nan
        detail["resolve_unchanged_median_us"] = _stats(t_again)["median_us"]
    return times, xs


def _osqp(qps: list[RecordedQP]) -> tuple[list[int], list[np.ndarray | None]]:
    import osqp
    from scipy import sparse

    solvers: dict[str, tuple] = {}
    times, xs = [], []
    pc = time.perf_counter_ns
    for p in qps:
        n = p.H.shape[0]
        M = np.vstack([p.A, p.C, np.eye(n)])
        lo = np.concatenate([p.b, np.maximum(p.l, -1e30), p.lower])
        hi = np.concatenate([p.b, np.minimum(p.u, 1e30), p.upper])
        entry = solvers.get(p.mode)
        if entry is None:
            pattern = np.ones_like(M)  # dense pattern, so that the values can be updated in place
            P = sparse.triu(sparse.csc_matrix(p.H), format="csc")  # H is constant per mode
            s = osqp.OSQP()
            s.setup(
                P,
                p.g,
                sparse.csc_matrix(pattern),
                lo,
                hi,
                eps_abs=1e-6,
                eps_rel=0.0,
                polishing=True,
                max_iter=4000,
                verbose=False,
                warm_starting=True,
            )
            entry = solvers[p.mode] = (s, P)
        s, P = entry
        Ax = M.T.ravel()  # CSC of a dense pattern: column by column
        t0 = pc()
        s.update(q=p.g, l=lo, u=hi, Ax=Ax)
        res = s.solve(raise_error=False)
        times.append(pc() - t0)
        ok = res.info.status_val == 1  # solved (max_iter and "solved inaccurate" count as failures)
        xs.append(np.array(res.x) if ok else None)
    return times, xs


def _quadprog(qps: list[RecordedQP], reg: float) -> tuple[list[int], list[np.ndarray | None]]:
    import quadprog

    times, xs = [], []
    pc = time.perf_counter_ns
    for p in qps:
        n = p.H.shape[0]
        G = np.array(p.H, order="C") + reg * np.diag((np.diag(p.H) == 0.0).astype(float))
        rows, rhs = [p.A], [p.b]
        fl, fu = np.isfinite(p.l), np.isfinite(p.u)
        rows += [p.C[fl], -p.C[fu], np.eye(n), -np.eye(n)]
        rhs += [p.l[fl], -p.u[fu], p.lower, -p.upper]
        Cm = np.ascontiguousarray(np.vstack(rows).T)
        bv = np.concatenate(rhs)
        t0 = pc()
        try:
            x = quadprog.solve_qp(G, -p.g, Cm, bv, p.A.shape[0])[0]
        except ValueError:
            x = None
        times.append(pc() - t0)
        xs.append(x)
    return times, xs


def _daqp(qps: list[RecordedQP]) -> tuple[list[int], list[np.ndarray | None]]:
    import daqp

    times, xs = [], []
    pc = time.perf_counter_ns
    for p in qps:
        n = p.H.shape[0]
        # simple bounds first (DAQP's convention), then equalities (sense 5) and inequalities
        Am = np.ascontiguousarray(np.vstack([p.A, p.C]))
        bu = np.ascontiguousarray(np.concatenate([p.upper, p.b, np.minimum(p.u, 1e30)]))
        bl = np.ascontiguousarray(np.concatenate([p.lower, p.b, np.maximum(p.l, -1e30)]))
        sense = np.concatenate([np.zeros(n), np.full(p.A.shape[0], 5), np.zeros(p.C.shape[0])]).astype(np.int32)
        H = np.ascontiguousarray(p.H)
        t0 = pc()
        x, _, flag, _ = daqp.solve(H, p.g, Am, bu, bl, sense, primal_tol=1e-9)
        times.append(pc() - t0)
        xs.append(np.array(x) if flag > 0 else None)
    return times, xs


def bench_solvers(qps: list[RecordedQP], controller_solve: dict, n_act_slice: slice) -> dict:
    """Section 3: every solver on the same recorded QPs."""
    out: dict = {
        "controller": {
            "label": "controller's solve (hot start, else ProxSuite warm + polish)",
            **controller_solve,
            "max_torque_diff": 0.0,
            "failures": 0,
            "installed": True,
        }
    }
    detail: dict = {}
    candidates: list[tuple[str, str, str | None, Callable]] = [
        (
            "proxsuite_warm",
            "ProxSuite dense, warm-started (update + solve)",
            "proxsuite",
            lambda: _proxsuite(qps, True, detail),
        ),
        ("proxsuite_cold", "ProxSuite dense, cold (init + solve)", "proxsuite", lambda: _proxsuite(qps, False)),
        (
            "osqp",
            "OSQP, warm-started (update + solve), eps_abs 1e-6, polishing, max_iter 4000",
            "osqp",
            lambda: _osqp(qps),
        ),
        (
            "quadprog",
            "quadprog (needs H > 0: 1e-9 added where H's diagonal is 0, the qdd block)",
            "quadprog",
            lambda: _quadprog(qps, 1e-9),
        ),
        ("daqp", "DAQP (dense active set, proximal regularisation of the singular H)", "daqp", lambda: _daqp(qps)),
    ]
    for key, label, module, run in candidates:
        try:
            importlib.import_module(module)
        except ImportError:
            out[key] = {"label": label, "installed": False}
            continue
        try:
            run()  # warm-up pass
            times, xs = run()
        except Exception as exc:  # a third-party solver's failure is a result, not a crash
            out[key] = {"label": label, "installed": True, "error": f"{type(exc).__name__}: {exc}"}
            continue
        diffs = [
            float(np.max(np.abs(x[n_act_slice] - p.x[n_act_slice])))
            for x, p in zip(xs, qps, strict=True)
            if x is not None
        ]
        out[key] = {
            "label": label,
            "installed": True,
            **_stats(times),
            "failures": int(sum(x is None for x in xs)),
            "max_torque_diff": max(diffs) if diffs else math.nan,
            "median_torque_diff": float(np.median(diffs)) if diffs else math.nan,
        }
        if key == "proxsuite_warm":
            out[key].update(detail)
    return out


# ------------------------------------------------------------ 5. scaling
def bench_scaling(model: BipedModel, rec: Recording, terms: TermLibrary, n_ticks: int, rounds: int = 1) -> dict:
    """Section 5: whole step against the number of extra inequality rows (JointAccelerationBounds).

    Every controller is built first; then ``rounds`` rounds replay the
    recording through each in turn, so that a change of the machine's load
    spreads over all of them instead of biasing one.
    """
    states = rec.states()[:n_ticks]
    short = Recording(rec.name, rec.mode, rec.mu, *map(list, zip(*states, strict=True)))
    variants = (("compiled", True, True), ("compiled_proxsuite_every_tick", True, False), ("general", False, True))
    ctrls: dict[tuple[int, str], BalanceController] = {}
    build: dict[tuple[int, str], float] = {}
    for k in EXTRA_ROWS:
        extra = (
            [JointAccelerationBounds([j % model.nq for j in range(k)], [400.0 + 10.0 * j for j in range(k)])]
            if k
            else []
        )
        for variant, compiled, hot in variants:
            t0 = time.perf_counter()
            ctrl = BalanceController(model, terms=terms, extra_constraints=extra, compiled_qp=compiled)
            build[k, variant] = time.perf_counter() - t0
            for qp in ctrl.qps.values():
                qp.configure(hot_start=hot)
            _replay_steps(ctrl, short)  # warm-up
            ctrls[k, variant] = ctrl
    times: dict[tuple[int, str], list[int]] = {key: [] for key in ctrls}
    statuses: dict[tuple[int, str], list[str]] = {key: [] for key in ctrls}
    for _ in range(rounds):
        for key, ctrl in ctrls.items():
            t, _, st = _replay_steps(ctrl, short)
            times[key] += t
            statuses[key] += st
    rows = []
    for k in EXTRA_ROWS:
        entry: dict = {"extra_rows": k}
        for variant, _, _ in variants:
            entry[variant] = {
                **_stats(times[k, variant]),
                "construction_s": build[k, variant],
                "proxsuite_fraction": float(np.mean([s == "PROXQP_SOLVED" for s in statuses[k, variant]])),
            }
        qp = ctrls[k, "compiled"].qps[Mode.STANDING]
        entry["qp_size_standing"] = {"n": qp.layout.n, "n_eq": qp.n_eq, "n_in": qp.n_in}
        rows.append(entry)
    return {"recording": rec.name, "ticks": len(states), "rounds": rounds, "rows": rows}


# ------------------------------------------------------ 4. realtime
def realtime_rows(rt: dict | None) -> list[tuple[tuple[str, ...], dict]]:
    """The realtime section as rows: (key path, leaf dict with ``realtime_factor`` ...).

    Accepts any nesting, e.g. ``{scenario: {engine: {"realtime_factor": ..., "peak_memory_MiB": ...}}}``
    (what :func:`biped_slide.analysis.throughput.realtime_factors` returns); a leaf is a dict that
    holds ``realtime_factor``.
    """
    rows: list[tuple[tuple[str, ...], dict]] = []

    def walk(node: object, path: tuple[str, ...]) -> None:
        if isinstance(node, dict) and "realtime_factor" in node:
            rows.append((path, node))
        elif isinstance(node, dict):
            for key, sub in node.items():
                walk(sub, (*path, str(key)))

    walk(rt or {}, ())
    return rows


def _peak_memory(leaf: dict) -> float | None:
    for key in ("peak_memory_MiB", "peak_memory_mb", "peak_memory_MB"):
        if key in leaf:
            return float(leaf[key])
    return None


# -------------------------------------------------------------- targets
def _targets(result: dict) -> list[dict]:
    stages = result["tick"]["compiled"]["stages"]
    total = sum(s["median_us"] for s in stages.values())
    profile = ", ".join(
        f"{k} {s['median_us']:.1f} us ({100 * s['median_us'] / total:.0f}%)"
        for k, s in sorted(stages.items(), key=lambda kv: -kv[1]["median_us"])
    )
    direct = result["code_paths"]["model_terms"]["compiled_direct"]
    p99_profile = (
        "largest stage p99s "
        + ", ".join(f"{k} {s['p99_us']:.1f} us" for k, s in sorted(stages.items(), key=lambda kv: -kv[1]["p99_us"])[:3])
        + f"; QP by ProxSuite on {100 * result['tick']['compiled']['proxsuite_fraction']:.1f}% of the ticks; "
        f"noise: load average {result['machine']['load_average']}, a pure C call (model_terms) has p99 "
        f"{direct['p99_us'] / direct['median_us']:.1f}x its median"
    )
    solve = result["qp_solvers"].get("proxsuite_warm", {})
    prox_profile = (
        f"update {solve.get('update_median_us', math.nan):.1f} us (argument conversion, copying A, b, C, l, u, "
        f"setup), solve {solve.get('solve_median_us', math.nan):.1f} us for a median of "
        f"{solve.get('iterations_median', math.nan):.0f} iterations, of which "
        f"{solve.get('resolve_unchanged_median_us', math.nan):.1f} us is the fixed cost of a call (re-solving an "
        "unchanged solved QP); the controller avoids it on most ticks with the hot start (row below)"
    )
    pyb = [
        float(leaf["realtime_factor"])
        for path, leaf in realtime_rows(result.get("realtime_factor"))
        if "pybullet" in path and leaf.get("realtime_factor") is not None
    ]
    checks = [
        ("whole step, compiled path, median", "tick_median_us", result["tick_median_us"], "<=", profile),
        ("whole step, compiled path, p99", "tick_p99_us", result["tick_p99_us"], "<=", p99_profile),
        (
            "one compiled-term call (model_terms, direct), median",
            "compiled_call_median_us",
            result["compiled_call_median_us"],
            "<=",
            "ctypes call overhead plus copying q, v into the input buffers",
        ),
        (
            "warm-started QP solve (ProxSuite dense, update + solve), median",
            "proxsuite_warm_median_us",
            solve.get("median_us", math.nan),
            "<=",
            prox_profile,
        ),
        (
            "the controller's QP solve stage (hot start, else ProxSuite + polish), median",
            "qp_solve_median_us",
            result["qp_solve_median_us"],
            "<=",
            "ProxSuite ticks (active-set changes)",
        ),
        (
            "PyBullet simulated s per wall s (slowest scenario)",
            "pybullet_realtime_factor",
            min(pyb) if pyb else None,
            ">=",
            "see section 4",
        ),
    ]
    out = []
    for label, key, value, sense, why in checks:
        target = TARGETS[key]
        if value is None or (isinstance(value, float) and math.isnan(value)):
            out.append(
                {"target": label, "key": key, "limit": target, "value": None, "met": None, "note": "not measured"}
            )
            continue
        met = value <= target if sense == "<=" else value >= target
        miss = (value - target) if sense == "<=" else (target - value)
        note = "" if met else f"missed by {miss:.3g} ({100 * miss / target:.0f}%); profile: {why}"
        out.append(
            {"target": label, "key": key, "limit": target, "sense": sense, "value": value, "met": met, "note": note}
        )
    return out


# -------------------------------------------------------------- report
def _fmt(x: float | None, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}f}"


def _markdown(r: dict) -> str:
    m = r["machine"]
    lib = ", ".join(f"{k} {v}" for k, v in m["libraries"].items() if v)
    missing = [k for k, v in m["libraries"].items() if not v]
    comp = m.get("compiler") or {}
    lines = [
        "# biped_slide benchmarks (issue 5)",
        "",
        f"Machine: {m['cpu']}, {m['cores']} cores, load average {m['load_average']}, {m['platform']}.  ",
        f"Python {m['python']}; {lib}.  ",
        f"C compiler of the terms: {comp.get('version', '-')} {' '.join(comp.get('flags', []))}.  ",
        f"Mode: {'quick' if r['quick'] else 'full'}; {r['elapsed_s']:.1f} s.  "
        + (f"Not installed: {', '.join(missing)}." if missing else ""),
        "",
        "Inputs: "
        + "; ".join(
            f"`{x['name']}` {x['ticks']} ticks ({', '.join(f'{k} {n}' for k, n in x['modes'].items())})"
            for x in r["inputs"]
        )
        + ". Times in us: median / p99 / max over every tick (the machine is shared: p99 and max carry its noise).",
        "",
        "## Targets",
        "",
        "| target | limit | measured | met | note |",
        "|---|---|---|---|---|",
    ]
    for t in r["targets"]:
        met = "-" if t["met"] is None else ("yes" if t["met"] else "**no**")
        lines.append(
            f"| {t['target']} | {t.get('sense', '')} {t['limit']:g} | {_fmt(t['value'], 2)} | {met} | {t['note']} |"
        )
    tick = r["tick"]
    lines += [
        "",
        "## 1. A tick, stage by stage",
        "",
        "`BalanceController.step` over the recorded states, and the same tick with each stage timed "
        "(the stage marks of `step` itself, checked to give the unmarked step's torques).",
        "",
        "| stage | compiled path | general path | general / compiled (median) |",
        "|---|---|---|---|",
    ]
    for k in STAGES:
        a, b = tick["compiled"]["stages"][k], tick["general"]["stages"][k]
        lines.append(
            f"| {k} | {_fmt(a['median_us'])} / {_fmt(a['p99_us'])} / {_fmt(a['max_us'], 0)} "
            f"| {_fmt(b['median_us'])} / {_fmt(b['p99_us'])} / {_fmt(b['max_us'], 0)} "
            f"| {b['median_us'] / a['median_us']:.1f} |"
        )
    a, b = tick["compiled"]["step"], tick["general"]["step"]
    lines += [
        f"| sum of stage medians | {_fmt(tick['compiled']['sum_of_stage_medians_us'])} "
        f"| {_fmt(tick['general']['sum_of_stage_medians_us'])} | |",
        f"| **whole step** | **{_fmt(a['median_us'])} / {_fmt(a['p99_us'])} / {_fmt(a['max_us'], 0)}** "
        f"| {_fmt(b['median_us'])} / {_fmt(b['p99_us'])} / {_fmt(b['max_us'], 0)} "
        f"| {b['median_us'] / a['median_us']:.1f} |",
        "",
        f"QP answered by the hot start in {100 * tick['compiled']['hot_start_fraction']:.1f}% of the ticks, "
        f"by ProxSuite in {100 * tick['compiled']['proxsuite_fraction']:.1f}%. "
        "The stages cover the whole step: the input checks count to model_terms, the TickRecord to output "
        "(medians do not add up to the whole step's median).",
        "",
        "## 2. Code paths of the symbolic terms",
        "",
        "Per call, on recorded states: the compiled library through the direct call (inputs copied into its "
        "buffers, one ctypes call), the same through `CompiledFunction.__call__`, `casadi.Function` called from "
        f"Python, and Pinocchio/NumPy where it exists. Agreement: max |a - b| / max(1, |b|) <= {AGREEMENT_TOL:g}.",
        "",
        "| function | compiled direct | compiled __call__ | casadi.Function | ratio | Pinocchio / NumPy | ratio "
        "| agreement casadi | agreement NumPy | ok |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, e in r["code_paths"].items():
        d, c, k = e["compiled_direct"], e["compiled_call"], e["casadi"]
        npy = e["numpy"]
        npy_time = _fmt(npy["median_us"], 2) if npy else "none"
        npy_ratio = f"{e['ratio_numpy']:.1f}x" if npy else "-"
        npy_agree = f"{e['agreement_numpy']:.1e}" if npy else "-"
        lines.append(
            f"| {name} | {_fmt(d['median_us'], 2)} / {_fmt(d['p99_us'], 2)} | {_fmt(c['median_us'], 2)} "
            f"| {_fmt(k['median_us'], 2)} | {e['ratio_casadi']:.1f}x | {npy_time} | {npy_ratio} "
            f"| {e['agreement_casadi']:.1e} | {npy_agree} | {'yes' if e['agrees'] else '**no**'} |"
        )
    labels = {e["numpy_label"] for e in r["code_paths"].values() if e["numpy_label"]}
    lines += ["", "NumPy columns: " + "; ".join(sorted(labels)) + ". The equation terms have no NumPy form.", ""]
    lines += [
        "## 3. QP solvers on the recorded QPs",
        "",
        f"{r['qp_count']} QPs the controller met (both runs, every mode). Torque difference: largest "
        "|tau - tau_controller| (N m) against the controller's answer (ProxSuite + polish, or hot start).",
        "",
        "| solver | median | p99 | max | vs controller (median) | failures | max torque diff |",
        "|---|---|---|---|---|---|---|",
    ]
    ref = r["qp_solvers"]["controller"]["median_us"]
    for e in r["qp_solvers"].values():
        if not e.get("installed"):
            lines.append(f"| {e['label']} | not installed (`pip install biped_slide[bench]`) | | | | | |")
            continue
        if "error" in e:
            lines.append(f"| {e['label']} | failed: {e['error']} | | | | | |")
            continue
        lines.append(
            f"| {e['label']} | {_fmt(e['median_us'])} | {_fmt(e['p99_us'])} | {_fmt(e['max_us'], 0)} "
            f"| {e['median_us'] / ref:.1f}x | {e['failures']} | {e['max_torque_diff']:.1e} |"
        )
    lines += ["", "## 4. The whole simulation", ""]
    rows = realtime_rows(r.get("realtime_factor"))
    if r.get("realtime_factor") is None:
        lines.append("Skipped: run_bench was called without a `realtime` callable (the CLI provides it).")
    else:
        lines += ["| run | simulated s / wall s | peak memory (MiB) |", "|---|---|---|"]
        for path, leaf in rows:
            lines.append(
                f"| {' / '.join(path)} | {_fmt(leaf.get('realtime_factor'), 2)} | {_fmt(_peak_memory(leaf), 1)} |"
            )
    sc = r["scaling"]
    lines += [
        "",
        "## 5. Scaling with extra inequality rows",
        "",
        f"`JointAccelerationBounds` rows (|qdd_j| <= 400 + 10 k, inactive) added through "
        f"`BalanceController(extra_constraints=...)`, `{sc['recording']}` first {sc['ticks']} ticks, "
        f"{sc.get('rounds', 1)} interleaved round(s). Whole step "
        "median / p99 (us). Compiled: the rows are traced into the generated QP assembly at construction "
        "(construction time includes the C build the first time); 'ProxSuite every tick': hot start off, "
        "so the solver's growth shows; general: constraint objects in NumPy.",
        "",
        "| extra rows | QP (n, n_eq, n_in) standing | compiled | compiled, ProxSuite every tick | general "
        "| construction (s) |",
        "|---|---|---|---|---|---|",
    ]
    for e in sc["rows"]:
        s = e["qp_size_standing"]
        c, cp, g = e["compiled"], e["compiled_proxsuite_every_tick"], e["general"]
        lines.append(
            f"| {e['extra_rows']} | ({s['n']}, {s['n_eq']}, {s['n_in']}) "
            f"| {_fmt(c['median_us'])} / {_fmt(c['p99_us'])} "
            f"| {_fmt(cp['median_us'])} / {_fmt(cp['p99_us'])} | {_fmt(g['median_us'])} / {_fmt(g['p99_us'])} "
            f"| {c['construction_s']:.2f} |"
        )
    base = sc["rows"][0]
    last = sc["rows"][-1]
    lines += [
        "",
        f"From 0 to {last['extra_rows']} rows: compiled median {base['compiled']['median_us']:.1f} -> "
        f"{last['compiled']['median_us']:.1f} us, ProxSuite every tick "
        f"{base['compiled_proxsuite_every_tick']['median_us']:.1f} -> "
        f"{last['compiled_proxsuite_every_tick']['median_us']:.1f} us.",
        "",
        f"Agreement checks: {'all passed' if r['agreement_ok'] else '**FAILED**'}.",
        "",
    ]
    return "\n".join(lines)


# ----------------------------------------------------------------- main
def run_bench(
    out_dir: Path,
    quick: bool,
    progress: Progress | None = None,
    realtime: Callable[[bool], dict] | None = None,
) -> dict:
    """Run every benchmark; write ``out_dir/bench.json`` and ``out_dir/bench.md``.

    Parameters
    ----------
    out_dir : Path
        Output directory (created).
    quick : bool
        Short inputs and few repeats (well under a minute; for CI).
    progress : callable, optional
        Called with a one-line message as each section starts.
    realtime : callable, optional
        ``realtime(quick) -> {scenario: {engine: {"realtime_factor": simulated s per wall s,
        "peak_memory_MiB": ..., ...}}}`` (any nesting; a leaf is a dict with ``realtime_factor``,
        see :func:`realtime_rows`); stored as is under ``realtime_factor``, and the PyBullet target
        is checked on the leaves whose key path names ``pybullet``.  When None the section is
        skipped (``realtime_factor`` is None).

    Returns
    -------
    dict
        What ``bench.json`` holds; among others ``tick_median_us``, ``tick_p99_us``,
        ``compiled_call_median_us``, ``casadi_call_median_us``, ``qp_solve_median_us``,
        ``proxsuite_warm_median_us``, ``realtime_factor``, ``targets``, ``agreement_ok``.
    """
    start = time.perf_counter()
    say = progress or (lambda _msg: None)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    model = BipedModel()
    terms = load_terms(model)
    say("recording closed-loop inputs")
    recordings = recorded_inputs(quick)
    result: dict = {"quick": quick, "machine": machine_info(terms)}
    result["inputs"] = []
    probe = BalanceController(model, terms=terms)
    for rec in recordings:
        probe.reset(mode=rec.mode, mu=rec.mu)
        modes = [probe.step(q, v, f, t)[1].mode for q, v, f, t in rec.states()]
        result["inputs"].append(
            {"name": rec.name, "ticks": len(rec), "modes": {m_: modes.count(m_) for m_ in dict.fromkeys(modes)}}
        )
    gc.collect()
    say("1/5 tick stages")
    result["tick"] = bench_tick(model, recordings, terms, repeats=1 if quick else 3)
    comp = result["tick"]["compiled"]
    result["tick_median_us"] = comp["step"]["median_us"]
    result["tick_p99_us"] = comp["step"]["p99_us"]
    result["tick_max_us"] = comp["step"]["max_us"]
    result["general_tick_median_us"] = result["tick"]["general"]["step"]["median_us"]
    say("2/5 code paths")
    result["code_paths"] = bench_code_paths(model, recordings, terms, n_states=100 if quick else 1000)
    result["compiled_call_median_us"] = result["code_paths"]["model_terms"]["compiled_direct"]["median_us"]
    result["casadi_call_median_us"] = result["code_paths"]["model_terms"]["casadi"]["median_us"]
    say("3/5 QP solvers")
    qps = recorded_qps(model, recordings, terms, limit=300 if quick else 10**9)
    result["qp_count"] = len(qps)
    result["qp_solvers"] = bench_solvers(qps, dict(comp["stages"]["qp_solve"]), probe.layout.tau)
    result["qp_solve_median_us"] = comp["stages"]["qp_solve"]["median_us"]
    result["qp_solve_p99_us"] = comp["stages"]["qp_solve"]["p99_us"]
    result["proxsuite_warm_median_us"] = result["qp_solvers"]["proxsuite_warm"].get("median_us", math.nan)
    say("4/5 realtime factor" + ("" if realtime else " (skipped: no realtime callable)"))
    result["realtime_factor"] = realtime(quick) if realtime is not None else None
    say("5/5 scaling with extra rows")
    result["scaling"] = bench_scaling(
        model, recordings[0], terms, n_ticks=500 if quick else 2000, rounds=1 if quick else 3
    )
    result["agreement_ok"] = bool(
        all(e["agrees"] for e in result["code_paths"].values())
        and all(result["tick"][p]["staged_matches_step_max_torque_diff"] <= 1e-9 for p in ("compiled", "general"))
    )
    result["targets"] = _targets(result)
    result["elapsed_s"] = time.perf_counter() - start
    (out_dir / "bench.json").write_text(json.dumps(result, indent=2, sort_keys=True, default=float) + "\n")
    (out_dir / "bench.md").write_text(_markdown(result))
    return result
