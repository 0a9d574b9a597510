"""Timing helpers of the benchmarks: statistics in microseconds, an agreement measure, the machine."""

from __future__ import annotations

import importlib.metadata
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np


def stats(ns: Sequence[float]) -> dict[str, float]:
    """Median, 99th percentile and maximum (us) of durations in ns, and their count."""
    a = np.asarray(ns, dtype=float) / 1e3
    if a.size == 0:
        return {"median_us": math.nan, "p99_us": math.nan, "max_us": math.nan, "n": 0}
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(np.max(a)),
        "n": int(a.size),
    }


def rel_err(got: object, want: object) -> float:
    """max |got - want| / max(1, |want|), infinities required to match."""
    want = np.asarray(want, dtype=float)
    got = np.asarray(got, dtype=float).reshape(want.shape)
    finite = np.isfinite(want)
    if not np.array_equal(np.isfinite(got), finite) or not np.array_equal(got[~finite], want[~finite]):
        return math.inf
    if not finite.any():
        return 0.0
    return float(np.max(np.abs(got[finite] - want[finite])) / max(1.0, float(np.max(np.abs(want[finite])))))


def timed(fn: Callable[[], object], n_warm: int = 20) -> int:
    """Duration (ns) of one call of ``fn`` after ``n_warm`` warm-up calls."""
    for _ in range(n_warm):
        fn()
    t0 = time.perf_counter_ns()
    fn()
    return time.perf_counter_ns() - t0


def _version(dist: str) -> str | None:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info(library_dir: Path | None = None) -> dict:
    """CPU model, core count, load, Python and library versions, and the C compiler of a term library."""
    cpu = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    compiler = None
    if library_dir is not None:
        try:
            compiler = json.loads((Path(library_dir) / "manifest.json").read_text()).get("compiler")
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
