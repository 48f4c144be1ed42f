"""Plots of a run in the style of the paper's Figs. 5–7.

Panels, sharing the time axis: tilt angle ψ, tilt rate ψ̇, the impact estimator's predicted touchdown
rate (magnitude) with the ψ̇_lim line, base speed (truth) and commanded speed. The supervisor state is
a shaded band behind every panel, the push interval is hatched. When the controller saw an estimate
(PyBullet backend), ψ and ψ̇ are drawn as truth and estimate.
"""

from __future__ import annotations

import io
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402

from toolbox.control.supervisor import STATES  # noqa: E402

STATE_COLOURS = {"no_tilt": "#ffffff", "tilt": "#ffd8a8", "landing": "#c3e6cb", "fallen": "#f5b7b1"}


def _bands(ax, t: np.ndarray, state: np.ndarray) -> None:
    k0 = 0
    for k in range(1, len(t) + 1):
        if k == len(t) or state[k] != state[k0]:
            name = STATES[int(state[k0])]
            if name != "no_tilt":
                ax.axvspan(t[k0], t[min(k, len(t) - 1)], color=STATE_COLOURS[name], alpha=0.8, lw=0, zorder=0)
            k0 = k


def figure_png(fig, dpi: int = 110) -> bytes:
    """A matplotlib figure as PNG bytes (the figure is closed)."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()


OUTCOME_LABELS = {
    "recovered": "recovered",
    "fell": "FELL",
    "gave_up_standing": "supervisor gave up, robot standing",
    "not_recovered": "not recovered",
}
"""Human-readable outcome of a run (the summary's ``outcome``)."""


def run_outcome(summary: dict) -> str:
    """A run summary's ``outcome`` ('recovered', 'fell', 'gave_up_standing', 'not_recovered'; see
    :mod:`toolbox.experiments.runner`), derived from ``recovered``/``fell`` for summaries without it."""
    if "outcome" in summary:
        return str(summary["outcome"])
    return "recovered" if summary["recovered"] else "fell" if summary["fell"] else "not_recovered"


def plot_run(log: dict[str, np.ndarray], summary: dict[str, Any], scenario) -> bytes:
    """The figure of one run as PNG bytes."""
    t = log["t"]
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True, constrained_layout=True)
    spec = scenario.spec
    observed = not np.allclose(log["observed_psi"], log["psi"])
    psi_lim = summary["psi_dot_impact_limit"]
    ax = axes[0]
    ax.plot(t, log["psi"], "k", label=r"$\psi$ truth" if observed else r"$\psi$")
    if observed:
        ax.plot(t, log["observed_psi"], "C0--", label=r"$\psi$ estimate")
    ax.set_ylabel(r"tilt angle $\psi$ [rad]")
    ax = axes[1]
    ax.plot(t, log["psi_dot"], "k", label=r"$\dot\psi$ truth" if observed else r"$\dot\psi$")
    if observed:
        ax.plot(t, log["observed_psi_dot"], "C0--", label=r"$\dot\psi$ estimate")
    ax.set_ylabel(r"tilt rate $\dot\psi$ [rad/s]")
    ax = axes[2]
    ax.plot(t, -log["impact_rate_estimate"], "C1", label=r"estimated impact rate $|\dot\psi_{td}|$")
    ax.axhline(psi_lim, color="C3", ls=":", label=rf"$\dot\psi_{{lim}}$ = {psi_lim:g} rad/s")
    ax.set_ylabel("impact rate [rad/s]")
    ax = axes[3]
    ax.plot(t, np.linalg.norm(log["b"][:, :, 1], axis=1), "k", label="base speed")
    ax.plot(t, np.linalg.norm(log["command_base_velocity"], axis=1), "C2--", label="commanded")
    ax.set_ylabel("base speed [m/s]")
    ax.set_xlabel("time [s]")
    for ax in axes:
        _bands(ax, t, log["state"])
        for p in spec.pushes:
            ax.axvspan(p.start, p.start + p.duration, facecolor="none", edgecolor="0.4", hatch="//", lw=0)
        ax.grid(alpha=0.3)
    handles = [Patch(color=STATE_COLOURS[s], label=s) for s in ("tilt", "landing", "fallen")]
    handles.append(Patch(facecolor="none", edgecolor="0.4", hatch="//", label="push"))
    for ax in axes:
        h, lab = ax.get_legend_handles_labels()
        ax.legend(
            h + (handles if ax is axes[0] else []),
            lab + ([x.get_label() for x in handles] if ax is axes[0] else []),
            loc="upper right",
            fontsize=7,
        )
    outcome = OUTCOME_LABELS[run_outcome(summary)]
    fig.suptitle(
        f"{spec.name} ({summary['backend']}): {outcome}, " + rf"$\psi_{{max}}$ = {summary['psi_max']:.3f} rad"
    )
    return figure_png(fig, dpi=110)
