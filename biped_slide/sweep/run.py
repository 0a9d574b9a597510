"""One run of a sweep: parameters in, one results row out (never an exception).

:func:`run_task` is a pure function of its :class:`~biped_slide.sweep.expand.RunTask`:
it loads the base scenario with the run's overrides, sets the duration
(``settle_s`` after the predicted stop, :mod:`biped_slide.analysis.prediction`),
runs it (:func:`biped_slide.scenario.run_scenario`) and computes the
metrics and the log digest exactly as ``biped-slide simulate`` does.  Any
exception becomes a failure row holding the exception and its traceback.

The result has two parts: ``row``, which is the same in any process for the
same task (the results table), and ``timing``, which is not (wall time,
real-time factor, ProxSuite's iteration count, the worker's process id).
Whether a run succeeded is judged later, from the row, by :func:`outcome`.
"""

from __future__ import annotations

import json
import math
import os
import shlex
import traceback
from typing import Any

from biped_slide.analysis.log import log_columns
from biped_slide.analysis.metrics import compute_metrics
from biped_slide.analysis.prediction import StopPrediction, mu_star_jump, predict_scenario_stop, stop_margin_deg
from biped_slide.analysis.report import log_digest
from biped_slide.scenario import Scenario, load_scenario, run_scenario
from biped_slide.sweep.expand import RunTask
from biped_slide.sweep.spec import SuccessRule

#: Metrics that differ from process to process (wall-clock times; ProxSuite's iteration count, docs of analysis.log).
NONDETERMINISTIC = ("wall_time_s", "realtime_factor", "qp_proxsuite_iterations_max")
#: Metrics already in the row's identity columns.
_IDENTITY = ("scenario", "engine")


def toml_value(value: Any) -> str:
    """``value`` as TOML text that reads back to the same value (floats by ``repr``, strings quoted)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string: JSON's escapes are TOML's
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{_toml_key(k)} = {toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(f"no TOML form for {value!r}")


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def simulate_command(scenario: str, engine: str, overrides: dict[str, Any]) -> str:
    """The ``biped-slide simulate`` line that repeats a run bit for bit (shell-quoted)."""
    parts = ["biped-slide", "simulate", scenario, "--engine", engine]
    for key, value in overrides.items():
        parts += ["--set", f"{key}={toml_value(value)}"]
    return shlex.join(parts)


def _cell(value: Any) -> Any:
    """A table cell: scalars as they are, lists and tables as JSON text."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    if hasattr(value, "item"):  # a NumPy scalar
        return value.item()
    return json.dumps(value, sort_keys=True, default=lambda x: x.item() if hasattr(x, "item") else str(x))


def task_scenario(task: RunTask, overrides: dict[str, Any] | None = None) -> tuple[Scenario, StopPrediction | None]:
    """The scenario one run of a sweep runs, and the stop prediction its duration came from (None without one).

    Parameters
    ----------
    task : RunTask
    overrides : dict, optional
        Keys set over the task's own (a controller key, say), before the prediction.

    Returns
    -------
    scenario : Scenario
        With a predicted duration rule, ``scenario.duration`` is the predicted stop plus ``settle_s``.
    prediction : StopPrediction or None
    """
    values = {**task.overrides, **(overrides or {})}
    scenario = load_scenario(task.scenario, overrides=values)
    if not task.duration.get("predicted", False):
        return scenario, None
    prediction = predict_scenario_stop(scenario, cap_s=task.duration["cap_s"])
    values["scenario.duration"] = prediction.t_stop_s + task.duration["settle_s"]
    return load_scenario(task.scenario, overrides=values), prediction


def run_task(task: RunTask) -> dict[str, Any]:
    """Run one task; return ``{"run_id", "row", "timing"}`` (a failure row on any exception).

    Parameters
    ----------
    task : RunTask
    """
    overrides = dict(task.overrides)
    row: dict[str, Any] = {"run_id": task.run_id, "scenario": task.scenario, "engine": task.engine}
    row.update({k: _cell(v) for k, v in overrides.items()})
    timing: dict[str, Any] = {"run_id": task.run_id, "engine": task.engine, "pid": os.getpid()}
    try:
        scenario, prediction = task_scenario(task)
        if prediction is not None:
            row["predicted_stop_s"] = prediction.t_stop_s
            row["predicted_slid_back"] = prediction.slid_back
            row["predicted_capped"] = prediction.capped
            terrain, friction = scenario.terrain(), scenario.friction()
            row["mu_star_jump"] = mu_star_jump(terrain, friction, prediction)
            row["stop_margin_deg"] = stop_margin_deg(terrain, friction, prediction)
            overrides["scenario.duration"] = scenario["scenario.duration"]
        row["command"] = simulate_command(task.scenario, task.engine, overrides)
        run = run_scenario(scenario, task.engine)
        cols = log_columns(run.log, run.scenario, run.model)
        metrics = compute_metrics(run.log, run.scenario, cols)
        row.update({k: _cell(v) for k, v in sorted(scenario.values.items())})
        row.update({k: _cell(v) for k, v in sorted(scenario.controller_overrides.items())})
        row.update({k: _cell(v) for k, v in metrics.items() if k not in NONDETERMINISTIC and k not in _IDENTITY})
        row["final_mode"] = str(cols["mode"][-1]) if len(cols["mode"]) else None
        if run.stop_mpc is not None:  # the receding-horizon stop's plans; their wall times are the machine's
            for key, value in run.stop_mpc.items():
                (timing if "wall" in key else row)[f"stop_mpc_{key}"] = _cell(value)
        row["log_sha256"] = log_digest(cols)
        row["error"] = None
        row["traceback"] = None
        timing.update({k: _cell(metrics.get(k)) for k in NONDETERMINISTIC})
    except Exception as exc:  # a run that raises is a failure of that run, never of the sweep
        row["error"] = f"{type(exc).__name__}: {exc}"
        row["traceback"] = traceback.format_exc()
        row.setdefault("command", simulate_command(task.scenario, task.engine, overrides))
    return {"run_id": task.run_id, "row": row, "timing": timing}


def failure_result(task: RunTask, error: str, trace: str) -> dict[str, Any]:
    """The result of a run whose worker failed outside :func:`run_task` (a crashed process, a lost task)."""
    row: dict[str, Any] = {"run_id": task.run_id, "scenario": task.scenario, "engine": task.engine}
    row.update({k: _cell(v) for k, v in task.overrides.items()})
    row["command"] = simulate_command(task.scenario, task.engine, dict(task.overrides))
    row["error"] = error
    row["traceback"] = trace
    return {"run_id": task.run_id, "row": row, "timing": {"run_id": task.run_id, "engine": task.engine}}


def outcome(row: dict[str, Any], rule: SuccessRule) -> tuple[bool, str]:
    """(success, cause) of a row under ``rule``; cause is "" for a success.

    The causes, the first that applies: ``exception: <type>``,
    ``fell: <reason>``, ``ended <mode>, not <final_mode>``,
    ``torso beyond <bound> deg at the end``.
    """
    if row.get("error"):
        return False, f"exception: {str(row['error']).split(':', 1)[0]}"
    if row.get("fell"):
        return False, f"fell: {row.get('fall_reason')}"
    if row.get("final_mode") != rule.final_mode:
        return False, f"ended {row.get('final_mode')}, not {rule.final_mode}"
    torso = row.get("final_torso_deg")
    if torso is None or not abs(torso) <= rule.max_final_torso_deg:
        return False, f"torso beyond {rule.max_final_torso_deg:g} deg at the end"
    return True, ""
