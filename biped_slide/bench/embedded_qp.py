"""Embedded QP solver candidates on the recorded QPs, all timed from C: the choice of the C tick's solver.

Every recorded QP (the Python controller's, with its answer: ProxSuite polished on its active set, or the
hot start) is solved from C (``qp_harness.c``, ``clock_gettime`` around each solve) by

* ``active_set``: the C tick's dual active-set solver (``biped_slide/controller/qp_active_set.c``), cold;
* ``qrqp``: CasADi's active-set ``qrqp`` conic, as the C CasADi generates for it (``casadi.conic`` +
  ``CodeGenerator``), cold;
* ``proxsuite_cold`` / ``proxsuite_warm``: ProxSuite's dense solver behind a C ABI
  (``qp_proxsuite_shim.cpp``, compiled with g++ against the headers of the proxsuite wheel and the Eigen
  headers of the casadi wheel), initialised for each QP, or updated and warm-started from the previous one
  (the Python controller's way);

then each answer is polished with ``kkt.c`` on its active set, as the controller does.  Reported per QP shape
(one per mode): time per solve (the polish not included), failures (no answer, an answer whose polish is not
the optimum, or an unpolished one more than 1e-6 off its constraints), the largest torque difference from the
Python controller's answer, polished and not, and the number of QPs whose torques differ from it by more than
1e-6 N m.  The builds go into the build cache (:mod:`biped_slide.build`).
"""

from __future__ import annotations

import json
import shutil
import struct
import subprocess
import sysconfig
from pathlib import Path

import casadi as ca
import numpy as np

from biped_slide import build
from biped_slide.bench.solvers import RecordedQP
from biped_slide.config import load_config
from biped_slide.controller.ctick import load_tick
from biped_slide.errors import CodegenError
from biped_slide.model import BipedModel

HERE = Path(__file__).parent
FLAGS = ("-O2",)
#: The candidates, in the harness's order.
SOLVER_NAMES = ("active_set", "qrqp", "proxsuite_cold", "proxsuite_warm")


def _include_dirs() -> list[Path]:
    site = Path(sysconfig.get_paths()["purelib"])
    proxsuite = site / "cmeel.prefix" / "include"
    eigen = Path(ca.__file__).parent / "include" / "eigen3"
    missing = [str(p) for p in (proxsuite / "proxsuite", eigen / "Eigen") if not p.is_dir()]
    if missing:
        raise CodegenError(f"headers not found: {missing} (the proxsuite and casadi wheels ship them)")
    return [proxsuite, eigen]


def _run(cmd: list[str], cwd: Path) -> None:
    proc = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
        raise CodegenError(f"build failed ({' '.join(cmd[:3])} ...): {first}")


def _qrqp_source(name: str, n: int, n_rows: int) -> bytes:
    solver = ca.conic(name, "qrqp", {"h": ca.Sparsity.dense(n, n), "a": ca.Sparsity.dense(n_rows, n)},
                      {"print_iter": False, "print_header": False, "print_info": False, "error_on_fail": True,
                       "max_iter": 200})  # fmt: skip
    cg = ca.CodeGenerator(f"{name}.c", {"casadi_real": "double"})
    cg.add(solver)
    return cg.dump().encode()


def harness(model: BipedModel, shape: tuple[int, int, int]) -> Path:
    """The harness for QPs of ``shape`` (n, n_eq, n_in), built into the cache once."""
    cxx, cc = shutil.which("g++") or shutil.which("c++"), build.find_compiler()
    if cxx is None or cc is None:
        raise CodegenError("the embedded QP comparison needs a C and a C++ compiler")
    library, _ = load_tick(model, load_config())
    n, n_eq, n_in = shape
    name = f"qrqp_{n}_{n_eq}_{n_in}"
    sources = {
        "qp_harness.c": (HERE / "qp_harness.c").read_bytes(),
        "qp_proxsuite_shim.cpp": (HERE / "qp_proxsuite_shim.cpp").read_bytes(),
        f"{name}.c": _qrqp_source(name, n, n_eq + n_in),
        **{k: (library.parent / k).read_bytes() for k in ("bs_qp.c", "bs_kkt.c", "bs_tick.h", "bs_tick_config.h")},
    }
    key = build.cache_key([sources[k] for k in sorted(sources)], FLAGS)
    directory = build.default_cache_dir() / f"qpbench-{key}"
    exe = directory / "qp_harness"
    if exe.is_file():
        return exe
    directory.mkdir(parents=True, exist_ok=True)
    for k, data in sources.items():
        (directory / k).write_bytes(data)
    inc = [f"-I{p}" for p in _include_dirs()]
    _run([cxx, *FLAGS, "-std=c++17", *inc, "-c", "qp_proxsuite_shim.cpp", "-o", "shim.o"], directory)
    objects = []
    for src in ("qp_harness.c", "bs_qp.c", "bs_kkt.c", f"{name}.c"):
        obj = src.replace(".c", ".o")
        _run([cc, *FLAGS, f"-DQRQP={name}", "-c", src, "-o", obj], directory)
        objects.append(obj)
    _run([cxx, *FLAGS, "-o", "qp_harness.tmp", *objects, "shim.o", "-lm"], directory)
    (directory / "qp_harness.tmp").replace(exe)
    return exe


def bench_embedded_qp(model: BipedModel, qps: list[RecordedQP], tau: slice) -> dict:
    """Per QP shape, each candidate's numbers (see the module docstring) from one harness run."""
    groups: dict[tuple[int, int, int], list[RecordedQP]] = {}
    for rec in qps:
        p = rec.problem
        groups.setdefault((p.n, p.n_eq, p.n_in), []).append(rec)
    out = {}
    for shape, recs in groups.items():
        exe = harness(model, shape)
        blob = bytearray(struct.pack("4i", *shape, len(recs)))
        for rec in recs:
            p = rec.problem
            for a in (p.H, p.g, p.A, p.b, p.C, p.l, p.u, p.lower, p.upper, rec.x):
                blob += np.asarray(a, dtype=np.float64).ravel(order="F").tobytes()
        data = exe.parent / f"qps-{shape[0]}-{shape[1]}-{shape[2]}.bin"
        per = data.with_suffix(".txt")
        data.write_bytes(bytes(blob))
        proc = subprocess.run([str(exe), str(data), str(tau.start), str(tau.stop - tau.start), str(per)],
                              capture_output=True, text=True, check=True)  # fmt: skip
        result = json.loads(proc.stdout)
        flights = np.array([rec.flight for rec in recs])
        rows = np.loadtxt(per, ndmin=2)
        for k, name in enumerate(SOLVER_NAMES):  # where the failures and the differing torques are
            mine = rows[rows[:, 0] == k]
            index = mine[:, 1].astype(int)
            off = (mine[:, 2] == 1) | (np.nan_to_num(mine[:, 3], nan=0.0) > 1e-6)
            result[name]["failed_or_off_in_flight"] = int(np.sum(off & flights[index]))
            result[name]["failed_or_off_in_contact"] = int(np.sum(off & ~flights[index]))
        result["flight_qps"] = int(flights.sum())
        data.unlink()
        per.unlink()
        out["x".join(map(str, shape))] = result
    return out
