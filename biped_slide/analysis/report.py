"""Simulate a scenario into a folder of results, and reproduce the paper's Section 4 as a report.

``simulate`` writes into its folder: ``log.npz`` and ``log.csv`` (one row
per tick, units in the column names), ``metrics.json``, ``scenario.json``
(every resolved scenario key and the controller keys set, so the run can be repeated, and what ran:
:meth:`~biped_slide.scenario.ScenarioRun.execution`), the PNG figures of
:mod:`biped_slide.analysis.plots` and, on request, ``video.gif`` and
``replay.html`` (:mod:`biped_slide.analysis.video`, :mod:`biped_slide.analysis.replay_html`).
``reproduce`` runs the three scenarios in each engine and writes
``report.md``: for each number the paper reports, the paper's value, ours
and the difference, with the figures inline, and for each scenario a table
of the engines' agreement (:func:`agreement_table`).
"""

from __future__ import annotations

import hashlib
import json
import sys
import time
import tomllib
from collections.abc import Callable, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from biped_slide.analysis.log import log_columns, write_log
from biped_slide.analysis.metrics import compute_metrics
from biped_slide.analysis.plots import FIGURES, paper_figure, write_figures
from biped_slide.description import DEFAULT_ROBOT, load_description, shipped_robots
from biped_slide.files import prepare_output_dir
from biped_slide.scenario import ENGINES, Scenario, available_engines, load_scenario, run_scenario, scenario_names


class ProgressBar:
    """A one-line text progress bar on a stream (stderr by default)."""

    def __init__(self, label: str, stream=None, width: int = 30) -> None:
        self.label, self.stream, self.width = label, stream or sys.stderr, width
        self._last = -1
        self._start = time.perf_counter()

    def __call__(self, k: int, n: int) -> None:
        pct = int(100 * k / max(n, 1))
        if not self.stream.isatty():
            pct -= pct % 10  # a log file gets a line per 10 %, not a carriage-return stream
        if pct == self._last:
            return
        self._last = pct
        filled = self.width * pct // 100
        elapsed = time.perf_counter() - self._start
        bar = "#" * filled + "." * (self.width - filled)
        start = "\r" if self.stream.isatty() else ""
        self.stream.write(f"{start}{self.label} [{bar}] {pct:3d}% {elapsed:5.1f} s")
        if k >= n or not self.stream.isatty():
            self.stream.write("\n")
        self.stream.flush()

    def close(self) -> None:
        """End the line if the run stopped early."""
        if 0 <= self._last < 100 and self.stream.isatty():
            self.stream.write("\n")
            self.stream.flush()


def _json_default(x: Any) -> Any:
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"not JSON serialisable: {x!r}")


def log_digest(cols: dict[str, np.ndarray]) -> str:
    """SHA-256 of every log column's bytes, in column order (the determinism check)."""
    h = hashlib.sha256()
    for name, arr in cols.items():
        h.update(name.encode())
        h.update(np.ascontiguousarray(arr).tobytes())
    return h.hexdigest()


