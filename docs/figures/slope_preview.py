"""The figure slope-preview.png of docs/controller.md: the ground map's preview off and on, reference engine.

Run from the repository: ``python docs/figures/slope_preview.py`` (about ten seconds).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from biped_slide.scenario import load_scenario, run_scenario

CASES = [
    ("Section 4.1's trapezoid (mu 0.15, 10 degrees)", {}, 6.0),
    (
        "A 2.8-degree rise (mu 0.152, 1.88 m/s)",
        {"friction.mean": 0.152, "release.speed": 1.877, "terrain.slope_deg": 2.797},
        5.5,
    ),
]


def main() -> None:
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex="col")
    for col, (title, case, duration) in enumerate(CASES):
        for preview, style, color in ((0.0, "--", "C3"), (0.1, "-", "C0")):
            overrides = {**case, "scenario.duration": duration, "controller.ground.preview_duration": preview}
            run = run_scenario(load_scenario("trapezoid", overrides=overrides), "reference")
            records = run.log.records
            t = np.array([r.t for r in records])
            torso = np.degrees(run.log.theta)[: len(t)]
            label = "map preview 0.1 s" if preview else "no preview"
            axes[0, col].plot(t, torso, style, color=color, label=label)
            if run.log.fall_reason:
                axes[0, col].plot(t[-1], torso[-1], "x", color=color, ms=9)
            axes[1, col].plot(t, [r.mu_equation for r in records], style, color=color, label=f"mu_equation, {label}")
            if preview:
                axes[1, col].plot(t, [r.mu_est for r in records], ":", color="0.4", lw=1, label="mu* (estimate)")
        axes[0, col].set_title(title, fontsize=10)
        axes[0, col].set_ylabel("torso [deg]")
        axes[1, col].set_ylabel("friction parameter")
        axes[1, col].set_xlabel("t [s]")
        axes[0, col].axhspan(-5.0, 5.0, color="0.9")
        for ax in axes[:, col]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    fig.suptitle("The sliding balance line turned around the concave slope changes of a ground map (reference)")
    fig.tight_layout()
    fig.savefig(Path(__file__).with_name("slope-preview.png"), dpi=90)


if __name__ == "__main__":
    main()
