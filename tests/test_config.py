"""Parameter files: the paper's Tables 2 and 3 as shipped, and validation that names the bad key."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from biped_slide.config import ConfigError, default_path, load_config, read_departures


def test_shipped_values_are_tables_2_and_3() -> None:
    cfg = load_config(departures=False)
    sl, st = cfg.sliding, cfg.standing
    assert sl.epsilon == 0.025 and st.epsilon == 0.01
    assert (sl.torso.rho_E, sl.torso.delta_rho_E, sl.torso.rho_U, sl.torso.delta_rho_U) == (0.5, 0.25, 0.04, 0.02)
    assert sl.torso.delta_theta == pytest.approx(10 * math.pi / 180, abs=1e-15)
    assert sl.torso.delta_thetadot == pytest.approx(500 * math.pi / 180, abs=1e-14)
    assert (sl.torso.beta_theta, sl.torso.beta_thetadot) == (0.0125, 0.0156)
    assert st.torso.delta_thetadot == pytest.approx(1000 * math.pi / 180, abs=1e-13)
    assert (st.torso.beta_theta, st.torso.beta_thetadot) == (0.002, 0.003)
    pd = sl.pd_U
    assert (pd.kp1, pd.delta_x, pd.kd1, pd.kc, pd.kp2, pd.delta_xdot) == (2.5, 0.02, 3.0, 0.5, 50.0, 1.0)
    pd = st.pd_U
    assert (pd.kp1, pd.delta_x, pd.kd1, pd.kc, pd.kp2, pd.delta_xdot) == (1.0, 0.02, 1.5, 1.5, 9.8, 0.2)
    for knee in (sl.pd_posture, st.pd_posture):  # K_q2 of Tables 2-3, for every posture joint
        assert knee.kp1 == pytest.approx(math.pi) and knee.kd1 == pytest.approx(1.5 * math.pi)
        assert knee.kp2 == pytest.approx(20 * math.pi) and knee.delta_xdot == pytest.approx(200 * math.pi / 180)
    assert (sl.qp.rho_U, sl.qp.rho_q, st.qp.rho_U, st.qp.rho_q) == (1000.0, 1.0, 1.0, 1.0)
    assert (sl.qp.alpha_min, sl.qp.alpha_max) == (0.5, 2.5) == (st.qp.alpha_min, st.qp.alpha_max)


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        ({"sliding.epsilon": -1.0}, r"sliding.epsilon must be > 0, got -1.0"),
        ({"sliding.qp.alpha_min": 3.0}, r"alpha_min \(3.0\) must be < alpha_max \(2.5\)"),
        ({"standing.torso.delta_rho_U": 0.5}, r"standing.torso.delta_rho_U \(0.5\) must not exceed"),
        ({"sliding.pd_U.kp1": "fast"}, r"sliding.pd_U.kp1 must be a number, got 'fast'"),
        ({"sliding.pd_U.delta_x": math.nan}, r"sliding.pd_U.delta_x must be finite"),
        ({"controller.limits.tau_scale": -1.0}, r"controller.limits.tau_scale must be > 0, got -1.0"),
        ({"controller.limits.tau_scale": [5.0]}, r"tau_scale must be a number"),
        ({"controller.switch.slip_speed": 0.01}, r"slip_speed \(0.01\) must exceed stop_speed"),
        ({"controller.stopping.exit_duration": 0.3}, r"exit_duration \(0.3\) must exceed duration \(0.3\)"),
        ({"controller.stopping.enabled": 1}, r"controller.stopping.enabled must be true or false, got 1"),
        ({"sliding.torso.rho_X": 1.0}, r"unknown parameter 'sliding.torso.rho_X'"),
        ({"sliding.torso": 1.0}, r"parameter 'sliding.torso' is a table"),
        ({"sliding.equation": ""}, r"sliding.equation must name an equation"),
        ({"sliding.constraints": [{"class": "nocolon"}]}, r"sliding.constraints\[0\].class must be a reference"),
        ({"sliding.constraints": [{"class": "m:C", "weight": 1}]}, r"unknown key\(s\) \['weight'\] in sliding.const"),
        ({"standing.parameters.omega": "x"}, r"standing.parameters.omega must be a number"),
    ],
)
def test_bad_values_name_the_key(overrides: dict, pattern: str) -> None:
    with pytest.raises(ConfigError, match=pattern):
        load_config(overrides=overrides)


def test_bad_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="parameter file not found"):
        load_config(sliding=tmp_path / "none.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("epsilon = [")
    with pytest.raises(ConfigError, match="malformed TOML"):
        load_config(standing=bad)
    text = default_path("sliding").read_text().replace("rho_q = 1.0", "rho_q = 1.0\nextra = 2.0")
    extra = tmp_path / "extra.toml"
    extra.write_text(text)
    with pytest.raises(ConfigError, match=r"unknown key\(s\) \['extra'\] in sliding.qp"):
        load_config(sliding=extra)
    missing = tmp_path / "missing.toml"
    missing.write_text(default_path("sliding").read_text().replace("rho_q = 1.0", ""))
    with pytest.raises(ConfigError, match=r"missing key\(s\) \['rho_q'\] in sliding.qp"):
        load_config(sliding=missing)


def test_departures_are_named_and_applied_over_the_tables_only(tmp_path: Path) -> None:
    named = read_departures()
    assert named and all(k.split(".")[0] in ("sliding", "standing", "controller") for k in named)
    paper, default = load_config(departures=False), load_config()

    def get(config, key):
        node = config
        for part in key.removeprefix("controller.").split("."):
            node = getattr(node, part)
        return node

    for key, value in named.items():  # each departure is in force by default, and differs from the tables
        if key.endswith(".constraints"):
            assert [c.reference for c in get(default, key)] == [c["class"] for c in value]
            assert get(paper, key) == ()
        else:
            assert get(default, key) == value and get(paper, key) != value
    own = tmp_path / "standing.toml"
    own.write_text(default_path("standing").read_text())
    assert load_config(standing=own).standing == paper.standing  # a user's own table file is taken as written
    assert load_config(overrides={"standing.torso.beta_theta": 0.003}).standing.torso.beta_theta == 0.003
    assert load_config(overrides={"controller.departures": False}) == paper  # the switch as a key (--set)
    with pytest.raises(ConfigError, match=r"controller\.departures"):
        load_config(overrides={"controller.departures": 1})

    bad = tmp_path / "bad.toml"
    bad.write_text('[departures]\n"knee.kp1" = 1.0\n')
    with pytest.raises(ConfigError, match=r"knee\.kp1"):
        load_config(departures=bad)


def test_a_robots_own_values_and_departures() -> None:
    """A robot's [controller] values replace the tables' under the departures, its [departures] the shipped ones."""
    from biped_slide.description import load_description

    values = {"standing.torso.beta_theta": 0.0014, "sliding.epsilon": 0.03}
    own = {"standing.torso.beta_theta": 0.0028}
    config = load_config(robot_values=values, robot_departures=own)
    assert config.standing.torso.beta_theta == 0.0028  # its departure over its value
    assert config.sliding.epsilon == 0.03
    assert config.standing.torso.integral_rate == 0.0  # the shipped departures are not applied
    assert config.sliding.constraints == ()
    off = load_config(robot_values=values, robot_departures=own, overrides={"controller.departures": False})
    assert off.standing.torso.beta_theta == 0.0014  # its tables' value, as printed at its size
    shipped = load_config(robot_values=values)  # no departures of its own: the shipped ones over its values
    assert shipped.standing.torso.beta_theta == read_departures()["standing.torso.beta_theta"]
    assert (
        load_config(robot_values=values, overrides={"standing.torso.beta_theta": 0.005}).standing.torso.beta_theta
        == 0.005
    )
    child = load_description("child_biped")
    assert child.departures is not None and set(child.departures) == set(read_departures())
    with pytest.raises(ConfigError, match=r"departure 'beta_theta'"):
        load_config(robot_departures={"beta_theta": 0.003})
