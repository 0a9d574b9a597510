"""The benchmarks' targets and their Markdown report (``bench.md``)."""

from __future__ import annotations

import math

from biped_slide.bench.code_paths import AGREEMENT_TOL
from biped_slide.bench.tick import STAGES

#: Targets of the 1 kHz loop (us, except the realtime factor).
TARGETS = {
    "tick_median_us": 50.0,
    "tick_p99_us": 150.0,
    "compiled_call_median_us": 2.0,
    "proxsuite_warm_median_us": 15.0,
    "qp_solve_median_us": 15.0,
    "pybullet_realtime_factor": 10.0,
    "reference_realtime_factor": 20.0,
    "mujoco_realtime_factor": 30.0,
    "c_tick_median_us": 5.0,
    "c_tick_p99_us": 15.0,
    "python_c_tick_median_us": 10.0,
    "pybullet_c_realtime_factor": 15.0,
}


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


def slowest_realtime(rt: dict | None, engine: str) -> float | None:
    """The smallest realtime factor among the leaves whose key path names ``engine``, or None."""
    factors = [
        float(leaf["realtime_factor"])
        for path, leaf in realtime_rows(rt)
        if engine in path and leaf.get("realtime_factor") is not None
    ]
    return min(factors) if factors else None


def _peak_memory(leaf: dict) -> float | None:
    for key in ("peak_memory_MiB", "peak_memory_mb", "peak_memory_MB"):
        if key in leaf:
            return float(leaf[key])
    return None


def targets(result: dict) -> list[dict]:
    """Each target with its measured value, whether it is met and, if not, by how much and where the time goes."""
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
    rt = result.get("realtime_factor")
    ref_step = result.get("reference_step") or {}
    budget = 1e6 / TARGETS["reference_realtime_factor"] / 1e3  # us of wall time per 1 ms tick
    ref_profile = (
        f"a tick may take {budget:.0f} us; the controller's step alone has median "
        f"{result['tick_median_us']:.1f} us (section 1), the reference engine's step "
        f"{ref_step.get('compiled', {}).get('median_us', math.nan):.1f} us (section 4; Python backend "
        f"{ref_step.get('python', {}).get('median_us', math.nan):.0f} us)"
    )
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
            slowest_realtime(rt, "pybullet"),
            ">=",
            "see section 4",
        ),
        (
            "reference simulator, simulated s per wall s (slowest scenario)",
            "reference_realtime_factor",
            slowest_realtime(rt, "reference"),
            ">=",
            ref_profile,
        ),
        (
            "MuJoCo with BalanceController, simulated s per wall s (slowest scenario)",
            "mujoco_realtime_factor",
            slowest_realtime(rt, "mujoco"),
            ">=",
            "see section 4 (the controller's tick, section 7, plus MuJoCo's step, compiled backend)",
        ),
    ]
    ct = result.get("c_tick") or {}
    loop = result.get("pybullet_loop") or {}
    floor = loop.get("floor_realtime_factor", math.nan)
    checks += [
        ("the C tick timed from C (the generated example), median", "c_tick_median_us",
         result.get("c_tick_median_us"), "<=", "see section 6"),
        ("the C tick timed from C, p99", "c_tick_p99_us", result.get("c_tick_p99_us"), "<=",
         f"noise: load average {result['machine']['load_average']}"),
        ("BalanceController(backend='c').step, median", "python_c_tick_median_us",
         result.get("python_c_tick_median_us"), "<=",
         f"the C tick {ct.get('step', {}).get('median_us', math.nan):.1f} us, the rest the call and the TickRecord"),
        ("PyBullet closed loop with the C controller, simulated s per wall s", "pybullet_c_realtime_factor",
         result.get("pybullet_c_realtime_factor"), ">=",
         f"the loop {loop.get('loop', '?')}; PyBullet's physics (stepSimulation) alone allows "
         f"{loop.get('physics_floor_realtime_factor', math.nan):.1f}x; in the Python loop "
         f"{loop.get('python_loop_realtime_factor', math.nan):.1f}x, its step through the bindings alone "
         f"{floor:.1f}x (controller median {loop.get('controller', {}).get('median_us', math.nan):.1f} us, "
         f"PyBullet step {loop.get('pybullet_step', {}).get('median_us', math.nan):.1f} us)"),
    ]  # fmt: skip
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


