"""The control law written once (biped_slide.controller.law): its trace is the Python, its layouts one definition.

* Each traced function (CasADi, evaluated in-process) gives what the Python law gives on floats, on random
  states and inputs with special values (NaN and inf forces, a garbage state), at random parameters: the trace is
  the law, not a twin of it.
* Every C struct of the tick is generated from one layout: a compiled program prints each field's offset and the
  struct's size, which must be the layout's.
* A stage replaced through ``controller.stages`` reaches the Python tick and the C tick (and the loops in C).
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from biped_slide.config import load_config
from biped_slide.controller import BalanceController, Mode
from biped_slide.controller.ctick import tick_sources
from biped_slide.controller.law import (
    QPResult,
    RobotConstants,
    TickInputs,
    flight_target_torque,
    initial_state,
    law_parameters,
    robot_constants,
    tick_fallback,
    tick_output,
    tick_targets,
)
from biped_slide.controller.law_codegen import law_structure, stages_of, trace_law
from biped_slide.controller.preview import GroundMap
from biped_slide.equations import resolve_mode_equations
from biped_slide.errors import BipedSlideError
from biped_slide.model import N_BASE, BipedModel
from biped_slide.scenario import load_scenario, run_scenario

TOL = 1e-10


def _robot(model: BipedModel, dt: float = 1e-3) -> RobotConstants:
    return robot_constants(model, dt)


def _close(want: np.ndarray, got: np.ndarray, what: str) -> None:
    want, got = np.asarray(want, float), np.asarray(got, float)
    same_nan = np.isnan(want) == np.isnan(got)
    assert same_nan.all(), (what, np.flatnonzero(~same_nan))
    finite = np.isfinite(want)
    assert (want[~finite & ~np.isnan(want)] == got[~finite & ~np.isnan(want)]).all(), what
    err = np.abs(want[finite] - got[finite]) / np.maximum(1.0, np.abs(want[finite]))
    assert err.size == 0 or err.max() <= TOL, (what, float(err.max()))


def _equation_float(model, equations, P, q, v):
    """The law's equation call on floats, through CasADi in-process (the oracle's own evaluation)."""

    def call(mode, mu):
        role = "sliding" if int(mode) == 0 else "standing"
        eq = equations.role(role)
        params = dict(P.equation_parameters[role])
        if eq.friction_parameter:
            params[eq.friction_parameter] = mu
        terms = eq.evaluate(np.asarray(q[N_BASE:]), np.asarray(v[N_BASE:]), **params)
        return terms.E, terms.U, terms.J_U

    return call


def _random_state(rng, P, structure, layouts):
    """A state of the law with every field drawn: flags 0/1, the mode, the estimates, the timers."""
    S = initial_state(P, structure, float(rng.integers(0, 3)), float(rng.uniform(-0.4, 0.6)))
    values = layouts.state.values(dataclasses.replace(
        S, mu_valid=0.0, slow=0.0, U_prev_set=0.0, contact_seen=0.0, takeoff_set=0.0))  # fmt: skip
    for f in layouts.state.fields:
        flag = f.path[-1] in ("mu_valid", "slow", "turned", "ahead", "crossing", "has_prev", "U_prev_set",
                              "contact_seen", "takeoff_set")  # fmt: skip
        if f.path == ("mode",):
            values[f.offset] = float(rng.integers(0, 3))
        elif flag:
            values[f.offset] = float(rng.random() < 0.5)
        elif f.path[-1] == "direction":
            values[f.offset] = float(rng.choice([-1.0, 0.0, 1.0]))
        elif f.path == ("ground_mu",):
            values[f.offset] = math.inf if rng.random() < 0.3 else float(rng.uniform(0.0, 0.5))
        elif f.path == ("u_error_prev",):
            values[f.offset] = math.inf if rng.random() < 0.2 else float(rng.normal(0.0, 0.05))
        else:
            values[f.offset : f.offset + f.size] = rng.normal(0.0, 0.3, f.size)
    return values


def _float_state(values, P, structure, layouts):
    """The float TickState of a layout vector (flags as bools, the mode as its code)."""
    k = 0

    def take(n):
        nonlocal k
        out = [float(x) for x in values[k : k + n]]
        k += n
        return out

    from biped_slide.controller.law_codegen import _rebuild

    template = dataclasses.replace(initial_state(P, structure), mu_valid=0.0, slow=0.0, U_prev_set=0.0,
                                   contact_seen=0.0, takeoff_set=0.0)  # fmt: skip
    S = _rebuild(template, take)

    def flags(obj):
        out = {}
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                out[f.name] = flags(value)
            elif f.name in ("mu_valid", "slow", "turned", "ahead", "crossing", "has_prev", "U_prev_set",
                            "contact_seen", "takeoff_set"):  # fmt: skip
                out[f.name] = value != 0.0
            elif f.name in ("tau_last", "force_last"):
                out[f.name] = tuple(value)
        return dataclasses.replace(obj, **out)

    return flags(S)


@pytest.mark.parametrize("robot", ["point_foot_biped", "biped_with_arm"])
def test_the_traced_law_is_the_python_law(robot: str) -> None:
    """tick_targets, the landing law, tick_output and tick_fallback: CasADi's evaluation of the trace against the
    Python law on floats, 300 random ticks with special inputs, at the shipped parameters and at drawn ones."""
    from biped_slide.description import load_description

    model = BipedModel.from_description(load_description(robot))
    config = load_config()
    equations = resolve_mode_equations(config, model)
    law = trace_law(model, config, equations)
    lay, structure = law.layouts, law.structure
    rng = np.random.default_rng(29)
    kinks = [(0.5, 0.0, 0.17), (1.5, 0.17, 0.0), (2.5, 0.0, -0.1)]
    gmap = GroundMap.of(kinks)
    slots = [0.0] * (len(lay.ground_map.template.x) - len(kinks))
    gmap_c = lay.ground_map.values(GroundMap(float(len(kinks)), [*gmap.x, *slots], [*gmap.before, *slots],
                                             [*gmap.after, *slots]))  # the C tick's map: its slots, n in use
    n_checked = {"blend": 0, "capture": 0, "flight": 0}
    for k, (q, v) in enumerate(_states(model.nq, 300, k_seed(robot))):
        cfg = config
        if k % 3 == 1:  # drawn parameters: the trace reads them all at run time
            cfg = dataclasses.replace(
                config,
                sliding=dataclasses.replace(config.sliding, epsilon=float(rng.uniform(0.01, 0.05))),
                ground=dataclasses.replace(config.ground, preview_duration=float(rng.choice([0.0, 0.2]))),
                stopping=dataclasses.replace(config.stopping, reversal_duration=float(rng.uniform(0.2, 1.0)),
                                             capture=bool(rng.random() < 0.7)),
                flight=dataclasses.replace(config.flight, landing=bool(rng.random() < 0.8)),
            )  # fmt: skip
        P = law_parameters(cfg, _robot(model))
        par = lay.params.values(P)
        st = _random_state(rng, P, structure, lay)
        S = _float_state(st, P, structure, lay)
        terms = model.terms(q, v)
        force = rng.normal([-0.1 * 260.0, 260.0], [60.0, 200.0])
        if k % 17 == 0:
            force[rng.integers(0, 2)] = rng.choice([math.nan, math.inf])
        t = float(rng.uniform(0.0, 5.0))
        x = TickInputs(t, (float(force[0]), float(force[1])), q, v, terms.p_c, terms.J_pc, terms.com_rel,
                       terms.J_com_rel, float(terms.Lc))  # fmt: skip
        S1, T = tick_targets(P, S, gmap, x, structure, _equation_float(model, equations, P, q, v))
        inputs = np.concatenate([[t], force, q, v, terms.p_c, terms.J_pc[0], terms.J_pc[1], terms.com_rel,
                                 terms.J_com_rel[0], terms.J_com_rel[1], [terms.Lc]])  # fmt: skip
        got_state, got_targets = (np.array(r).ravel() for r in law.functions["targets"](par, gmap_c, st, inputs))
        _close(lay.state.values(S1), got_state, f"state after tick_targets, tick {k}")
        _close(lay.targets.values(T), got_targets, f"targets, tick {k}")
        n_checked["blend"] += T.mu_equation != T.mu_used
        n_checked["capture"] += T.mode == 1.0
        # the landing law (every tick, in or out of flight: its own arithmetic)
        eq = equations.role("sliding" if T.mode == 0 else "standing")
        params = dict(P.equation_parameters["sliding" if T.mode == 0 else "standing"])
        if eq.friction_parameter:
            params[eq.friction_parameter] = T.mu_equation
        et = eq.evaluate(q[N_BASE:], v[N_BASE:], **params)
        flight = {"D": terms.D, "h": terms.Cv + terms.G, "task_row": et.task_row, "task_drift": et.task_drift,
                  "J_y": terms.J_com_rel[1], "drift_y": terms.com_rel_drift[1], "y": float(terms.com_rel[1])}
        want_tau = flight_target_torque(P, S1, T, flight, model.actuation_matrix(), v)
        fl = np.concatenate([terms.D.ravel(order="F"), terms.Cv + terms.G, et.task_row, [et.task_drift],
                             terms.J_com_rel[1], [terms.com_rel_drift[1]], [terms.com_rel[1]], v])  # fmt: skip
        got_tau = np.array(law.functions["landing"](par, got_state, got_targets, fl)).ravel()
        # (a regularised least squares of condition up to 1e8 with three actuators: two solvers' rounding differs)
        scale = max(1.0, float(np.max(np.abs(want_tau))))
        np.testing.assert_allclose(got_tau, want_tau, rtol=0, atol=1e-7 * scale, err_msg=f"landing, tick {k}")
        n_checked["flight"] += bool(np.any(np.asarray(want_tau) != 0.0))
        # the output, with a solved or a failed QP
        ok = rng.random() < 0.8
        qp = QPResult(ok, 1.0, 3.0, tuple(rng.normal(0.0, 200.0, structure.n_act)), 0.01,
                      tuple(rng.normal(0.0, 1.0, structure.n_posture)), -20.0, 250.0)  # fmt: skip
        S2, out = tick_output(P, S1, T, qp, list(want_tau))
        q_c = lay.qp.values(dataclasses.replace(qp, ok=float(ok)))
        got_s2, got_rec = (np.array(r).ravel() for r in law.functions["output"](par, got_state, got_targets, q_c,
                                                                                  np.asarray(want_tau)))  # fmt: skip
        _close(lay.state.values(S2), got_s2, f"state after tick_output, tick {k}")
        _close(lay.record.values(dataclasses.replace(out, qp_ok=float(ok), fallback=float(not ok))), got_rec,
               f"record, tick {k}")  # fmt: skip
        fb = tick_fallback(P, S, t, 3.0)
        got_fb = np.array(law.functions["fallback"](par, st, t, 3.0)).ravel()
        _close(lay.record.values(dataclasses.replace(fb, qp_ok=0.0, fallback=1.0, switched=0.0, flight=0.0,
                                                     force_held=0.0)), got_fb, f"fallback, tick {k}")  # fmt: skip
    assert min(n_checked.values()) > 5, n_checked  # the blends, the stopping phase and the landing law all ran


def _states(nq: int, n: int, seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded random (q, v): base in [-2, 2] m, joints in [-1.5, 1.5] rad, v in [-3, 3]."""
    rng = np.random.default_rng(seed)
    return [(np.concatenate([rng.uniform(-2, 2, N_BASE), rng.uniform(-1.5, 1.5, nq - N_BASE)]),
             rng.uniform(-3, 3, nq)) for _ in range(n)]  # fmt: skip


