"""Embedded QP solver candidates on the recorded QPs: the C tick's active-set solver, CasADi's qrqp, ProxSuite.

Each recorded QP (the controller's, with its ProxSuite-polished answer) is solved from a cold start by

* ``active_set``: the C tick's dual active-set solver (``qp_active_set.c``), then the polish of ``kkt.c``,
  as the C tick does when its hot start fails (ctypes calls; the time includes their overhead);
* ``qrqp``: CasADi's active-set ``qrqp`` conic (in-process ``casadi.Function``; its generated C runs the same
  iterations), then the same polish;
* ``proxsuite``: ProxSuite's dense solver (Python binding; init + solve each QP), then the same polish.

For each: time per solve, the iterations, failures (no answer, or one more than 1e-6 off the QP's
constraints), and the largest difference of the torques and of the whole primal from the recorded answer
(after the polish, and of the torques before it).
"""

from __future__ import annotations

import ctypes
import time

import casadi as ca
import numpy as np

from biped_slide.bench.solvers import RecordedQP
from biped_slide.bench.timing import stats
from biped_slide.config import load_config
from biped_slide.controller import kkt
from biped_slide.controller.ctick import load_tick
from biped_slide.controller.solvers import ACTIVE_TOL
from biped_slide.model import BipedModel


def _polish(helper: kkt.KKTHelper, x: np.ndarray) -> np.ndarray:
    return helper.x.copy() if helper.polish(x, ACTIVE_TOL) else x


def bench_embedded_qp(model: BipedModel, qps: list[RecordedQP], tau: slice) -> dict:
    """The three candidates side by side (see the module docstring)."""
    lib_path, _ = load_tick(model, load_config())
    lib = ctypes.CDLL(str(lib_path))
    solve = lib.bs_qp_solve
    solve.restype = ctypes.c_int
    kkt_lib = kkt.library()
    out: dict = {}
    for name in ("active_set", "qrqp", "proxsuite"):
        times, iters, fails, dtau, dx, draw = [], [], 0, 0.0, 0.0, 0.0
        cache: dict = {}
        for rec in qps:
            p = rec.problem
            n, n_eq, n_in = p.n, p.n_eq, p.n_in
            helper = kkt.KKTHelper(kkt_lib, p)
            pc = time.perf_counter_ns
            if name == "active_set":
                m = 2 * n + n_eq + n_in
                work = np.zeros(m * (m + 2) + 3 * n + n_in)
                iwork = np.zeros(3 * n + 2 * n_in, dtype=np.intc)
                act = np.zeros(n_in + n, dtype=np.intc)
                x = np.zeros(n)
                dims = np.array([n, n_eq, n_in], dtype=np.intc)
                arrays = [p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lower, p.upper]
                ptrs = (ctypes.c_void_p * 9)(*(a.ctypes.data for a in arrays))
                it = ctypes.c_int(0)
                vp = ctypes.c_void_p
                args = (vp(dims.ctypes.data), ptrs, 100, vp(act.ctypes.data), vp(x.ctypes.data),
                        vp(work.ctypes.data), vp(iwork.ctypes.data), ctypes.byref(it))  # fmt: skip
                t0 = pc()
                rc = solve(*args)
                ok = rc == 1
                raw = x.copy()
                x = _polish(helper, x) if ok else x
                times.append(pc() - t0)
                iters.append(it.value)
            elif name == "qrqp":
                key = (n, n_eq, n_in)
                if key not in cache:
                    H = ca.DM(p.H).sparsity()
                    A = ca.DM(np.vstack([p.A, p.C])).sparsity()
                    opts = {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": False,
                            "max_iter": 200}  # fmt: skip
                    cache[key] = ca.conic("qp", "qrqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(
                        n_eq + n_in, n)}, opts)  # fmt: skip
                    del H, A
                solver = cache[key]
                t0 = pc()
                res = solver(h=p.H, g=p.g, a=np.vstack([p.A, p.C]), lba=np.concatenate([p.b, p.l]),
                             uba=np.concatenate([p.b, p.u]), lbx=p.lower, ubx=p.upper)  # fmt: skip
                stats_ = solver.stats()
                x = np.array(res["x"]).ravel()
                raw = x.copy()
                ok = bool(stats_.get("success", False)) and np.isfinite(x).all()
                x = _polish(helper, x) if ok else x
                times.append(pc() - t0)
                iters.append(int(stats_.get("iter_count", 0)))
            else:
                from proxsuite import proxqp

                t0 = pc()
                qp = proxqp.dense.QP(n, n_eq, n_in, True)
                qp.settings.eps_abs, qp.settings.eps_rel = 1e-9, 0.0
                qp.settings.eps_primal_inf = qp.settings.eps_dual_inf = 1e-12
                qp.init(p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lower, p.upper)
                qp.solve()
                x = np.array(qp.results.x)
                raw = x.copy()
                ok = str(qp.results.info.status).endswith("PROXQP_SOLVED") and np.isfinite(x).all()
                x = _polish(helper, x) if ok else x
                times.append(pc() - t0)
                iters.append(int(qp.results.info.iter))
            if ok:
                eq_res, viol = p.residuals(x)
                ok = eq_res <= 1e-6 and viol <= 1e-6
            if not ok:
                fails += 1
                continue
            dtau = max(dtau, float(np.max(np.abs(x[tau] - rec.x[tau]))))
            dx = max(dx, float(np.max(np.abs(x - rec.x))))
            draw = max(draw, float(np.max(np.abs(raw[tau] - rec.x[tau]))))
        out[name] = {**stats(times), "iterations_median": float(np.median(iters)), "failures": fails,
                     "max_torque_diff": dtau, "max_primal_diff": dx, "max_torque_diff_unpolished": draw,
                     "qps": len(qps)}  # fmt: skip
    return out