def _fmt(x: float | None, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    return f"{x:.{digits}f}"


def markdown(r: dict) -> str:
    """``bench.md``: the machine, the targets, and one table per section."""
    m = r["machine"]
    lib = ", ".join(f"{k} {v}" for k, v in m["libraries"].items() if v)
    missing = [k for k, v in m["libraries"].items() if not v]
    comp = m.get("compiler") or {}
    lines = [
        "# biped_slide benchmarks of the 1 kHz loop",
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
        "Python, and the NumPy path (Pinocchio, the equations' NumPy twins, the constraint objects). "
        f"Agreement: max |a - b| / max(1, |b|) <= {AGREEMENT_TOL:g}.",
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
    lines += ["", "NumPy columns: " + "; ".join(sorted(labels)) + ".", ""]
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
            lines.append(f"| {e['label']} | not installed (`pip install biped_slide[solvers]`) | | | | | |")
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
    ref = r.get("reference_step")
    if ref:
        c, p = ref["compiled"], ref["python"]
        lines += [
            "",
            "The reference engine's own step (`ReferenceSimulator.step`, one 1 ms period in 10 substeps) from "
            "the recorded states under the controller's torques: compiled backend "
            f"{_fmt(c['median_us'])} / {_fmt(c['p99_us'])} / {_fmt(c['max_us'], 0)} us over {c['n']} steps, "
            f"Python backend {_fmt(p['median_us'], 0)} / {_fmt(p['p99_us'], 0)} / {_fmt(p['max_us'], 0)} us over "
            f"{p['n']} ({ref['python_over_compiled']:.0f}x); largest velocity difference between the two "
            f"{ref['max_velocity_diff']:.1e}.",
        ]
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
    ct, pc, loop = r.get("c_tick") or {}, r.get("python_c_tick") or {}, r.get("pybullet_loop") or {}
    if ct or pc or loop:
        lines += ["## 6. The whole tick in C (docs/embedded.md)", "", "| measure | median | p99 | max | n |",
                  "|---|---|---|---|---|"]  # fmt: skip
        for label, e in (("bs_tick_step timed from C (generated example, clock_gettime)", ct.get("step")),
                         ("BalanceController(backend='c').step", pc.get("step")),
                         ("closed loop: the C controller's step", loop.get("controller")),
                         ("closed loop: PyBullet's step", loop.get("pybullet_step")),
                         ("closed loop: PyBullet's stepSimulation inside it", loop.get("pybullet_physics")),
                         ("closed loop: reading PyBullet's q, v", loop.get("pybullet_state_read"))):  # fmt: skip
            if e:
                lines.append(f"| {label} | {_fmt(e['median_us'], 2)} | {_fmt(e['p99_us'], 2)} "
                             f"| {_fmt(e['max_us'], 0)} | {e['n']} |")  # fmt: skip
        if "error" in ct:
            lines.append(f"| bs_tick_step timed from C | failed: {ct['error']} | | | |")
        if loop:
            lines += ["", f"PyBullet closed loop ({loop['scenario']}, {loop['simulated_s']:.1f} s): "
                      f"{loop['realtime_factor']:.1f}x real time with the C controller (the loop "
                      f"{loop.get('loop', '?')}); in the Python loop "
                      f"{loop.get('python_loop_realtime_factor', math.nan):.1f}x, "
                      f"PyBullet's step and state through its bindings alone {loop['floor_realtime_factor']:.1f}x, "
                      f"its physics (stepSimulation) alone "
                      f"{loop.get('physics_floor_realtime_factor', math.nan):.1f}x. Torques of the C backend "
                      f"against the Python backend: largest difference "
                      f"{pc.get('max_torque_diff_vs_python', math.nan):.1e} N m.",
                      ""]  # fmt: skip
    return "\n".join(lines)