def simulate(
    scenario: Scenario,
    engine: str,
    out: Path,
    video: bool = False,
    duration: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    gui: bool = False,
    html: bool = False,
) -> dict:
    """Run ``scenario`` in ``engine`` and write its results into ``out``; return the metrics.

    ``video`` adds ``video.gif`` (25 frames per second), ``html`` adds ``replay.html``
    (the page of :mod:`biped_slide.analysis.replay_html`, 60 frames per second of data).
    """
    out = prepare_output_dir(out)
    run = run_scenario(scenario, engine, duration=duration, progress=progress, workdir=out, gui=gui)
    cols = log_columns(run.log, run.scenario, run.model)
    metrics = compute_metrics(run.log, run.scenario, cols)
    metrics["log_sha256"] = log_digest(cols)
    meta = {
        "scenario": scenario.as_tree(),
        "controller": dict(sorted(scenario.controller_overrides.items())),
        "engine": engine,
        "source": scenario.source,
        **run.execution(),  # the tick backend and the loop that ran, and why not C where not
    }
    write_log(cols, out, meta)
    (out / "scenario.json").write_text(json.dumps(meta, indent=2, sort_keys=True, default=_json_default) + "\n")
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2, default=_json_default) + "\n")
    if run.stop_mpc is not None:
        (out / "stop_mpc.json").write_text(json.dumps(run.stop_mpc, indent=2, default=_json_default) + "\n")
    write_figures(cols, out, f"{scenario.name} ({engine})")
    title = f"{scenario.name} ({engine})"
    if video:
        from biped_slide.analysis.frames import run_frames
        from biped_slide.analysis.video import GIF_FPS, write_video

        write_video(run_frames(run, cols, GIF_FPS, title), out / "video.gif")
    if html:
        from biped_slide.analysis.frames import run_frames
        from biped_slide.analysis.replay_html import HTML_FPS, write_html

        write_html(run_frames(run, cols, HTML_FPS, title), out / "replay.html")
    return metrics


def paper_results() -> dict[str, dict[str, dict]]:
    """The numbers Section 4 reports (``config/paper_results.toml``)."""
    with (resources.files("biped_slide.config") / "paper_results.toml").open("rb") as fh:
        return tomllib.load(fh)


def _fmt(x: Any) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, list):
        return "[" + ", ".join(_fmt(v) for v in x) + "]"
    if isinstance(x, float):
        return f"{x:.3g}" if abs(x) < 1e4 else f"{x:.0f}"
    return str(x)


def _diff(paper: Any, ours: Any, kind: str) -> str:
    if ours is None:
        return "n/a"
    if isinstance(paper, list):
        if not isinstance(ours, list):
            return "n/a"
        return "[" + ", ".join(_diff(p, o, kind) for p, o in zip(paper, ours, strict=False)) + "]"
    if kind == "max":
        return "within" if ours <= paper else f"exceeds by {_fmt(ours - paper)}"
    if kind == "min":
        return "within" if ours >= paper else f"below by {_fmt(paper - ours)}"
    return f"{ours - paper:+.3g}"


#: The agreement table's columns: (metrics.json key, heading); a column appears where some engine has a value.
AGREEMENT_COLUMNS: tuple[tuple[str, str], ...] = (
    ("stop_time_s", "stop time [s]"),
    ("max_abs_torso_deg", "torso peak [deg]"),
    ("max_abs_torso_sliding_deg", "torso peak while sliding [deg]"),
    ("mu_est_uphill", "mu* uphill"),
    ("mu_est_downhill", "mu* downhill"),
    ("max_u_error_m", "max U error [m]"),
)


def agreement_table(per_engine: dict[str, dict]) -> list[str]:
    """Markdown rows comparing the engines on one scenario: one row per engine, then the spread (max - min).

    Columns (:data:`AGREEMENT_COLUMNS`): the stop time, the torso peak (over
    the run and while sliding), mu* settled on the slopes, the largest U
    tracking error; a column none of the engines has a number for is left
    out (mu* on the slopes exists on the trapezoid only, the stop in the
    sliding scenarios only).
    """

    def number(x: Any) -> bool:
        return isinstance(x, int | float) and not isinstance(x, bool)

    columns = [(key, head) for key, head in AGREEMENT_COLUMNS if any(number(m.get(key)) for m in per_engine.values())]
    if not columns:
        return []
    lines = ["| engine | fell | " + " | ".join(head for _, head in columns) + " |", "|---|---|" + "---|" * len(columns)]
    for engine, m in per_engine.items():
        cells = " | ".join(_fmt(m.get(key)) for key, _ in columns)
        lines.append(f"| {engine} | {_fmt(m.get('fell'))} | {cells} |")
    spread = []
    for key, _ in columns:
        values = [float(m[key]) for m in per_engine.values() if number(m.get(key))]
        spread.append(_fmt(max(values) - min(values)) if len(values) > 1 else "n/a")
    lines.append("| spread (max - min) | | " + " | ".join(spread) + " |")
    return lines


