"""The numbers the paper reports, computed from a run's log (``metrics.json``).

Definitions (each a choice where the paper is not explicit, documented in
docs/experiments.md):

* ``stop_time_s``: the first time the foot's speed falls below the switch's
  ``stop_speed`` and stays below it until the switch to standing;
  ``mode_switch_time_s``: the first switch to standing (the foot has then
  been still for ``stop_time``);
* ``fy_min_N``, ``fy_max_N``: over the ticks with the foot on the ground
  (``airborne_s`` counts the others), impacts included; ``fy_p1_N`` and
  ``fy_p99_N`` are the 1st and 99th percentiles over the same ticks, and
  ``fy_outside_limits_ticks`` counts contact ticks beyond alpha m g +- 1 N;
* ``slope_change_times_s``: when the foot's x passes each kink of the terrain;
* ``mu_est_uphill``, ``mu_est_downhill``: median of mu* over the middle half
  (in time) of the foot's passage over each slope;
* ``u_recovery_times_s`` (Section 4.1): for each slope change, the time
  "from mutation to a reduction in the tracking error to less than
  rho_U - Delta rho_U" (Table 2: 0.02 m, the error that fully activates the
  equilibrium buffer, Eq. 22): from the first tick after the change at which
  |U - U_ref| reaches that bound (U jumps with mu*, after the foot's flight
  over a convex kink) to the first tick it is below it again; 0 if it never
  reached it; ``u_mutation_times_s`` are those first ticks;
* ``max_abs_E``: the largest |E| while sliding (Fig. 8's "in the sliding
  process"); ``max_abs_E_run`` over the whole run, the stop included;
* ``max_u_error_m`` and ``t_max_u_error_s``: the largest |U - U_ref| (for
  sliding scenarios while sliding, after the first 0.1 s; for standing the
  largest positive U - U_ref, as Section 4.3 reports);
  ``t_u_within_1mm_s``: from when |U - U_ref| stays below 1 mm; for
  standing also ``max_positive_u_m`` (at ``t_max_positive_u_s``) and
  ``t_abs_u_within_1mm_s``, the same for U itself (its equilibrium is 0), and
  ``t_abs_u_first_within_1mm_s``, the first time after that peak that abs(U) < 1 mm;
* ``max_abs_torso_sliding_deg`` and ``max_abs_torso_after_slide_deg`` (sliding
  scenarios): the largest abs(torso) while the mode is sliding, and after it;
* ``mu_est_rmse``: RMS of mu* - mu(s) under the foot while sliding;
* ``t_torso_upright_s``: from when |torso| stays below 1 degree;
* ``friction_cone_violations``: ticks with |F_x| > mu F_y (+1e-6 N);
  ``foot_slip_m``: the largest horizontal travel of the contact point.

Two keys are text, not measurements: ``tick_backend``, where the
controller's tick ran (``"c"`` or ``"python"``), and ``loop``, which loop ran
the ticks (``"c"``, the engine's in compiled code, or ``"python"``, the
runner's; :class:`~biped_slide.sim.runner.RunLog`).  They say how a run was
made, not what it measured: :data:`TEXT_KEYS`.
"""

from __future__ import annotations

import math

import numpy as np

from biped_slide.config import ControllerConfig
from biped_slide.scenario import Scenario
from biped_slide.sim.runner import RunLog
from biped_slide.sim.terrain import Terrain

#: The keys of :func:`compute_metrics` that say how the run was made (text), not what it measured.
TEXT_KEYS = ("tick_backend", "loop")


def _first_from(mask: np.ndarray, t: np.ndarray) -> float | None:
    """First time from which ``mask`` holds to the end, or None."""
    if len(mask) == 0 or not mask[-1]:
        return None
    bad = np.flatnonzero(~mask)
    return float(t[0] if len(bad) == 0 else t[bad[-1] + 1])


