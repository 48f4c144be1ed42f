"""Robustness report of a random campaign (``report: robustness``): how often the controller recovers when
the pushes and the plant are drawn at random, with confidence intervals, by factor, and the worst runs.

Rates are given with their 95 % Wilson score interval (:func:`wilson_interval`). Runs are grouped by
variant (``<run>__<variant>``; a campaign without variants is one group) so that the same draws with and
without model mismatch compare side by side. Each sampled factor is binned (numbers: four bins of
equal count, or by value when there are at most six distinct values; vectors such as a push force: by
magnitude and by azimuth; other values: by value). Faults (runs that raised, ``error``) and runs that
sent non-finite commands are counted apart; they never count as recovered.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from toolbox.reports.campaign_report import push_magnitude, run_variant
from toolbox.reports.plots import figure_png

Z_95 = 1.959963984540054  # two-sided 95 % quantile of the standard normal law


def wilson_interval(successes: int, n: int, z: float = Z_95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion (successes of n), default 95 %."""
    if n <= 0:
        return (0.0, 1.0)
    p = successes / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def _factor_values(summaries: list[dict[str, Any]]) -> dict[str, list[tuple[float | str, dict]]]:
    """Per sampled factor (vectors split into magnitude and azimuth), the (value, summary) pairs."""
    out: dict[str, list[tuple[float | str, dict]]] = {}
    for s in summaries:
        for path, value in (s.get("sampled") or {}).items():
            if isinstance(value, list) and value and all(isinstance(v, int | float) for v in value):
                v = np.asarray(value, float)
                out.setdefault(f"{path} magnitude", []).append(
                    (float(np.hypot(*v[:2])) if v.size > 1 else abs(v[0]), s)
                )
                if v.size > 1:
                    out.setdefault(f"{path} azimuth [deg]", []).append(
                        (float(np.degrees(np.arctan2(v[1], v[0]))), s)
                    )
            elif isinstance(value, bool) or not isinstance(value, int | float):
                out.setdefault(path, []).append((str(value), s))
            else:
                out.setdefault(path, []).append((float(value), s))
    return out


def _bins(pairs: list[tuple[float | str, dict]], n_bins: int = 4) -> list[tuple[str, list[dict]]]:
    if all(isinstance(v, str) for v, _ in pairs):
        groups: dict[str, list[dict]] = {}
        for v, s in pairs:
            groups.setdefault(str(v), []).append(s)
        return sorted(groups.items())
    values = np.array([float(v) for v, _ in pairs])
    if np.unique(values).size <= 6:  # few distinct values (an integer factor, a choice): by value
        groups_by_value: dict[float, list[dict]] = {}
        for v, s in pairs:
            groups_by_value.setdefault(float(v), []).append(s)
        return [(f"{v:g}", members) for v, members in sorted(groups_by_value.items())]
    edges = np.unique(np.quantile(values, np.linspace(0, 1, n_bins + 1)))
    if edges.size < 2:
        return [(f"{values[0]:.3g}", [s for _, s in pairs])]
    out = []
    for i in range(edges.size - 1):
        lo, hi = edges[i], edges[i + 1]
        last = i == edges.size - 2
        members = [s for v, s in pairs if lo <= float(v) < hi or (last and float(v) == hi)]
        out.append((f"[{lo:.3g}, {hi:.3g}{']' if last else ')'}", members))
    return out


def _rate(group: list[dict]) -> str:
    n = len(group)
    k = sum(1 for s in group if s.get("recovered"))
    lo, hi = wilson_interval(k, n)
    return f"{k}/{n} = {k / n:.1%} [{lo:.1%}, {hi:.1%}]" if n else "—"


def _short(value: Any) -> Any:
    """A sampled value rounded for a table cell."""
    if isinstance(value, list):
        return [_short(v) for v in value]
    return round(value, 3) if isinstance(value, float) else value


def _replay(source: str, run: str) -> str:
    return f"`toolbox run {source} --only {run}`"


