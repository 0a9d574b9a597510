"""Two runs side by side: their metrics in one table and their signals in the same figures (``compare.md``).

``biped-slide compare A B`` reads two folders written by ``biped-slide
simulate`` (``metrics.json``, ``log.npz``, ``scenario.json``), for example
the same experiment with the paper's equation and with a researcher's, and
writes into its output folder:

* ``compare.md``: what each run was (scenario, engine, equations, robot,
  the controller's tick backend and the loop that ran),
  every metric both have, each run's value and the difference B - A;
* ``compare_<signal>.png``: the equilibrium variable U and its target, E,
  the torso angle and F_y of both runs over time.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from biped_slide.analysis.log import read_log
from biped_slide.analysis.metrics import TEXT_KEYS
from biped_slide.errors import BipedSlideError
from biped_slide.files import prepare_output_dir

#: The overlaid signals: file stem -> (title, y label, [(column, style)]).
SIGNALS: dict[str, tuple[str, str, list[tuple[str, str]]]] = {
    "equilibrium": ("equilibrium variable U and its target U_ref", "U [m]", [("U_m", "-"), ("U_ref_m", "--")]),
    "criterion": ("postural stability criterion E", "E [kg m^2/s]", [("E_kg_m2_s", "-")]),
    "torso": ("torso angle (counter-clockwise positive)", "torso [deg]", [("torso_deg", "-")]),
    "fy": ("vertical contact force", "F_y [N]", [("fy_N", "-")]),
}


def _read_run(folder: Path) -> dict[str, Any]:
    folder = Path(folder)
    metrics_path, log_path = folder / "metrics.json", folder / "log.npz"
    if not metrics_path.is_file() or not log_path.is_file():
        raise BipedSlideError(f"{folder} is not a run folder of 'biped-slide simulate' (no metrics.json and log.npz)")
    try:
        metrics = json.loads(metrics_path.read_text())
    except json.JSONDecodeError as exc:
        raise BipedSlideError(f"corrupt {metrics_path}: {exc}") from None
    columns, meta = read_log(log_path)
    return {"folder": folder, "metrics": metrics, "columns": columns, "meta": meta}


def _setting(meta: dict, dotted: str) -> Any:
    node: Any = meta.get("scenario", {})
    for part in dotted.split("."):
        if not isinstance(node, dict) or part not in node:
            return None
        node = node[part]
    return node


def _what(run: dict[str, Any]) -> dict[str, Any]:
    meta = run["meta"]
    return {
        "folder": str(run["folder"]),
        "scenario": run["metrics"].get("scenario"),
        "engine": run["metrics"].get("engine"),
        "robot": _setting(meta, "robot.description") or "point_foot_biped",
        "sliding.equation": _setting(meta, "sliding.equation") or "sliding",
        "standing.equation": _setting(meta, "standing.equation") or "standing",
        **{key: run["metrics"].get(key) or meta.get(key) or "n/a" for key in TEXT_KEYS},  # n/a: an older run
    }


def _number(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def _fmt(x: Any) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, list):
        return "[" + ", ".join(_fmt(v) for v in x) + "]"
    return str(x)


def compare(a: Path, b: Path, out: Path, labels: tuple[str, str] = ("A", "B")) -> Path:
    """Write ``compare.md`` and the overlaid figures of runs ``a`` and ``b`` into ``out``; return the report's path."""
    runs = [_read_run(Path(a)), _read_run(Path(b))]
    out = prepare_output_dir(out)
    la, lb = labels
    what = [_what(r) for r in runs]
    lines = [
        f"# {la} and {lb} side by side",
        "",
        f"| | {la} | {lb} |",
        "|---|---|---|",
    ]
    for key in what[0]:
        lines.append(f"| {key} | {what[0][key]} | {what[1][key]} |")
    lines += ["", "## Metrics", "", f"| metric | {la} | {lb} | {lb} - {la} |", "|---|---|---|---|"]
    ma, mb = (r["metrics"] for r in runs)
    skip = {"scenario", "engine", "log_sha256", "mode_switches", "section", *TEXT_KEYS}  # the last: in the table above
    for key in [k for k in ma if k in mb and k not in skip]:
        x, y = ma[key], mb[key]
        nx, ny = _number(x), _number(y)
        diff = f"{ny - nx:+.4g}" if nx is not None and ny is not None else ""
        lines.append(f"| {key} | {_fmt(x)} | {_fmt(y)} | {diff} |")
    lines += ["", "## Signals", ""]
    for stem, (title, ylabel, columns) in SIGNALS.items():
        fig, ax = plt.subplots(figsize=(7.0, 3.4), dpi=110)
        for run, label, color in zip(runs, labels, ("C0", "C3"), strict=True):
            cols = run["columns"]
            for column, style in columns:
                if column in cols:
                    ax.plot(cols["t_s"], cols[column], style, color=color, lw=1.0, label=f"{label}: {column}")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, loc="best")
        fig.tight_layout()
        name = f"compare_{stem}.png"
        fig.savefig(out / name)
        plt.close(fig)
        lines += [f"![{title}]({name})", ""]
    path = out / "compare.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path
