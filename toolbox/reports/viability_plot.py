"""Plot of a recoverable region: ψ̇_max(ψ) of the optimal control problem beside the passive limit."""

from __future__ import annotations

import numpy as np

from toolbox.model.robot import Robot
from toolbox.reports.plots import figure_png, plt
from toolbox.viability import ViabilityRegion, passive_limit


def plot_region(region: ViabilityRegion, robot: Robot) -> bytes:
    """PNG bytes: ψ̇_max(ψ) (rad/s over rad) of ``region``, its failed points marked, and the closed-form
    passive limit (no actuation) with and without the touchdown bound, for ``robot`` about the same axis."""
    fig, ax = plt.subplots(figsize=(7, 4.5), constrained_layout=True)
    psi = np.asarray(region.psi, float)
    ok = np.array([r.ok for r in region.results])
    ax.plot(psi[ok], region.psi_dot_max[ok], "k.-", label=f"optimal control ({region.model} model)")
    if not ok.all():
        ax.plot(psi[~ok], region.psi_dot_max[~ok], "rx", label="solve failed")
    fine = np.linspace(psi[0], psi[-1], 200)
    ax.plot(
        fine, [passive_limit(robot, region.axis, p) for p in fine], "C0--", label="passive (no actuation)"
    )
    lim = region.limits.psi_dot_impact_limit
    soft = []
    for p in fine:
        try:
            soft.append(passive_limit(robot, region.axis, p, psi_dot_impact_limit=lim))
        except Exception:  # no passive soft touchdown from there
            soft.append(np.nan)
    ax.plot(fine, soft, "C0:", label=rf"passive, touchdown $|\dot\psi| \leq$ {lim:g} rad/s")
    L = region.limits
    jerk = "free" if L.base_jerk is None else f"{L.base_jerk:g} m/s³"
    ax.set_title(
        f"{region.robot_name}, {region.axis} axis, base {region.base_velocity:g} m/s at start: "
        f"v ≤ {L.base_velocity:g} m/s, a ≤ {L.base_acceleration:g} m/s², jerk {jerk}, "
        f"reach [{L.reach[0]:g}, {L.reach[1]:g}] m",
        fontsize=8,
    )
    ax.set_xlabel(r"initial tilt $\psi$ [rad]")
    ax.set_ylabel(r"largest recoverable $\dot\psi$ [rad/s]")
    ax.axhline(0.0, color="0.6", lw=0.5)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return figure_png(fig)
