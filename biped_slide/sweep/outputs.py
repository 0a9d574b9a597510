"""A sweep's results: the runs table (Parquet, CSV), the summary (Markdown, JSON) and the success maps (PNG).

* ``runs.parquet``, ``runs.csv``: one row per run, sorted by run id: what
  ran (``tick_backend`` and ``loop``, each ``"c"`` or ``"python"``, see
  :mod:`biped_slide.analysis.metrics`), the outcome (``success``,
  ``cause``), every parameter (the overrides and every resolved scenario
  key), every metric of ``metrics.json`` but the process-dependent ones,
  the log digest, the ``biped-slide simulate`` line that repeats the run,
  and for a failed run its exception and traceback.  The same spec and seed
  give the same table on either sweep backend (local or Ray).
* ``timings.csv``: what differs from process to process (wall time,
  real-time factor, ProxSuite's largest iteration count, the process id).
* ``summary.md``, ``summary.json``: the success rate with its 95 % Wilson
  score interval, overall and per engine; the causes of failure; the runs
  per tick backend and loop (``ran_with``); the worst cases with their
  command lines; the success maps; the run times; how the predicted stop
  compares with the measured one.
* ``heatmap_<x>__<y>.png``: the success rate per cell over two axes, one
  panel per engine; a continuous axis is cut into equal-width bins.
"""

from __future__ import annotations

import csv
import json
import math
from collections import Counter
from collections.abc import Sequence
from importlib import resources
from pathlib import Path
from statistics import median
from typing import Any

import numpy as np

from biped_slide.sweep.run import outcome
from biped_slide.sweep.spec import HeatMap, SweepSpec

#: z of a two-sided 95 % normal interval.
Z95 = 1.959963984540054
_FIRST = (
    "run_id",
    "scenario",
    "engine",
    "tick_backend",
    "loop",
    "success",
    "cause",
    "fell",
    "fall_reason",
    "final_mode",
    "final_torso_deg",
    "max_abs_torso_deg",
    "qp_failures",
    "predicted_stop_s",
    "stop_time_s",
    "log_sha256",
)
_LAST = ("error", "traceback", "command")


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """The Wilson score interval of a binomial proportion (95 % by default); None for n = 0.

    The bounds are the two p with (k/n - p)^2 = z^2 p (1 - p) / n.
    """
    if n <= 0:
        return None
    if not 0 <= successes <= n:
        raise ValueError(f"successes must be in [0, {n}], got {successes}")
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z / (1 + z2 / n) * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def build_table(results: Sequence[dict[str, Any]], spec: SweepSpec) -> tuple[list[str], list[dict[str, Any]]]:
    """(columns, rows): the rows sorted by run id, each judged by the spec's success rule."""
    rows = []
    for result in sorted(results, key=lambda r: r["run_id"]):
        row = dict(result["row"])
        row["success"], row["cause"] = outcome(row, spec.success)
        rows.append(row)
    names = set().union(*(r.keys() for r in rows)) if rows else set()
    swept = [k for k in spec.swept_keys if k in names]
    first = [c for c in _FIRST if c in names or c in ("success", "cause")]
    last = [c for c in _LAST if c in names]
    params = sorted(c for c in names if "." in c and c not in swept)
    rest = sorted(names - set(first) - set(last) - set(swept) - set(params))
    columns = [*first, *swept, *params, *rest, *last]
    return columns, [{c: row.get(c) for c in columns} for row in rows]


def _column_kind(values: list[Any]) -> str:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return "bool"
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "int"
    if present and all(isinstance(v, int | float) and not isinstance(v, bool) for v in present):
        return "float"
    return "str"


