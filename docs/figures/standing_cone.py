"""The figure standing-cone.png of docs/controller.md: the standing cone after a slide, Table 3's and slid_mu's.

Two PyBullet runs of ``biped-slide sweep envelope-held`` (its samples 416 and 255) that Table 3's cone loses.
Run from the repository: ``python docs/figures/standing_cone.py`` (about ten seconds).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from biped_slide.scenario import run_scenario
from biped_slide.sweep import expand, load_spec, task_scenario

SAMPLES = [
    (416, "flat, mu 0.080 with a sine of 0.069, 2.92 m/s"),
    (255, "a 3.6-degree valley, mu 0.214, 4.39 m/s"),
]


def main() -> None:
    spec = load_spec("envelope-held")
    tasks = {t.sample: t for t in expand(spec) if t.engine == "pybullet"}
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex="col")
    for col, (sample, title) in enumerate(SAMPLES):
        task = tasks[sample]
        for slid_mu, style, color, label in ((0.0, "--", "C3", "Table 3's cone, 0.9 x 0.15"),
                                             (0.25, "-", "C0", "after a slide 0.9 x 0.25 (shipped)")):  # fmt: skip
            scenario, _ = task_scenario(task, {"controller.friction.slid_mu": slid_mu})
            run = run_scenario(scenario, task.engine)
            records = run.log.records
            t = np.array([r.t for r in records])
            torso = np.degrees(run.log.theta)[: len(t)]
            axes[0, col].plot(t, torso, style, color=color, label=label)
            if run.log.fall_reason:
                axes[0, col].plot(t[-1], torso[-1], "x", color=color, ms=9)
            foot = np.array([run.model.contact_point(q)[0] for q in run.log.q[: len(t)]])
            standing = np.array([r.mode == "standing" for r in records])
            first = int(np.argmax(standing)) if standing.any() else len(t) - 1
            axes[1, col].plot(t[first:], 1e3 * (foot[first:] - foot[first]), style, color=color, label=label)
        axes[0, col].set_title(title, fontsize=10)
        axes[0, col].set_ylabel("torso [deg]")
        axes[0, col].axhspan(-5.0, 5.0, color="0.9")
        axes[1, col].set_ylabel("foot since it first stood [mm]")
        axes[1, col].set_xlabel("t [s]")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle("Standing after a slide: a cone the foot may slip in (PyBullet)")
    fig.tight_layout()
    fig.savefig(Path(__file__).with_name("standing-cone.png"), dpi=90)


if __name__ == "__main__":
    main()
