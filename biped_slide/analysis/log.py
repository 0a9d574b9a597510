"""The run log as columns with units in their names, written as NPZ and CSV.

One row per control tick; the same scenario, config and seed give the same
log bit for bit.  (ProxSuite's iteration count is left out: it varies from
process to process by an iteration now and then, although its polished
solutions do not; ``metrics.json`` summarises it.)  Column names end in their SI unit
(``_s``, ``_m``, ``_rad``, ``_N``, ``_N_m``, ``_kg_m2_s`` ...); a name with no
unit suffix is dimensionless (friction coefficients, the torso recovery
coefficients, flags, counts).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from biped_slide.controller import Mode
from biped_slide.controller.modes import mode_params
from biped_slide.model import N_BASE, BipedModel
from biped_slide.scenario import Scenario, robot_model
from biped_slide.sim.runner import RunLog

#: TickRecord field -> log column (unit suffixes).
_RECORD_COLUMNS = {
    "t": "t_s",
    "mode": "mode",
    "switched": "switched",
    "foot_speed": "foot_speed_m_s",
    "mu_est": "mu_est",
    "mu_used": "mu_used",
    "mu_equation": "mu_equation",
    "E": "E_kg_m2_s",
    "U": "U_m",
    "U_dot": "U_dot_m_s",
    "U_ref": "U_ref_m",
    "delta_U": "delta_U_m",
    "beta_E": "beta_E",
    "beta_U": "beta_U",
    "torso_coefficient": "torso_coefficient",
    "U_dot_ref": "U_dot_ref_m_s",
    "U_ddot_ref": "U_ddot_ref_m_s2",
    "qp_ok": "qp_ok",
    "fallback": "fallback",
    "slack_U": "slack_U_m_s2",
    "fx_pred": "fx_pred_N",
    "fy_pred": "fy_pred_N",
    "flight": "flight",
    "force_held": "force_held",
}


def joint_columns(model: BipedModel) -> dict[str, list[str]]:
    """The per-joint column names of a robot, from its description: ``{TickRecord field or "q"/"v": [names]}``.

    A coordinate's unit is ``m`` (prismatic) or ``rad`` (revolute); a
    torque's ``N`` or ``N_m``.  For the paper's biped: ``tau_hip_N_m``,
    ``tau_knee_N_m``, ``knee_ref_rad``, ``slack_knee_rad_s2``, ``hip_rad``,
    ``hip_dot_rad_s`` ...
    """
    names, units = model.coordinate_names, model.coordinate_units
    posture = [(names[j], units[j]) for j in model.posture_joints]
    force = {"m": "N", "rad": "N_m"}
    return {
        "q": [f"{n}_{u}" for n, u in zip(names, units, strict=True)],
        "v": [f"{n}_dot_{u}_s" for n, u in zip(names, units, strict=True)],
        "tau": [f"tau_{names[j]}_{force[units[j]]}" for j in model.actuated],
        "posture_ref": [f"{n}_ref_{u}" for n, u in posture],
        "slack_posture": [f"slack_{n}_{u}_s2" for n, u in posture],
    }


def log_columns(log: RunLog, scenario: Scenario, model: BipedModel | None = None) -> dict[str, np.ndarray]:
    """Every signal the paper plots, one array per column, one row per tick.

    Besides the controller's records: the state, the contact point, the
    measured force, the true friction under the foot, the torso angle in
    degrees (``torso_deg``, this package's counter-clockwise-positive theta;
    the paper's clockwise-positive angle is its negative, ``docs/conventions.md``),
    the F_y limits alpha_min m g and alpha_max m g of the mode, and the
    friction limits +-mu F_y.

    Parameters
    ----------
    log : RunLog
        The run.
    scenario : Scenario
        The scenario it ran (terrain, controller parameters, robot).
    model : BipedModel, optional
        The robot, if the caller has it (else built from the scenario).
    """
    model = model if model is not None else robot_model(scenario)
    terrain = scenario.terrain()
    config = scenario.controller_config()
    n = len(log.records)
    cols: dict[str, np.ndarray] = {}
    for field_name, col in _RECORD_COLUMNS.items():
        cols[col] = log.column(field_name) if n else np.zeros(0)
    cols["mode"] = cols["mode"].astype(str)
    per_joint = joint_columns(model)
    for field_name in ("tau", "posture_ref", "slack_posture"):
        names = per_joint[field_name]
        values = np.array([getattr(r, field_name) for r in log.records], dtype=float).reshape(n, len(names))
        for k, name in enumerate(names):
            cols[name] = values[:, k]
    q = np.array(log.q).reshape(n, model.nq)
    v = np.array(log.v).reshape(n, model.nq)
    for k, (name, rate) in enumerate(zip(per_joint["q"], per_joint["v"], strict=True)):
        cols[name], cols[rate] = q[:, k], v[:, k]
    pc = np.array([model.contact_point(qk) for qk in q]).reshape(n, 2)
    cols["foot_x_m"], cols["foot_y_m"] = pc[:, 0], pc[:, 1]
    cols["ground_y_m"] = np.array([terrain.height(x) for x in pc[:, 0]])
    cols["ground_angle_deg"] = np.degrees([terrain.slope_angle(x) for x in pc[:, 0]])
    cols["ground_s_m"] = np.array([terrain.arc_length(x) for x in pc[:, 0]])
    force = np.array(log.force).reshape(n, 2)
    cols["fx_N"], cols["fy_N"] = force[:, 0], force[:, 1]
    cols["in_contact"] = force[:, 1] > 0.0
    cols["mu_true"] = np.array(log.mu_true)
    cols["torso_deg"] = np.degrees(q[:, N_BASE])
    mg = model.total_mass * model.gravity
    alpha = {m.value: (mode_params(config, m).qp.alpha_min, mode_params(config, m).qp.alpha_max) for m in Mode}
    cols["fy_min_N"] = np.array([alpha[m][0] * mg for m in cols["mode"]])
    cols["fy_max_N"] = np.array([alpha[m][1] * mg for m in cols["mode"]])
    cols["fx_limit_N"] = cols["mu_true"] * np.maximum(force[:, 1], 0.0)
    cols["fx_limit_ctrl_N"] = np.abs(cols["mu_used"]) * np.maximum(force[:, 1], 0.0)
    cols.update(_fault_columns(log, model, per_joint, n))
    return cols


def _fault_columns(log: RunLog, model: BipedModel, per_joint: dict[str, list[str]], n: int) -> dict[str, np.ndarray]:
    """What the faults changed (:mod:`biped_slide.sim.faults`), only for a run that had them.

    ``sensed_*``: the controller's measurement (``sensed_fx_N``, ``sensed_hip_rad`` ...);
    ``applied_tau_*``: the torque delivered under ``faults.torque_scale``;
    ``push_N``: the push's horizontal force.
    """
    cols: dict[str, np.ndarray] = {}
    if log.sensed_force:
        f = np.array(log.sensed_force[:n]).reshape(n, 2)
        cols["sensed_fx_N"], cols["sensed_fy_N"] = f[:, 0], f[:, 1]
        q = np.array(log.sensed_q[:n]).reshape(n, model.nq)
        v = np.array(log.sensed_v[:n]).reshape(n, model.nq)
        for k, (name, rate) in enumerate(zip(per_joint["q"], per_joint["v"], strict=True)):
            cols[f"sensed_{name}"], cols[f"sensed_{rate}"] = q[:, k], v[:, k]
    if log.tau_applied:
        tau = np.array(log.tau_applied[:n]).reshape(n, len(per_joint["tau"]))
        for k, name in enumerate(per_joint["tau"]):
            cols[f"applied_{name}"] = tau[:, k]
    if log.push:
        cols["push_N"] = np.array(log.push[:n], dtype=float)
    return cols


def write_log(columns: dict[str, np.ndarray], folder: Path, meta: dict) -> tuple[Path, Path]:
    """Write ``log.npz`` (arrays plus a JSON ``meta`` string) and ``log.csv``; return both paths."""
    folder.mkdir(parents=True, exist_ok=True)
    npz = folder / "log.npz"
    np.savez_compressed(npz, meta=np.array(json.dumps(meta, sort_keys=True)), **columns)
    path = folder / "log.csv"
    names = list(columns)
    rows = zip(*(columns[k] for k in names), strict=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in rows:
            w.writerow([_fmt(x) for x in row])
    return npz, path


def _fmt(x: object) -> str:
    if isinstance(x, np.bool_ | bool):
        return str(int(x))
    if isinstance(x, np.floating | float):
        return repr(float(x))
    return str(x)


def read_log(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """Read a ``log.npz`` back: (columns, meta)."""
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        cols = {k: data[k] for k in data.files if k != "meta"}
    return cols, meta
