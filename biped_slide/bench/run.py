"""All the benchmarks of the 1 kHz loop in one run: ``bench.json`` and ``bench.md``."""

from __future__ import annotations

import gc
import json
import math
import time
from collections.abc import Callable
from pathlib import Path

from biped_slide.bench.code_paths import bench_code_paths
from biped_slide.bench.ctick import bench_c_tick, bench_pybullet_loop, bench_python_c_tick
from biped_slide.bench.engine import bench_reference_step
from biped_slide.bench.inputs import Recording, recorded_inputs
from biped_slide.bench.report import markdown, slowest_realtime, targets
from biped_slide.bench.scaling import EXTRA_ROWS, bench_scaling
from biped_slide.bench.solvers import bench_solvers, recorded_qps
from biped_slide.bench.tick import bench_tick
from biped_slide.bench.timing import machine_info
from biped_slide.config import load_config
from biped_slide.controller import BalanceController
from biped_slide.equations import resolve_mode_equations
from biped_slide.files import prepare_output_dir
from biped_slide.model import BipedModel
from biped_slide.providers import compiled_provider

Progress = Callable[[str], None]


def run_bench(
    out_dir: Path,
    quick: bool,
    progress: Progress | None = None,
    realtime: Callable[[bool], dict] | None = None,
    recordings: list[Recording] | None = None,
    extra_rows: tuple[int, ...] = EXTRA_ROWS,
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
        see :func:`realtime_rows`); stored as is under ``realtime_factor``; the slowest leaf whose key
        path names ``pybullet`` (``reference``, ``mujoco``) is ``pybullet_realtime_factor``
        (``reference_realtime_factor``, ``mujoco_realtime_factor``), each checked against its target.
        When None the section is skipped (those keys are None).
    recordings : list of Recording, optional
        The inputs (default :func:`~biped_slide.bench.inputs.recorded_inputs`, quick or full).
    extra_rows : tuple of int
        The numbers of extra inequality rows of the scaling section.

    Returns
    -------
    dict
        What ``bench.json`` holds; among others ``tick_median_us``, ``tick_p99_us``,
        ``compiled_call_median_us``, ``casadi_call_median_us``, ``qp_solve_median_us``,
        ``proxsuite_warm_median_us``, ``realtime_factor``, ``reference_realtime_factor``, ``mujoco_realtime_factor``,
        ``reference_step_median_us`` (the reference engine's own step, compiled backend), ``c_tick_median_us``,
        ``c_tick_p99_us`` (the C tick timed from C by the generated example), ``python_c_tick_median_us``
        (``BalanceController(backend="c").step``), ``pybullet_c_realtime_factor`` (a PyBullet closed loop with
        the C controller), ``targets``, ``agreement_ok``.
    """
    start = time.perf_counter()
    say = progress or (lambda _msg: None)
    out_dir = prepare_output_dir(out_dir)
    model = BipedModel()
    equations = resolve_mode_equations(load_config(), model)
    provider = compiled_provider(model, equations.unique())
    if recordings is None:
        say("recording closed-loop inputs")
        recordings = recorded_inputs(quick)
    result: dict = {"quick": quick, "machine": machine_info(provider.library.directory)}
    result["inputs"] = []
    probe = BalanceController(model, provider=provider)
    for rec in recordings:
        probe.reset(mode=rec.mode, mu=rec.mu)
        modes = [probe.step(q, v, f, t)[1].mode for q, v, f, t in rec.states()]
        result["inputs"].append(
            {"name": rec.name, "ticks": len(rec), "modes": {m_: modes.count(m_) for m_ in dict.fromkeys(modes)}}
        )
    gc.collect()
    say("1/7 tick stages")
    result["tick"] = bench_tick(model, recordings, provider, repeats=1 if quick else 3)
    comp = result["tick"]["compiled"]
    result["tick_median_us"] = comp["step"]["median_us"]
    result["tick_p99_us"] = comp["step"]["p99_us"]
    result["tick_max_us"] = comp["step"]["max_us"]
    result["general_tick_median_us"] = result["tick"]["general"]["step"]["median_us"]
    say("2/7 code paths")
    result["code_paths"] = bench_code_paths(model, recordings, equations, n_states=100 if quick else 1000)
    result["compiled_call_median_us"] = result["code_paths"]["model_terms"]["compiled_direct"]["median_us"]
    result["casadi_call_median_us"] = result["code_paths"]["model_terms"]["casadi"]["median_us"]
    say("3/7 QP solvers")
    qps = recorded_qps(model, recordings, provider, limit=300 if quick else 10**9)
    result["qp_count"] = len(qps)
    result["qp_solvers"] = bench_solvers(qps, dict(comp["stages"]["qp_solve"]), probe.layout.tau)
    result["qp_solve_median_us"] = comp["stages"]["qp_solve"]["median_us"]
    result["qp_solve_p99_us"] = comp["stages"]["qp_solve"]["p99_us"]
    result["proxsuite_warm_median_us"] = result["qp_solvers"]["proxsuite_warm"].get("median_us", math.nan)
    say("4/7 realtime factor" + ("" if realtime else " (skipped: no realtime callable)"))
    result["realtime_factor"] = realtime(quick) if realtime is not None else None
    result["pybullet_realtime_factor"] = slowest_realtime(result["realtime_factor"], "pybullet")
    result["reference_realtime_factor"] = slowest_realtime(result["realtime_factor"], "reference")
    result["mujoco_realtime_factor"] = slowest_realtime(result["realtime_factor"], "mujoco")
    say("5/7 the reference engine's step")
    result["reference_step"] = bench_reference_step(model, recordings, provider, n_python=50 if quick else 300)
    result["reference_step_median_us"] = result["reference_step"]["compiled"]["median_us"]
    say("6/7 scaling with extra rows")
    result["scaling"] = bench_scaling(
        model, recordings[0], provider, n_ticks=500 if quick else 2000, rounds=1 if quick else 3, extra_rows=extra_rows
    )
    say("7/7 the whole tick in C")
    result["c_tick"] = bench_c_tick(model, recordings, repeats=2 if quick else 5)
    result["c_tick_median_us"] = result["c_tick"].get("step", {}).get("median_us")
    result["c_tick_p99_us"] = result["c_tick"].get("step", {}).get("p99_us")
    result["python_c_tick"] = bench_python_c_tick(model, recordings, provider, repeats=1 if quick else 3)
    result["python_c_tick_median_us"] = result["python_c_tick"]["step"]["median_us"]
    result["pybullet_loop"] = bench_pybullet_loop(model, "trapezoid", duration=1.0 if quick else 10.0)
    result["pybullet_c_realtime_factor"] = result["pybullet_loop"]["realtime_factor"]
    result["agreement_ok"] = bool(
        all(e["agrees"] for e in result["code_paths"].values())
        and all(result["tick"][p]["staged_matches_step_max_torque_diff"] <= 1e-9 for p in ("compiled", "general"))
        and result["python_c_tick"]["max_torque_diff_vs_python"] <= 1e-9
    )
    result["targets"] = targets(result)
    result["elapsed_s"] = time.perf_counter() - start
    (out_dir / "bench.json").write_text(json.dumps(result, indent=2, sort_keys=True, default=float) + "\n")
    (out_dir / "bench.md").write_text(markdown(result))
    return result
