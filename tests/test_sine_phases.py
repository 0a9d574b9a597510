"""The stop holds wherever the foot stops on the sine: the sine friction shifted along the ground (both engines).

Its own module, so that the parallel test run gives it a worker of its own.
"""

from __future__ import annotations

import numpy as np
import pytest

from biped_slide.scenario import load_scenario, run_scenario

pytestmark = pytest.mark.slow  # 9 runs of 10 s per engine

ENGINES = ("pybullet", "reference")


@pytest.mark.parametrize("engine", ENGINES)
def test_the_stop_holds_wherever_the_foot_stops_on_the_sine(tmp_path, engine: str) -> None:
    """The sine shifted along the ground: the foot stops on high and on low friction; no phase falls."""
    for phase in np.arange(0.0, 2.0 * np.pi, np.pi / 4).tolist() + [1.96]:
        run = run_scenario(load_scenario("sine-friction", overrides={"friction.phase": phase}), engine)
        mode = run.log.column("mode")
        assert run.log.fall_reason is None, (phase, run.log.fall_reason)
        assert mode[-1] == "standing" and int(np.sum(run.log.column("switched"))) == 2, phase
        assert np.max(np.abs(np.degrees(run.log.theta))) < 60.0, phase