def k_seed(robot: str) -> int:
    return 7 if robot == "point_foot_biped" else 8


def test_every_struct_is_its_layout(tmp_path: Path, model: BipedModel) -> None:
    """The C structs of bs_tick_layout.h are generated from the layouts (one definition): a compiled program's
    offsetof of every field and sizeof of every struct equal the layout's offsets and sizes."""
    config = load_config()
    sources = tick_sources(model, config)
    layouts = sources.layouts
    for name, data in sources.files.items():
        (tmp_path / name).write_bytes(data)
    lines = ['#include <stddef.h>', '#include <stdio.h>', '#include "bs_tick.h"', "int main(void) {"]
    for layout in vars(layouts).values():
        lines.append(f'    printf("{layout.name} %zu\\n", sizeof({layout.name}));')
        for f in layout.fields:
            lines.append(f'    printf("{layout.name}.{f.name} %zu\\n", offsetof({layout.name}, {f.name}));')
    lines += ["    return 0;", "}"]
    (tmp_path / "offsets.c").write_text("\n".join(lines) + "\n")
    subprocess.run(["cc", "-std=c11", "-Wall", "-Werror", "-o", "offsets", "offsets.c"], cwd=tmp_path, check=True)
    printed = dict(line.rsplit(" ", 1) for line in subprocess.run(
        [str(tmp_path / "offsets")], capture_output=True, text=True, check=True).stdout.splitlines())  # fmt: skip
    for layout in vars(layouts).values():
        assert int(printed[layout.name]) == 8 * layout.size
        for f in layout.fields:
            assert int(printed[f"{layout.name}.{f.name}"]) == 8 * f.offset, (layout.name, f.name)
    # the parameters are the config's fields: a config section's every number is one
    names = {f.name for f in layouts.params.fields}
    for section in ("friction", "switch", "stopping", "ground", "flight", "limits"):
        for field in dataclasses.fields(getattr(config, section)):
            assert f"{section}_{field.name}" in names
    # the extension's record spec is read off the same layout, and the default parameters' file holds no
    # positional initialiser
    assert all(line.strip().startswith((".", "}", "/*", "*", "#", "const")) or not line.strip()
               for line in sources.files["bs_tick_params.c"].decode().splitlines())  # fmt: skip