def write_report(
    out: Path,
    results: dict[str, dict[str, dict]],
    notes: Sequence[str] = (),
    robots: dict[str, dict[str, dict[str, dict]]] | None = None,
    tables: dict[str, dict[str, dict]] | None = None,
) -> Path:
    """``report.md`` from ``results[scenario][engine]`` metrics (and ``robots[robot][scenario][engine]``).

    The figures are linked from the run folders.
    """
    paper = paper_results()
    engines = sorted({e for per in results.values() for e in per}, key=ENGINES.index)
    lines = [
        "# Section 4 of the paper, reproduced",
        "",
        "Each table row is a number the paper reports: the paper's value, ours in each engine and the",
        "difference (ours - paper; for a bound, whether ours stays within it). Metric definitions:",
        "`biped_slide/analysis/metrics.py`; how the experiments are set up: `docs/experiments.md`.",
        "",
    ]
    lines += [f"- {n}" for n in notes]
    lines += [
        "",
        "## Set-up",
        "",
        "- Every engine runs the same scenario files (`biped_slide/config/scenarios/`) and the same controller",
        "  parameters: Table 2 (`sliding.toml`) and Table 3 (`standing.toml`) with biped_slide's named departures",
        '  for the operating envelope (`departures.toml`, `docs/controller.md`; the section "The tables as',
        "  printed\" below runs without them). **No parameter was changed for PyBullet or MuJoCo.** The engines'",
        "  own settings: `docs/experiments.md`.",
        "- Choices the paper leaves open (`controller.toml`, `docs/controller.md`): the knee reference (-90 deg),",
        "  torque, acceleration and slack limits, the mu* filter and F_y guard, the sliding/standing switch,",
        "  the stopping phase (the last 0.3 s of a predicted slide runs the standing equation, its target paced",
        "  by the CoM's remaining slide), and flight: while the measured F_y <= 1 N the QP's torque is not used",
        "  (the paper's QP assumes contact throughout; with its torque the trapezoid falls after the foot's",
        "  15-100 ms flight over the convex kink to the flat top), and the joints place the foot for the landing",
        "  (the mode's U on its target, the leg extending; `flight.landing`).",
        "- Terrain: a 1.1 m run-in (puts the first slope change at the paper's 0.23 s), slope lengths along the",
        "  slope; the foot is a 0.02 m sphere (the paper's point foot has no radius).",
    ]
    for name, per_engine in results.items():
        first = per_engine[engines[0]] if engines[0] in per_engine else next(iter(per_engine.values()))
        lines += ["", f"## {name} (Section {first.get('section', '?')})", ""]
        header = "| quantity | paper | " + " | ".join(f"ours, {e} | diff, {e}" for e in per_engine) + " |"
        lines += [header, "|" + "---|" * (2 + 2 * len(per_engine))]
        general = {
            "fell": {"value": False, "kind": "value", "text": "fell", "unit": ""},
            "qp_failures": {"value": 0, "kind": "value", "text": "QP failures", "unit": ""},
            "final_torso_deg": {"value": 0.0, "kind": "value", "text": "torso at the end", "unit": "deg"},
        }
        rows = {**paper.get(name, {}), **general}
        for key, spec in rows.items():
            cells = []
            for m in per_engine.values():
                ours = m.get(key)
                if key == "fell":
                    cells += [_fmt(ours) + (f" ({m.get('fall_reason')})" if ours else ""), ""]
                else:
                    cells += [_fmt(ours), _diff(spec["value"], ours, spec["kind"]) if key != "qp_failures" else ""]
            unit = f" [{spec['unit']}]" if spec.get("unit") else ""
            lines.append(f"| {spec['text']}{unit} | {_fmt(spec['value'])} | " + " | ".join(cells) + " |")
        extra = ["stop_time_s", "mode_switch_time_s", "fy_min_N", "fy_max_N", "airborne_s", "realtime_factor"]
        ran = (f"{e}: tick {_fmt(m.get('tick_backend'))}, loop {_fmt(m.get('loop'))}" for e, m in per_engine.items())
        lines += [
            "",
            "Also measured: "
            + "; ".join(f"{e}: " + ", ".join(f"{k} = {_fmt(m.get(k))}" for k in extra) for e, m in per_engine.items())
            + ".",
            "",
            "Ran with (the controller's tick, the loop): " + "; ".join(ran) + ".",
        ]
        agreement = agreement_table(per_engine)
        if len(per_engine) > 1 and agreement:
            lines += ["", f"### Agreement across engines, {name}", "", *agreement]
        for engine in per_engine:
            lines += ["", f"### Figures, {engine}", ""]
            for fig, (what, _) in FIGURES.items():
                number = paper_figure(fig, name)
                label = f"Fig. {number}: {what}" if number else what
                if number or fig in ("equilibrium.png", "torso.png", "fy.png"):
                    lines.append(f"![{label}]({name}/{engine}/{fig})")
                    lines.append("")
    if tables:
        lines += _tables_section(results, tables)
    if robots:
        lines += _robots_section(robots, engines)
    path = out / "report.md"
    path.write_text("\n".join(lines).rstrip() + "\n")
    return path


