"""The benchmarks' inputs: controller inputs recorded from closed-loop runs, tick by tick."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from biped_slide.controller import Mode
from biped_slide.scenario import load_scenario, run_scenario


@dataclass
class Recording:
    """Recorded controller inputs of one closed-loop run, tick by tick.

    Attributes
    ----------
    name : str
        Which scenario's log (``trapezoid``, ``stand-recovery``).
    mode : Mode
        The controller's initial mode.
    mu : float
        The initial friction estimate.
    q, v, force, t : list
        Configuration, velocity, measured contact force [F_x, F_y] and time of each tick.
    """

    name: str
    mode: Mode
    mu: float
    q: list[np.ndarray] = field(default_factory=list)
    v: list[np.ndarray] = field(default_factory=list)
    force: list[np.ndarray] = field(default_factory=list)
    t: list[float] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t)

    def states(self) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
        """(q, v, force, t) of each tick."""
        return list(zip(self.q, self.v, self.force, self.t, strict=True))

    def head(self, n: int) -> Recording:
        """The first ``n`` ticks."""
        return Recording(self.name, self.mode, self.mu, self.q[:n], self.v[:n], self.force[:n], self.t[:n])


def recorded_inputs(quick: bool) -> list[Recording]:
    """Recorded (q, v, force, t) sequences on which every benchmark runs.

    The logs of two shipped scenarios run in PyBullet (states and contact
    forces replayed from real runs, so each QP is one the controller meets):

    * ``trapezoid`` (Section 4.1): sliding over the slopes, the flights over
      the convex kinks, stopping, then standing (quick: the first 1.2 s, and
      as ``trapezoid-stop`` the 0.6 s around the stop, replayed from there
      with the logged mu*);
    * ``stand-recovery`` (Section 4.3): Table 3, the friction cone active
      (quick: the first 0.6 s).

    Full runs replay 10 s each.  Both use the shipped controller parameters,
    period and robot, as the replay does.
    """
    out = []
    for name, quick_duration in (("trapezoid", 1.2), ("stand-recovery", 0.6)):
        scenario = load_scenario(name)
        run = run_scenario(scenario, "pybullet")
        mode = Mode(scenario["scenario.initial_mode"])
        mu = run.friction(0.0) if mode is Mode.SLIDING else run.controller.config.friction.mu_0
        log = run.log
        n = round(quick_duration / scenario["scenario.dt"]) if quick else len(log.records)
        t = [float(x) for x in log.t]
        out.append(Recording(name, mode, mu, list(log.q[:n]), list(log.v[:n]), list(log.force[:n]), t[:n]))
        modes = log.column("mode")
        if quick and mode is Mode.SLIDING and np.any(modes == "standing"):
            k = int(np.argmax(modes != "sliding"))  # the stopping phase begins
            a, b = max(k - 300, 0), k + 300
            mu_k = float(log.records[a].mu_est)
            window = (list(log.q[a:b]), list(log.v[a:b]), list(log.force[a:b]), t[a:b])
            out.append(Recording(f"{name}-stop", Mode.SLIDING, mu_k, *window))
    return out