def _as_kind(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == "float":
        return float(value)
    if kind == "str" and not isinstance(value, str):
        return json.dumps(value)
    return value


def write_parquet(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    """``runs.parquet`` (pyarrow): bool, int64, float64 or string columns, nulls where a run has no value."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    types = {"bool": pa.bool_(), "int": pa.int64(), "float": pa.float64(), "str": pa.string()}
    arrays, fields = [], []
    for c in columns:
        values = [r[c] for r in rows]
        kind = _column_kind(values)
        arrays.append(pa.array([_as_kind(v, kind) for v in values], type=types[kind]))
        fields.append(pa.field(c, types[kind]))
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), path)


def _csv_cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def write_csv(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    """A CSV of the rows: floats by ``repr`` (exact), booleans ``true``/``false``, a missing value empty."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(columns)
        for r in rows:
            w.writerow([_csv_cell(r[c]) for c in columns])


# ---------------------------------------------------------------------------- heat maps
def axis_cells(values: Sequence[Any], bins: int) -> tuple[list[str], list[int | None]]:
    """(labels, cell of each value): one cell per distinct value for text, booleans or at most ``bins`` distinct
    numbers, else ``bins`` equal-width bins from the smallest value to the largest."""
    present = [v for v in values if v is not None]
    distinct = sorted(set(present), key=lambda v: (isinstance(v, str), v))
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in present)
    if not numeric or len(distinct) <= bins:
        index = {v: i for i, v in enumerate(distinct)}
        return [_label(v) for v in distinct], [None if v is None else index[v] for v in values]
    lo, hi = float(min(present)), float(max(present))
    edges = np.linspace(lo, hi, bins + 1)
    labels = [f"{_label(edges[i])} to {_label(edges[i + 1])}" for i in range(bins)]
    cells = [
        None if v is None else int(min(max(np.searchsorted(edges, v, side="right") - 1, 0), bins - 1)) for v in values
    ]
    return labels, cells


def _label(v: Any) -> str:
    if isinstance(v, float | np.floating):
        return f"{float(v):.3g}"
    return str(v)


def heatmap_file(h: HeatMap) -> str:
    """The file name of a success map."""
    return f"heatmap_{h.x}__{h.y}.png".replace("/", "_")


def write_heatmap(path: Path, h: HeatMap, rows: list[dict[str, Any]], engines: Sequence[str]) -> dict:
    """One PNG: the success rate per cell over ``h.x`` and ``h.y``, a panel per engine; returns the cells' counts."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, xcell = axis_cells([r.get(h.x) for r in rows], h.bins)
    ys, ycell = axis_cells([r.get(h.y) for r in rows], h.bins)
    width = 1.5 + (0.8 * max(len(xs), 3) + 0.6) * len(engines)
    fig, axes = plt.subplots(1, len(engines), figsize=(width, 2.0 + 0.45 * len(ys)), squeeze=False, sharey=True)
    cells: dict[str, list[list[list[int]]]] = {}
    cmap = matplotlib.colormaps["RdYlGn"].with_extremes(bad="#dddddd")
    image = None
    for ax, engine in zip(axes[0], engines, strict=True):
        ok = np.zeros((len(ys), len(xs)), dtype=int)
        n = np.zeros((len(ys), len(xs)), dtype=int)
        for r, i, j in zip(rows, xcell, ycell, strict=True):
            if r["engine"] == engine and i is not None and j is not None:
                n[j, i] += 1
                ok[j, i] += bool(r["success"])
        rate = np.ma.masked_where(n == 0, ok / np.maximum(n, 1))
        image = ax.imshow(rate, origin="lower", cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
        for j in range(len(ys)):
            for i in range(len(xs)):
                if n[j, i]:
                    ax.text(i, j, f"{ok[j, i]}/{n[j, i]}", ha="center", va="center", fontsize=7)
        ax.set_xticks(range(len(xs)), xs, rotation=45, ha="right", fontsize=7)
        ax.set_yticks(range(len(ys)), ys, fontsize=7)
        ax.set_xlabel(h.x)
        if ax is axes[0][0]:
            ax.set_ylabel(h.y)
        ax.set_title(f"success rate, {engine}", fontsize=9)
        cells[engine] = [[[int(ok[j, i]), int(n[j, i])] for i in range(len(xs))] for j in range(len(ys))]
    if image is not None:
        fig.colorbar(image, ax=list(axes[0]), shrink=0.8, label="succeeded / runs")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return {"x": h.x, "y": h.y, "x_cells": xs, "y_cells": ys, "succeeded_runs": cells, "file": path.name}


# ---------------------------------------------------------------------------- summary
def _rate(rows: list[dict[str, Any]]) -> dict[str, Any]:
    k, n = sum(bool(r["success"]) for r in rows), len(rows)
    ci = wilson_interval(k, n)
    return {"runs": n, "succeeded": k, "rate": k / n if n else None, "ci95": list(ci) if ci else None}


def _severity(row: dict[str, Any], limit: float) -> tuple:
    """Sort key of the worst cases: failures first (exceptions, then by torso peak), then the successes
    closest to the bound on the final torso angle."""
    peak = row.get("max_abs_torso_deg")
    final = row.get("final_torso_deg")
    return (
        bool(row["success"]),
        not row.get("error"),
        -(abs(final) / limit if final is not None and limit > 0 else math.inf) if row["success"] else 0.0,
        -(peak if peak is not None else math.inf),
        row["run_id"],
    )


def _ran_with(rows: list[dict[str, Any]]) -> dict[str, int]:
    """How many of ``rows`` ran with each tick backend and loop (``"tick c, loop c"``: n); the runs that raised
    before their loop, or rows without the columns (a journal of an older version), are left out."""
    counts = Counter(
        f"tick {r['tick_backend']}, loop {r['loop']}" for r in rows if r.get("tick_backend") and r.get("loop")
    )
    return dict(sorted(counts.items()))


def _present(values) -> list[float]:
    return [v for v in values if v is not None]


def _spec_label(spec: SweepSpec) -> str:
    """The spec's file as a reader finds it: a shipped spec by its place in the package, else its path."""
    shipped = Path(str(resources.files("biped_slide.config") / "sweeps"))
    source = Path(spec.source)
    try:
        return f"biped_slide/config/sweeps/{source.resolve().relative_to(shipped.resolve())}"
    except ValueError:
        return spec.source


def summarise(spec: SweepSpec, rows: list[dict[str, Any]], timings: dict[str, dict], maps: list[dict]) -> dict:
    """``summary.json``: rates, causes, worst cases, maps, run times and the stop prediction's error."""
    engines = [e for e in spec.engines if any(r["engine"] == e for r in rows)]
    causes: dict[str, dict[str, int]] = {}
    for r in rows:
        if not r["success"]:
            cause = r["cause"]
            causes.setdefault(cause, Counter())[r["engine"]] += 1
    worst = sorted(rows, key=lambda r: _severity(r, spec.success.max_final_torso_deg))[: spec.worst]
    times: dict[str, Any] = {}
    prediction: dict[str, Any] = {}
    for e in engines:
        mine = [r for r in rows if r["engine"] == e]
        wall = _present(timings.get(r["run_id"], {}).get("wall_time_s") for r in mine)
        factor = _present(timings.get(r["run_id"], {}).get("realtime_factor") for r in mine)
        sim = _present(r.get("duration_s") for r in mine)
        times[e] = {
            "runs_timed": len(wall),
            "median_wall_s": median(wall) if wall else None,
            "total_wall_s": sum(wall) if wall else None,
            "median_simulated_s": median(sim) if sim else None,
            "median_realtime_factor": median(factor) if factor else None,
        }
        stops = [
            (r["predicted_stop_s"], r["stop_time_s"])
            for r in mine
            if r.get("predicted_stop_s") is not None and r.get("stop_time_s") is not None
        ]
        if stops:
            err = [m - p for p, m in stops]
            prediction[e] = {
                "runs": len(err),
                "median_error_s": median(err),
                "median_abs_error_s": median(abs(x) for x in err),
                "max_abs_error_s": max(abs(x) for x in err),
            }
    return {
        "name": spec.name,
        "spec": _spec_label(spec),
        "runs": len(rows),
        "rule": {
            "not fallen": True,
            "final_mode": spec.success.final_mode,
            "max_final_torso_deg": spec.success.max_final_torso_deg,
        },
        "duration": vars(spec.duration),
        "success": {"all": _rate(rows), **{e: _rate([r for r in rows if r["engine"] == e]) for e in engines}},
        "causes": {
            c: dict(sorted(per.items())) for c, per in sorted(causes.items(), key=lambda kv: -sum(kv[1].values()))
        },
        "qp_failure_runs": {
            e: sum(1 for r in rows if r["engine"] == e and (r.get("qp_failures") or 0) > 0) for e in engines
        },
        "ran_with": {e: _ran_with([r for r in rows if r["engine"] == e]) for e in engines},
        "worst": [
            {
                k: r.get(k)
                for k in (
                    "run_id",
                    "engine",
                    "cause",
                    "error",
                    "max_abs_torso_deg",
                    "final_torso_deg",
                    "command",
                    *spec.swept_keys,
                )
            }
            for r in worst
        ],
        "heatmaps": maps,
        "run_time": times,
        "stop_prediction": prediction,
        "engines": engines,
    }


def _pct(x: float | None) -> str:
    return "n/a" if x is None else f"{100 * x:.1f} %"


def _num(x: Any) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, float):
        return f"{x:.3g}"
    return str(x)