#: The metrics the section on the tables as printed compares: (metrics.json key, heading).
TABLES_COLUMNS = (
    ("fell", "fell"),
    ("max_abs_torso_deg", "torso peak [deg]"),
    ("max_abs_torso_sliding_deg", "torso peak sliding [deg]"),
    ("max_u_error_m", "max U error [m]"),
    ("stop_time_s", "stop [s]"),
    ("final_torso_deg", "torso at the end [deg]"),
)


def _tables_section(results: dict[str, dict[str, dict]], tables: dict[str, dict[str, dict]]) -> list[str]:
    """Each experiment with Tables 2-3 as printed (``controller.departures = false``) beside the default."""
    lines = [
        "",
        "## The tables as printed",
        "",
        "The same experiments without biped_slide's departures from Tables 2-3 (`--set controller.departures=false`:",
        "the paper's law and values; the choices of `controller.toml` stay). The defaults above carry them for the",
        'operating envelope beyond these three set-ups (`docs/controller.md`, "The operating envelope").',
        "",
        "| experiment | engine | parameters | " + " | ".join(head for _, head in TABLES_COLUMNS) + " |",
        "|---|---|---|" + "---|" * len(TABLES_COLUMNS),
    ]
    for name, per_engine in tables.items():
        for engine, printed in per_engine.items():
            for label, m in (("default", results.get(name, {}).get(engine)), ("tables as printed", printed)):
                if m is None:
                    continue
                cells = " | ".join(_fmt(m.get(key)) for key, _ in TABLES_COLUMNS)
                lines.append(f"| {name} | {engine} | {label} | {cells} |")
    return lines