def robustness_report(
    summaries: list[dict[str, Any]], scenario: dict[str, Any], source: str = "FILE", worst: int = 10
) -> tuple[str, dict[str, bytes]]:
    """The Markdown report and its figures (name → PNG) of a random campaign's summaries (faults
    included); ``source`` is the campaign file named in the replay commands of the worst runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups: dict[str, list[dict]] = {}
    for s in summaries:
        groups.setdefault(run_variant(s), []).append(s)
    lines = [
        f"# Robustness of {scenario.get('name', 'the campaign')}",
        "",
        scenario.get("description", ""),
        "",
        "Recovery rate with its 95 % Wilson interval; faults (an exception in the run) and runs with "
        "non-finite commands count as not recovered and are counted apart.",
        "",
        "| variant | runs | recovered | faults | non-finite commands | runs with a fallback | "
        "touchdown |ψ̇_i| median / p95 / max [rad/s] |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, group in groups.items():
        faults = sum(1 for s in group if s.get("error"))
        nonfinite = sum(1 for s in group if s.get("non_finite_commands"))
        fallback = sum(
            1 for s in group if any(k != "none" and c for k, c in (s.get("fallbacks") or {}).items())
        )
        impacts = np.array(
            [
                abs(s["psi_dot_impact"])
                for s in group
                if s.get("recovered") and s.get("psi_dot_impact") is not None
            ]
        )
        touch = (
            f"{np.median(impacts):.2f} / {np.percentile(impacts, 95):.2f} / {impacts.max():.2f}"
            if impacts.size
            else "—"
        )
        lines.append(
            f"| {name} | {len(group)} | {_rate(group)} | {faults} | {nonfinite} | {fallback} | {touch} |"
        )
    for name, group in groups.items():
        ok = [s for s in group if not s.get("error")]
        lines += [
            "",
            f"## Recovery rate by factor ({name})",
            "",
            "| factor | bin | recovered |",
            "| --- | --- | --- |",
        ]
        spread = []
        for factor, pairs in _factor_values(ok).items():
            rates = []
            for label, members in _bins(pairs):
                lines.append(f"| {factor} | {label} | {_rate(members)} |")
                if members:
                    rates.append(sum(1 for s in members if s.get("recovered")) / len(members))
            if rates:
                spread.append((max(rates) - min(rates), factor))
        if spread:
            top = max(spread)
            lines += ["", f"Largest spread of the rate across bins: **{top[1]}** ({top[0]:.0%})."]
            plant = [x for x in spread if x[1].startswith("plant.")]
            if plant and max(plant) != top:
                worst_plant = max(plant)
                lines.append(
                    f"Among the plant's factors (the mismatch): **{worst_plant[1]}** ({worst_plant[0]:.0%})."
                )
    ranked = sorted(
        (s for s in summaries if not s.get("recovered")),
        key=lambda s: (not s.get("error"), -(s.get("psi_max") or 0.0)),
    )[:worst]
    if ranked:
        lines += [
            "",
            "## Worst runs",
            "",
            "| run | outcome | ψ_max [rad] | seed | sampled | replay |",
            "| --- | --- | --- | --- | --- | --- |",
        ]
        for s in ranked:
            sampled = ", ".join(f"{k}={_short(v)}" for k, v in (s.get("sampled") or {}).items())
            outcome = f"error: {s['error']}" if s.get("error") else s.get("outcome", "")
            psi = "—" if s.get("psi_max") is None else f"{s['psi_max']:.3f}"
            replay = _replay(source, s["run"])
            lines.append(f"| {s['run']} | {outcome} | {psi} | {s.get('seed')} | {sampled} | {replay} |")
    figs: dict[str, bytes] = {}
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), constrained_layout=True)
    for name, group in groups.items():
        ok = [s for s in group if not s.get("error")]
        forces = [push_magnitude(s) or 0.0 for s in ok]
        axes[0].scatter(
            forces,
            [min(s.get("psi_max") or 0.0, 0.6) for s in ok],
            s=8,
            label=name,
            c=["C2" if s.get("recovered") else "C3" for s in ok] if len(groups) == 1 else None,
        )
        impacts = [
            abs(s["psi_dot_impact"]) for s in ok if s.get("recovered") and s.get("psi_dot_impact") is not None
        ]
        if impacts:
            axes[1].hist(impacts, bins=20, alpha=0.5, label=name)
    axes[0].set_xlabel("push force [N]")
    axes[0].set_ylabel("max tilt [rad] (clipped at 0.6)")
    axes[0].set_title("runs (green recovered, red not)" if len(groups) == 1 else "runs by variant")
    axes[1].set_xlabel("touchdown |ψ̇_i| of recovered runs [rad/s]")
    axes[1].set_ylabel("runs")
    if len(groups) > 1:
        axes[0].legend()
        axes[1].legend()
    figs["robustness.png"] = figure_png(fig, dpi=110)
    plt.close(fig)
    lines += ["", "![runs](robustness.png)", ""]
    return "\n".join(lines) + "\n", figs