def summary_markdown(s: dict) -> str:
    """``summary.md`` from :func:`summarise`'s dict."""
    engines = s["engines"]
    rule = s["rule"]
    d = s["duration"]
    lines = [
        f"# Sweep `{s['name']}`",
        "",
        f"Spec: `{s['spec']}`; {s['runs']} runs. A run succeeds when, at its end, the robot has not fallen, is "
        f"{rule['final_mode']}, and its torso is within {rule['max_final_torso_deg']:g} degrees of upright.",
        (
            f"Each run lasts until {d['settle_s']:g} s after its predicted stop (the CoM as a point mass sliding under "
            f"Coulomb friction along the ground, capped at {d['cap_s']:g} s)."
            if d["predicted"]
            else "Each run lasts its scenario's `scenario.duration`."
        ),
        "",
        "## Success rate",
        "",
        "| engines | runs | succeeded | rate | 95 % interval (Wilson score) |",
        "|---|---|---|---|---|",
    ]
    for key in ["all", *engines]:
        r = s["success"][key]
        ci = r["ci95"]
        interval = "n/a" if ci is None else f"{_pct(ci[0])} to {_pct(ci[1])}"
        lines.append(f"| {key} | {r['runs']} | {r['succeeded']} | {_pct(r['rate'])} | {interval} |")
    lines += ["", "## Causes of failure", ""]
    if s["causes"]:
        lines += ["| cause | " + " | ".join(engines) + " | all |", "|---|" + "---|" * (len(engines) + 1)]
        for cause, per in s["causes"].items():
            lines.append(
                f"| {cause} | " + " | ".join(str(per.get(e, 0)) for e in engines) + f" | {sum(per.values())} |"
            )
    else:
        lines.append("No run failed.")
    lines += [
        "",
        "Runs with at least one QP failure: " + ", ".join(f"{e} {n}" for e, n in s["qp_failure_runs"].items()) + ".",
    ]
    ran_with = {e: per for e, per in s.get("ran_with", {}).items() if per}  # absent from an older summary
    if ran_with:
        lines += [
            "",
            "Runs per tick backend and loop: "
            + "; ".join(f"{e}: " + ", ".join(f"{n} with {k}" for k, n in per.items()) for e, per in ran_with.items())
            + ".",
        ]
    lines += [
        "",
        "## Worst cases",
        "",
        "Failures first (exceptions, then by torso peak), then the successes closest to the bound on the final "
        "torso angle. Each line repeats its run bit for bit (the same log digest).",
        "",
    ]
    for k, w in enumerate(s["worst"], 1):
        if w.get("error"):
            what = f"raised {w['error']}"
        else:
            peak, end = _num(w["max_abs_torso_deg"]), _num(w["final_torso_deg"])
            what = f"{w['cause'] or 'succeeded'}; torso peak {peak} deg, at the end {end} deg"
        lines += [
            f"{k}. `{w['run_id']}` ({w['engine']}): {what}",
            "",
            "   ```",
            f"   {w['command']}",
            "   ```",
        ]
    if s["heatmaps"]:
        lines += ["", "## Success maps", ""]
        for m in s["heatmaps"]:
            lines += [f"![success rate over {m['x']} and {m['y']}]({m['file']})", ""]
    lines += [
        "",
        "## Run time",
        "",
        "| engine | runs timed | median wall time [s] | total [s] | median simulated [s] | median real-time factor |",
        "|---|---|---|---|---|---|",
    ]
    for e, t in s["run_time"].items():
        lines.append(
            f"| {e} | {t['runs_timed']} | {_num(t['median_wall_s'])} | {_num(t['total_wall_s'])} "
            f"| {_num(t['median_simulated_s'])} | {_num(t['median_realtime_factor'])} |"
        )
    if s["stop_prediction"]:
        lines += [
            "",
            "## The stop prediction",
            "",
            "Measured stop (metrics' `stop_time_s`) minus predicted, over the runs that stopped sliding:",
            "",
            "| engine | runs | median [s] | median abs [s] | max abs [s] |",
            "|---|---|---|---|---|",
        ]
        for e, p in s["stop_prediction"].items():
            lines.append(
                f"| {e} | {p['runs']} | {p['median_error_s']:+.3f} | {p['median_abs_error_s']:.3f} "
                f"| {p['max_abs_error_s']:.3f} |"
            )
    return "\n".join(lines).rstrip() + "\n"


def write_outputs(out: Path, spec: SweepSpec, results: Sequence[dict[str, Any]]) -> dict:
    """Write every output file into ``out``; return the summary dict."""
    columns, rows = build_table(results, spec)
    write_parquet(out / "runs.parquet", columns, rows)
    write_csv(out / "runs.csv", columns, rows)
    timings = {r["run_id"]: r.get("timing", {}) for r in results}
    t_cols = ["run_id", "engine", "wall_time_s", "realtime_factor", "qp_proxsuite_iterations_max", "pid"]
    write_csv(out / "timings.csv", t_cols, [{c: timings[r["run_id"]].get(c) for c in t_cols} for r in rows])
    engines = [e for e in spec.engines if any(r["engine"] == e for r in rows)]
    maps = [write_heatmap(out / heatmap_file(h), h, rows, engines) for h in spec.heatmaps]
    summary = summarise(spec, rows, timings, maps)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True) + "\n")
    (out / "summary.md").write_text(summary_markdown(summary))
    return summary