def _robots_section(robots: dict[str, dict[str, dict[str, dict]]], engines: Sequence[str]) -> list[str]:
    """The report's section on the other shipped robots: each experiment that makes physical sense for them."""
    lines = [
        "",
        "## Other robots",
        "",
        "The same controller, with no code change, on the other shipped robots (`urdf/`): each runs the",
        "experiments its description names, with the values its description carries (`docs/robots.md`).",
        "",
        "| robot | experiment | engine | fell | torso peak [deg] | torso at the end [deg] | stop [s] | QP failures "
        "| torso figure |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for robot, per_scenario in robots.items():
        for name, per_engine in per_scenario.items():
            for engine in engines:
                m = per_engine.get(engine)
                if m is None:
                    continue
                fell = _fmt(m["fell"]) + (f" ({m['fall_reason']})" if m["fell"] else "")
                lines.append(
                    f"| {robot} | {name} | {engine} | {fell} | {_fmt(m['max_abs_torso_deg'])} "
                    f"| {_fmt(m['final_torso_deg'])} | {_fmt(m.get('stop_time_s'))} | {m['qp_failures']} "
                    f"| [torso.png](robots/{robot}/{name}/{engine}/torso.png) |"
                )
    return lines


def reproduce(
    out: Path,
    engines: Sequence[str] | None = None,
    scenarios: Sequence[str] | None = None,
    duration: float | None = None,
    overrides: dict[str, Any] | None = None,
    progress: bool = True,
    robots: Sequence[str] | None = None,
    tables_as_printed: bool = True,
) -> Path:
    """Run the scenarios in each engine into ``out/<scenario>/<engine>/`` and write ``out/report.md``.

    ``robots`` (default: every shipped robot but the paper's) also run each
    scenario their description names, into ``out/robots/<robot>/<scenario>/<engine>/``,
    for the report's section on other robots.
    ``tables_as_printed`` also runs each scenario with Tables 2-3 as printed
    (``controller.departures = false``) in the reference engine (or the first
    one), into ``out/tables-as-printed/<scenario>/<engine>/``, unless
    ``overrides`` sets ``controller.departures`` itself.
    ``engines`` defaults to every installed one (:func:`biped_slide.scenario.available_engines`).
    """
    engines = available_engines() if engines is None else tuple(engines)
    out = prepare_output_dir(out)
    results: dict[str, dict[str, dict]] = {}
    chosen = list(scenarios or scenario_names())
    for name in chosen:
        results[name] = _run_all(name, engines, out / name, duration, overrides, progress, label=name)
    if robots is None:
        robots = [r for r in shipped_robots() if r != DEFAULT_ROBOT]
    robot_results: dict[str, dict[str, dict[str, dict]]] = {}
    for robot in robots:
        description = load_description(robot)
        for name in [s for s in (description.scenarios or chosen) if s in chosen]:
            per_engine = _run_all(
                name, engines, out / "robots" / description.name / name, duration,
                {**(overrides or {}), "robot.description": robot}, progress, label=f"{description.name}/{name}",
            )  # fmt: skip
            robot_results.setdefault(description.name, {})[name] = per_engine
    tables: dict[str, dict[str, dict]] = {}
    if tables_as_printed and engines and "controller.departures" not in (overrides or {}):
        engine = "reference" if "reference" in engines else engines[0]
        for name in chosen:
            tables[name] = _run_all(
                name, [engine], out / "tables-as-printed" / name, duration,
                {**(overrides or {}), "controller.departures": False}, progress, label=f"tables/{name}",
            )  # fmt: skip
    notes = []
    if duration is not None:
        notes.append(f"Runs shortened to {duration} s (the paper's runs are 10 s); late-time numbers are n/a.")
    if overrides:
        notes.append(f"Parameters overridden: {overrides}.")
    (out / "results.json").write_text(json.dumps(results, indent=2, default=_json_default) + "\n")
    (out / "robots.json").write_text(json.dumps(robot_results, indent=2, default=_json_default) + "\n")
    (out / "tables-as-printed.json").write_text(json.dumps(tables, indent=2, default=_json_default) + "\n")
    return write_report(out, results, notes, robot_results, tables)


def _run_all(
    name: str,
    engines: Sequence[str],
    folder: Path,
    duration: float | None,
    overrides: dict[str, Any] | None,
    progress: bool,
    label: str,
) -> dict[str, dict]:
    """One scenario in each engine into ``folder/<engine>``: {engine: metrics}."""
    scenario = load_scenario(name, overrides=overrides)
    per_engine: dict[str, dict] = {}
    for engine in engines:
        bar = ProgressBar(f"{label:30s} {engine:9s}") if progress else None
        try:
            m = simulate(scenario, engine, folder / engine, duration=duration, progress=bar)
        finally:
            if bar is not None:
                bar.close()
        m["section"] = scenario["scenario.section"]
        per_engine[engine] = m
    return per_engine