def zero_offset(theta, thetadot, coefficient, params, integral=0.0, *, o):
    """A researcher's edit of the torso recovery: no equilibrium offset at all (Eq. 25 with Delta U = 0)."""
    del theta, thetadot, coefficient, params, integral, o
    return 0.0


@pytest.mark.parametrize("engine", ["reference", "mujoco", "pybullet"])
def test_an_edited_stage_reaches_every_backend_and_loop(engine: str) -> None:
    """``controller.stages.equilibrium_offset`` replaced by a function of the researcher's (here: no torso
    recovery): the Python tick and the C tick, the latter in the engine's loop in C, both run it and give the
    same torques; the edit changes the run; nothing else is edited."""
    over = {"scenario.duration": 0.3}
    edit = {"controller.stages.equilibrium_offset": "tests.test_law:zero_offset"}
    runs = {}
    for label, extra in (("shipped", {}), ("edited", edit)):
        for backend in ("python", "c"):
            sc = load_scenario("stand-recovery", overrides={**over, **extra, "controller.backend": backend})
            runs[label, backend] = run_scenario(sc, engine=engine)
    assert runs["edited", "c"].tick_backend == "c" and runs["edited", "c"].loop == "c"  # the loop in C
    assert runs["edited", "python"].tick_backend == "python"
    for label in ("shipped", "edited"):
        py, c = (np.array([r.tau for r in runs[label, b].log.records]) for b in ("python", "c"))
        assert np.max(np.abs(py - c)) <= 1e-9, (label, float(np.max(np.abs(py - c))))
    for backend in ("python", "c"):
        shipped = [r.delta_U for r in runs["shipped", backend].log.records]
        edited = [r.delta_U for r in runs["edited", backend].log.records]
        assert max(abs(x) for x in shipped) > 1e-4 and all(x == 0.0 for x in edited), backend
    tau_s = np.array([r.tau for r in runs["shipped", "c"].log.records])
    tau_e = np.array([r.tau for r in runs["edited", "c"].log.records])
    assert np.max(np.abs(tau_s - tau_e)) > 1.0  # the edit changes what the robot does


