"""The ground estimate (biped_slide.controller.ground): the slope read from the foot's motion, held within bounds."""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np

from biped_slide.config import load_config
from biped_slide.controller.ground import ground_estimate
from biped_slide.controller.ops import SYMBOLIC


def test_slope_max_holds_the_slope_in_both_backends() -> None:
    """``ground.slope_max`` bounds the slope one tick reads: a foot thrown up a bump at 60 degrees reads at most
    the bound, on floats and in the traced stage the C tick runs; the default (pi/2) bounds nothing."""
    params = load_config().ground
    assert params.slope_max == math.pi / 2
    bounded = dataclasses.replace(params, slope_max=0.2, time_constant=0.0)
    vx, vy = 0.5, 0.5 * math.tan(math.radians(60.0))  # m/s: the foot's velocity, 60 degrees up
    slope, mu = ground_estimate(0.0, math.inf, vx, vy, 0.3, True, bounded, 1e-3)
    assert slope == 0.2 and mu >= 0.0
    free, _ = ground_estimate(0.0, math.inf, vx, vy, 0.3, True, dataclasses.replace(bounded, slope_max=math.pi / 2),
                              1e-3)  # fmt: skip
    assert free == math.atan(vy / vx)
    # the same stage traced (the C tick's law), its bound a parameter read at run time
    s, m, fvx, fvy, mu_star, bound = (ca.SX.sym(n) for n in ("s", "m", "vx", "vy", "mu_star", "bound"))
    traced = dataclasses.replace(bounded, slope_max=bound)
    out = ground_estimate(s, m, fvx, fvy, mu_star, True, traced, 1e-3, o=SYMBOLIC)
    fn = ca.Function("ground", [s, m, fvx, fvy, mu_star, bound], list(out))
    for limit in (0.2, math.pi / 2):
        want = ground_estimate(0.0, math.inf, vx, vy, 0.3, True, dataclasses.replace(bounded, slope_max=limit), 1e-3)
        got = [float(x) for x in fn(0.0, math.inf, vx, vy, 0.3, limit)]
        np.testing.assert_allclose(got, want, rtol=1e-15, atol=0.0)
