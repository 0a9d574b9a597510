"""PNG figures matching the paper's Figs. 6-18, from a run's log columns."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

#: Figure file -> (what it shows, the paper's figure per scenario).
FIGURES = {
    "friction.png": ("estimated and actual friction coefficient", {"trapezoid": 6, "sine-friction": 12}),
    "equilibrium.png": (
        "equilibrium variable U and its target U_ref",
        {"trapezoid": 7, "sine-friction": 13, "stand-recovery": 16},
    ),
    "criterion.png": ("postural stability criterion E", {"trapezoid": 8}),
    "torso_coefficient.png": ("torso recovery coefficient", {"trapezoid": 9}),
    "torso.png": ("torso angle", {"trapezoid": 10, "sine-friction": 14, "stand-recovery": 17}),
    "fy.png": ("vertical contact force and its limits", {"trapezoid": 11}),
    "fx.png": ("horizontal contact force and the friction limit", {"stand-recovery": 18}),
}


def _axes(title: str, ylabel: str):
    fig, ax = plt.subplots(figsize=(7.0, 3.4), dpi=110)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _mark_switches(ax, cols: dict[str, np.ndarray]) -> None:
    t, mode = cols["t_s"], cols["mode"]
    last = -np.inf
    span = (t[-1] - t[0]) if len(t) > 1 else 1.0
    for k in np.flatnonzero(cols["switched"].astype(bool)):
        ax.axvline(t[k], color="0.6", lw=0.8, ls=":")
        if t[k] - last > 0.03 * span:  # label switches that are apart, not each of a burst
            ax.text(t[k], ax.get_ylim()[1], f" {mode[k]}", fontsize=7, color="0.4", va="top", rotation=90)
            last = t[k]


def _save(fig, ax, cols, path: Path) -> Path:
    _mark_switches(ax, cols)
    ax.legend(fontsize=8, loc="best")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def write_figures(cols: dict[str, np.ndarray], folder: Path, title: str) -> list[Path]:
    """Write the seven figures into ``folder``; return their paths."""
    folder.mkdir(parents=True, exist_ok=True)
    t = cols["t_s"]
    out = []

    fig, ax = _axes(f"{title}: friction coefficient", "mu")
    ax.plot(t, cols["mu_est"], label="estimated mu* (Eq. 15)")
    ax.plot(t, cols["mu_true"], "--", label="actual mu under the foot")
    angle = np.radians(cols["ground_angle_deg"])
    if np.any(angle != 0.0):
        slope_equiv = np.tan(np.arctan(cols["mu_true"]) + angle)
        ax.plot(t, slope_equiv, ":", label="tan(atan mu + slope), Eq. 14")
    out.append(_save(fig, ax, cols, folder / "friction.png"))

    fig, ax = _axes(f"{title}: equilibrium variable", "U [m]")
    ax.plot(t, cols["U_m"], label="U")
    ax.plot(t, cols["U_ref_m"], "--", label="U_ref (Eq. 27)")
    out.append(_save(fig, ax, cols, folder / "equilibrium.png"))

    fig, ax = _axes(f"{title}: postural stability criterion", "E [kg m^2/s]")
    ax.plot(t, cols["E_kg_m2_s"], label="E")
    out.append(_save(fig, ax, cols, folder / "criterion.png"))

    fig, ax = _axes(f"{title}: torso recovery coefficient", "coefficient")
    ax.plot(t, cols["torso_coefficient"], label="beta_E beta_U (Eqs. 21-22)")
    ax.set_ylim(-0.05, 1.1)
    out.append(_save(fig, ax, cols, folder / "torso_coefficient.png"))

    fig, ax = _axes(f"{title}: torso angle (counter-clockwise positive)", "torso [deg]")
    ax.plot(t, cols["torso_deg"], label="torso")
    out.append(_save(fig, ax, cols, folder / "torso.png"))

    fig, ax = _axes(f"{title}: vertical contact force", "F_y [N]")
    ax.plot(t, cols["fy_N"], label="measured F_y")
    ax.plot(t, cols["fy_min_N"], "k--", lw=0.8, label="alpha_min m g")
    ax.plot(t, cols["fy_max_N"], "k-.", lw=0.8, label="alpha_max m g")
    out.append(_save(fig, ax, cols, folder / "fy.png"))

    fig, ax = _axes(f"{title}: horizontal contact force", "F_x [N]")
    ax.plot(t, cols["fx_N"], label="measured F_x")
    pred = cols["fx_pred_N"]
    if np.any(np.isfinite(pred)):
        ax.plot(t, pred, "--", lw=0.8, label="expected F_x (QP)")
    ax.plot(t, cols["fx_limit_N"], "k:", lw=0.8, label="+- mu F_y")
    ax.plot(t, -cols["fx_limit_N"], "k:", lw=0.8)
    out.append(_save(fig, ax, cols, folder / "fx.png"))
    return out


def paper_figure(name: str, scenario: str) -> int | None:
    """The paper's figure number that ``name`` reproduces for ``scenario``, or None."""
    return FIGURES[name][1].get(scenario)