def test_a_bad_stage_reference_is_named(model: BipedModel) -> None:
    with pytest.raises(BipedSlideError, match=r"controller\.stages\.torso_offset: no such stage"):
        BalanceController(model, load_config(overrides={"controller.stages.torso_offset": "math:sqrt"}))
    with pytest.raises(BipedSlideError, match=r"controller\.stages\.equilibrium_offset"):
        BalanceController(model, load_config(overrides={"controller.stages.equilibrium_offset": "nomodule:f"}))


def test_one_trace_serves_every_parameter_value(model: BipedModel) -> None:
    """Tracing reads no parameter's value: two configs of the same structure share one trace and one library."""
    a = load_config()
    b = load_config(overrides={"sliding.epsilon": 0.04, "controller.friction.mu_0": 0.2})
    eqs = resolve_mode_equations(a, model)
    assert trace_law(model, a, eqs) is trace_law(model, b, eqs)
    sa, sb = tick_sources(model, a, eqs), tick_sources(model, b, eqs)
    differ = sorted(k for k in sa.files if sa.files[k] != sb.files[k])
    assert differ == ["bs_tick_params.c"]
    assert law_structure(model, a, eqs) == law_structure(model, b, eqs)
    assert stages_of(a).key == stages_of(b).key
    assert isinstance(trace_law(model, a, eqs).functions["targets"], ca.Function)
    ctrl = BalanceController(model, b, backend="c")
    assert ctrl.mode is Mode.SLIDING