def _f(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def compute_metrics(log: RunLog, scenario: Scenario, cols: dict[str, np.ndarray]) -> dict:
    """metrics.json for one run (see the module docstring for definitions).

    Parameters
    ----------
    log : RunLog
        The run (its engine, tick backend, loop, fall reason, wall time and records).
    scenario : Scenario
        The scenario it ran.
    cols : dict
        Its :func:`~biped_slide.analysis.log.log_columns`.
    """
    t = cols["t_s"]
    mode = cols["mode"]
    s = scenario
    config = s.controller_config()
    switch = config.switch
    duration = float(len(t) * s["scenario.dt"])
    contact = cols["in_contact"] & (t > 0.0)
    stand = np.flatnonzero(mode == "standing")
    first_stand = int(stand[0]) if len(stand) and s["scenario.initial_mode"] == "sliding" else None
    stop_time = switch_time = None
    if first_stand is not None:
        switch_time = float(t[first_stand])
        fast = np.flatnonzero(np.abs(cols["foot_speed_m_s"][: first_stand + 1]) >= switch.stop_speed)
        stop_time = float(t[fast[-1] + 1]) if len(fast) else float(t[0])
    fy = cols["fy_N"][contact]
    theta = cols["torso_deg"]
    err = cols["U_m"] - cols["U_ref_m"]
    metrics: dict = {
        "scenario": s.name,
        "engine": log.engine,
        "tick_backend": log.tick_backend,
        "loop": log.loop,
        "duration_s": duration,
        "fell": log.fall_reason is not None,
        "fall_reason": log.fall_reason,
        "stop_time_s": stop_time,
        "mode_switch_time_s": switch_time,
        "mode_switches": [
            {"t_s": float(t[k]), "to": str(mode[k])} for k in np.flatnonzero(cols["switched"].astype(bool))
        ],
        "max_abs_torso_deg": float(np.max(np.abs(theta))),
        "final_torso_deg": float(theta[-1]),
        "fy_min_N": _f(float(np.min(fy))) if len(fy) else None,
        "fy_max_N": _f(float(np.max(fy))) if len(fy) else None,
        "fy_p1_N": float(np.percentile(fy, 1.0)) if len(fy) else None,
        "fy_p99_N": float(np.percentile(fy, 99.0)) if len(fy) else None,
        "fy_outside_limits_ticks": int(
            np.sum(contact & ((cols["fy_N"] < cols["fy_min_N"] - 1.0) | (cols["fy_N"] > cols["fy_max_N"] + 1.0)))
        ),
        "fy_limits_N": [float(np.min(cols["fy_min_N"])), float(np.max(cols["fy_max_N"]))],
        "flight_ticks": int(np.sum(cols["flight"].astype(bool))),
        "airborne_s": float(np.sum(~cols["in_contact"][1:]) * s["scenario.dt"]),
        "qp_failures": int(np.sum(~cols["qp_ok"].astype(bool))),
        "qp_proxsuite_iterations_max": int(max((r.qp_iterations for r in log.records), default=0)),
        "realtime_factor": duration / log.wall_time_s if log.wall_time_s > 0 else None,
        "wall_time_s": log.wall_time_s,
    }
    sliding = mode == "sliding"
    if s["terrain.kind"] == "trapezoid":
        metrics.update(_trapezoid(s.terrain(), config, cols, err))
    if s["scenario.initial_mode"] == "sliding":
        late = sliding & (t > 0.1)
        k = int(np.argmax(np.abs(err) * late)) if np.any(late) else 0
        metrics["max_u_error_m"] = float(abs(err[k])) if np.any(late) else None
        metrics["t_max_u_error_s"] = float(t[k]) if np.any(late) else None
        # Sec. 4.2 bounds the torso "throughout the sliding process"; the stop and
        # the standing recovery after it are biped_slide's own (docs/controller.md).
        metrics["max_abs_torso_sliding_deg"] = float(np.max(np.abs(theta[sliding]))) if np.any(sliding) else None
        metrics["max_abs_torso_after_slide_deg"] = float(np.max(np.abs(theta[~sliding]))) if np.any(~sliding) else None
        valid = sliding & contact
        d = cols["mu_est"][valid] - cols["mu_true"][valid]
        metrics["mu_est_rmse"] = float(np.sqrt(np.mean(d**2))) if len(d) else None
    else:
        k = int(np.argmax(err))
        metrics["max_u_error_m"] = float(err[k])
        metrics["t_max_u_error_s"] = float(t[k])
        j = int(np.argmax(cols["U_m"]))
        metrics["max_positive_u_m"] = float(cols["U_m"][j])
        metrics["t_max_positive_u_s"] = float(t[j])
        metrics["t_abs_u_within_1mm_s"] = _first_from(np.abs(cols["U_m"]) < 1e-3, t)
        # Fig. 16's "converges to within 0.001 m at t = 0.66 s": the first time after the
        # positive peak (a later dip of ~1 mm while the torso settles would move the above to seconds later).
        back = np.flatnonzero((np.abs(cols["U_m"]) < 1e-3) & (t > t[j]))
        metrics["t_abs_u_first_within_1mm_s"] = float(t[back[0]]) if len(back) else None
        metrics["t_max_torso_s"] = float(t[int(np.argmax(np.abs(theta)))])
        metrics["t_torso_upright_s"] = _first_from(np.abs(theta) < 1.0, t)
        metrics["max_abs_fx_N"] = float(np.max(np.abs(cols["fx_N"])))
        metrics["friction_cone_violations"] = int(np.sum(np.abs(cols["fx_N"]) > cols["fx_limit_N"] + 1e-6))
        foot = cols["foot_x_m"]
        metrics["foot_slip_m"] = float(np.max(np.abs(foot - foot[0])))
    metrics["t_u_within_1mm_s"] = _first_from(np.abs(err) < 1e-3, t)
    E = np.abs(cols["E_kg_m2_s"])
    metrics["max_abs_E"] = float(np.nanmax(E[sliding])) if np.any(sliding) else float(np.nanmax(E))
    metrics["max_abs_E_run"] = float(np.nanmax(E))
    return metrics


def _trapezoid(terrain: Terrain, config: ControllerConfig, cols: dict[str, np.ndarray], err: np.ndarray) -> dict:
    t, x = cols["t_s"], cols["foot_x_m"]
    kinks = terrain.kinks_x
    times: list[float | None] = []
    for xk in kinks:
        past = np.flatnonzero(x >= xk)
        times.append(float(t[past[0]]) if len(past) else None)
    p = config.sliding.torso
    bound = p.rho_U - p.delta_rho_U
    recoveries: list[float | None] = []
    mutations: list[float | None] = []
    for tc in times:
        if tc is None:
            recoveries.append(None)
            mutations.append(None)
            continue
        after = np.flatnonzero(t >= tc)
        big = np.abs(err[after]) >= bound
        if not np.any(big):
            recoveries.append(0.0)
            mutations.append(None)
            continue
        mutations.append(float(t[after[int(np.argmax(big))]]))
        first_big = int(np.argmax(big))  # the mutation: U jumps with mu* (after any flight over the kink)
        small = np.flatnonzero(~big[first_big:])
        recoveries.append(float(t[after[first_big + small[0]]] - t[after[first_big]]) if len(small) else None)

    def slope_median(i: int) -> float | None:
        if i + 1 >= len(times) or times[i] is None or times[i + 1] is None:
            return None
        a, b = times[i], times[i + 1]
        sel = (t >= a + (b - a) / 4) & (t <= b - (b - a) / 4)
        return float(np.median(cols["mu_est"][sel])) if np.any(sel) else None

    return {
        "slope_change_times_s": times,
        "mu_est_uphill": slope_median(0),
        "mu_est_downhill": slope_median(2),
        "u_recovery_times_s": recoveries,
        "u_mutation_times_s": mutations,
        "u_recovery_bound_m": bound,
    }
