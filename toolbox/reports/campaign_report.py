"""Campaign reports: a Markdown table and a figure (generic, or side by side with the paper's Fig. 8)."""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from toolbox.reports.plots import figure_png, run_outcome  # noqa: E402

METRICS = (
    ("l_r", "l_r [m]"),
    ("b_dot_max", "ḃ_m [m/s]"),
    ("psi_max", "ψ_m [rad]"),
    ("psi_dot_impact", "ψ̇_i [rad/s]"),
)


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float | int):
        return f"{v:.{digits}f}"
    return str(v)


def _impact(s: dict[str, Any]) -> float | None:
    """|ψ̇| at the impact of a recovered run (a fallen robot's touchdowns are not landings)."""
    v = s.get("psi_dot_impact")
    return None if v is None or s.get("fell") else abs(v)


def push_magnitude(s: dict[str, Any]) -> float | None:
    """|F| of a run's first push, N (None without a push)."""
    f = s.get("push_force") or []
    return float(np.linalg.norm(f[0])) if f else None


def table_report(summaries: list[dict[str, Any]], scenario: dict[str, Any]) -> tuple[str, bytes]:
    """A generic table of outcomes and a scatter of ψ_max against the end-of-push tilt rate."""
    lines = [
        f"# Campaign {scenario.get('name', '')}",
        "",
        scenario.get("description", ""),
        "",
        "| run | force [N] | t_d [s] | ψ̇_d [rad/s] | recovered | l_r [m] | ḃ_m [m/s] | ψ_m [rad] | "
        "ψ̇_i [rad/s] | states |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in summaries:
        states = " → ".join(x["state"] for x in s["states"])
        lines.append(
            f"| {s['run']} | {_fmt(push_magnitude(s), 1)} | {_fmt(s['t_d'])} | {_fmt(s['psi_dot_d'])} | "
            f"{_fmt(s['recovered'])} | {_fmt(s['l_r'])} | {_fmt(s['b_dot_max'])} | {_fmt(s['psi_max'])} | "
            f"{_fmt(_impact(s))} | {states} |"
        )
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for s in summaries:
        ax.scatter(s["psi_dot_d"], min(s["psi_max"], 0.5), c="C2" if s["recovered"] else "C3")
    ax.set_xlabel("tilt rate at the end of the push [rad/s]")
    ax.set_ylabel("max tilt angle [rad] (clipped at 0.5)")
    ax.set_title("green: recovered, red: not recovered")
    return "\n".join(lines) + "\n", _png(fig)


def fig8_report(summaries: list[dict[str, Any]], scenario: dict[str, Any]) -> tuple[str, bytes]:
    """The paper's Fig. 8 table with this toolbox's numbers beside the paper's, and a comparison plot.

    With controller variants (run names ``<row>__<variant>``), the variants side by side on each row
    (force, ψ̇_d, outcome, touchdown rate), a summary per variant, then each variant's table."""
    variants: dict[str, list[dict[str, Any]]] = {}
    for s in summaries:
        variants.setdefault(run_variant(s), []).append(s)
    if len(variants) <= 1:
        return _fig8_single(summaries, scenario)
    return _fig8_variants(variants, scenario)


def _row(s: dict[str, Any]) -> str:
    return s["run"].rsplit("__", 1)[0]


def _calibration_text(s: dict[str, Any]) -> str:
    """How a row's force was found (its calibration's measure and controller)."""
    cal = s.get("calibration") or {}
    if not cal:
        return "not calibrated"
    if cal.get("measure") == "open_loop":
        return "ψ̇_d open loop (controller off)"
    ctrl = cal.get("controller")
    return f"ψ̇_d with `{ctrl}` running" if ctrl else "ψ̇_d with the row's own controller running"


def _within(s: dict[str, Any]) -> bool | None:
    """A recovered run's touchdown within ψ̇_lim + 0.05 rad/s (None: not recovered or no touchdown)."""
    imp, lim = _impact(s), s.get("psi_dot_impact_limit")
    if not s["recovered"] or imp is None or lim is None:
        return None
    return imp <= lim + 0.05


def _fig8_variants(variants: dict[str, list[dict[str, Any]]], scenario: dict[str, Any]) -> tuple[str, bytes]:
    """The Fig. 8 report of several controller variants (see :func:`fig8_report`)."""
    names = list(variants)
    rows: list[str] = []
    by: dict[tuple[str, str], dict[str, Any]] = {}
    for v, runs in variants.items():
        for s in runs:
            by[(_row(s), v)] = s
            if _row(s) not in rows:
                rows.append(_row(s))
    forces = {r: {round(push_magnitude(by[(r, v)]) or 0.0, 6) for v in names if (r, v) in by} for r in rows}
    same = all(len(f) == 1 for f in forces.values())
    how = sorted({_calibration_text(s) for runs in variants.values() for s in runs})
    lines = [
        "# Fig. 8 of the paper: controllers on the same pushes" if same else "# Fig. 8 of the paper",
        "",
        scenario.get("description", ""),
        "",
        f"Forces found by bisection on {', '.join(how)}; "
        + (
            "every variant runs each row with the same force."
            if same
            else "**the variants' forces differ** (each calibrated with its own controller), so the rows "
            "are not the same pushes."
        ),
        "",
        "| variant | rows recovered | touchdowns ≤ ψ̇_lim + 0.05 | largest touchdown rate [rad/s] | "
        "rows lost |",
        "| --- | --- | --- | --- | --- |",
    ]
    for v in names:
        runs = variants[v]
        rec = [s for s in runs if s["recovered"]]
        ok = [s for s in rec if _within(s)]
        imps = [_impact(s) for s in rec if _impact(s) is not None]
        lost = ", ".join(_row(s) for s in runs if not s["recovered"]) or "—"
        lines.append(
            f"| {v} | {len(rec)} / {len(runs)} | {len(ok)} / {len(rec)} | "
            f"{_fmt(max(imps) if imps else None)} | {lost} |"
        )
    head = "| row | t_d [s] | paper ψ̇_d | ψ̇_d open loop | " + " | ".join(
        f"{v}: force [N] | {v}: ψ̇_d | {v}: outcome | {v}: ψ̇_i" for v in names
    )
    lines += ["", "## Per row", "", head + " |", "|" + " --- |" * (4 + 4 * len(names))]
    for r in rows:
        first = next(by[(r, v)] for v in names if (r, v) in by)
        cells = []
        for v in names:
            s = by.get((r, v))
            cells += (
                ["—"] * 4
                if s is None
                else [_fmt(push_magnitude(s), 1), _fmt(s["psi_dot_d"]), run_outcome(s), _fmt(_impact(s))]
            )
        lines.append(
            f"| {r} | {_fmt(first['t_d'])} | {_fmt((first.get('paper') or {}).get('psi_dot_d'))} | "
            f"{_fmt(first.get('psi_dot_d_open_loop'))} | " + " | ".join(cells) + " |"
        )
    for v in names:
        md, _ = _fig8_single(variants[v], scenario)
        table = md.split("\n")[6:]  # the single-variant table and notes, without its title
        lines += ["", f"## Variant `{v}`, beside the paper", ""] + table
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), constrained_layout=True)
    x = np.arange(len(rows))
    width = 0.8 / (len(names) + 1)
    for ax, (key, label) in zip(axes, METRICS, strict=True):
        for i, v in enumerate(names):
            vals = []
            for r in rows:
                s = by.get((r, v))
                val = None if s is None else (_impact(s) if key == "psi_dot_impact" else s[key])
                vals.append(np.nan if val is None else val)
            ax.bar(x - 0.4 + (i + 0.5) * width, vals, width, label=v)
        paper = [(by[(r, names[0])].get("paper") or {}).get(key) if (r, names[0]) in by else None
                 for r in rows]
        ax.bar(
            x - 0.4 + (len(names) + 0.5) * width,
            [np.nan if p is None else p for p in paper],
            width,
            label="paper",
            color="0.6",
        )
        ax.set_xticks(x, rows, rotation=60, fontsize=7)
        ax.set_title(label)
    axes[0].legend(fontsize=7)
    return "\n".join(lines) + "\n", _png(fig)


def _fig8_single(summaries: list[dict[str, Any]], scenario: dict[str, Any]) -> tuple[str, bytes]:
    """The paper's Fig. 8 table of one controller, its numbers beside the paper's, and a plot."""
    lines = [
        "# Fig. 8 of the paper, reproduced",
        "",
        scenario.get("description", ""),
        "",
        "Each row: the push force is found by bisection so that the tilt rate at the end of the push "
        "(ψ̇_d) matches the paper's, with the paper's push duration t_d; then the run is made and its "
        "outcome compared. Numbers are *ours / paper's*. ψ̇_d open loop: the same push with the "
        "controller off (wheels holding their pre-push velocity, upper body held), the same for every "
        "controller.",
        "",
        "| row | t_d [s] | ψ̇_d [rad/s] | ψ̇_d open loop [rad/s] | force [N] | recovered | l_r [m] | "
        "ḃ_m [m/s] | ψ_m [rad] | ψ̇_i [rad/s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    notes = []
    for s in summaries:
        paper = s.get("paper") or {}
        cal = s.get("calibration") or {}
        pair = [
            f"{_fmt(s[k] if k != 'psi_dot_impact' else _impact(s))} / {_fmt(paper.get(k))}"
            for k, _ in METRICS
        ]
        lines.append(
            f"| {s['run']} | {_fmt(s['t_d'])} | {_fmt(s['psi_dot_d'])} / {_fmt(paper.get('psi_dot_d'))} | "
            f"{_fmt(s.get('psi_dot_d_open_loop'))} | {_fmt(push_magnitude(s), 1)} | {_fmt(s['recovered'])} | "
            + " | ".join(pair)
            + " |"
        )
        if cal and not cal.get("converged", True):
            notes.append(
                f"- {s['run']}: the force search did not reach the paper's ψ̇_d "
                f"(closest {cal['achieved']:.3f} rad/s at {cal['force']:.1f} N)."
            )
        lim = s.get("psi_dot_impact_limit")
        imp = _impact(s)
        if s["recovered"] and imp is not None and lim is not None and imp > lim + 0.05:
            notes.append(
                f"- {s['run']}: impact rate {imp:.2f} rad/s exceeds ψ̇_lim + 0.05 = {lim + 0.05:.2f}."
            )
        if not s["recovered"]:
            note = f"- {s['run']}: **not recovered** here, recovered on the paper's robot"
            vlim = s.get("base_velocity_limit")
            if vlim is not None and s["b_dot_max"] >= 0.98 * vlim:
                note += (
                    f"; the base reached its velocity limit ({s['b_dot_max']:.2f} m/s, limit {vlim:.2f} m/s) "
                    f"before the tilt was recovered (paper: {paper.get('b_dot_max', float('nan')):.2f} m/s)"
                )
            notes.append(note + ".")
    lines += [
        "",
        "## Differences from the paper",
        "",
        "This is a different robot model (public URDF masses, primitive shapes, modelled wheels and "
        "actuators, a supervisor whose unpublished thresholds are assumed), so the numbers are not "
        "expected to match; the table states them as they are. ψ̇_d is measured with the controller "
        "running, as in the paper: the harder the controller works during the push, the stronger the "
        "push the force search finds for the same ψ̇_d.",
    ]
    lines += [""] + (notes or ["- Every row recovered, as in the paper."])
    fig, axes = plt.subplots(1, 4, figsize=(14, 3.6), constrained_layout=True)
    rows = np.arange(len(summaries))
    for ax, (key, label) in zip(axes, METRICS, strict=True):
        ours = [(_impact(s) if key == "psi_dot_impact" else s[key]) for s in summaries]
        paper = [(s.get("paper") or {}).get(key) for s in summaries]
        ax.bar(rows - 0.2, [np.nan if v is None else v for v in ours], 0.4, label="toolbox")
        ax.bar(rows + 0.2, [np.nan if v is None else v for v in paper], 0.4, label="paper")
        ax.set_xticks(rows, [s["run"] for s in summaries], rotation=60, fontsize=7)
        ax.set_title(label)
    axes[0].legend(fontsize=8)
    return "\n".join(lines) + "\n", _png(fig)


def _png(fig) -> bytes:
    return figure_png(fig, dpi=110)


def run_variant(s: dict[str, Any]) -> str:
    """The variant of a run's summary (``<run>__<variant>``), 'default' without one."""
    name = s["run"]
    return name.rsplit("__", 1)[1] if "__" in name else "default"


def comparison_report(summaries: list[dict[str, Any]], scenario: dict[str, Any]) -> tuple[str, bytes]:
    """Closed-loop comparison of controller variants over one push grid: a table per controller and
    recovery maps (push force × duration, coloured by outcome)."""
    variants: dict[str, list[dict[str, Any]]] = {}
    for s in summaries:
        variants.setdefault(run_variant(s), []).append(s)
    lines = [
        f"# Closed-loop comparison: {scenario.get('name', '')}",
        "",
        scenario.get("description", ""),
        "",
        "| controller | runs | recovered | largest recovered ψ̇_d [rad/s] | median ψ_m [rad] | "
        "median ψ̇_i [rad/s] | median l_r [m] | step median [ms] | step p90 [ms] | step max [ms] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, runs in variants.items():
        rec = [s for s in runs if s["recovered"]]
        best = max((s["psi_dot_d"] for s in rec), default=None)
        med = {k: (float(np.median([s[k] for s in rec])) if rec else None) for k in ("psi_max", "l_r")}
        imps = [abs(s["psi_dot_impact"]) for s in rec if s["psi_dot_impact"] is not None]
        st = [s["solve_time_s"] for s in runs if s["solve_time_s"]["median"] is not None]
        step = (
            [
                float(np.median([x["median"] for x in st])) * 1e3,
                float(np.median([x["p90"] for x in st])) * 1e3,
                max(x["max"] for x in st) * 1e3,
            ]
            if st
            else [None, None, None]
        )
        lines.append(
            f"| {name} | {len(runs)} | {len(rec)} ({100 * len(rec) / len(runs):.0f} %) | {_fmt(best)} | "
            f"{_fmt(med['psi_max'], 3)} | {_fmt(float(np.median(imps)) if imps else None)} | "
            f"{_fmt(med['l_r'])} | {_fmt(step[0], 3)} | {_fmt(step[1], 3)} | {_fmt(step[2], 3)} |"
        )
    lines += [
        "",
        "## Per run",
        "",
        "| run | controller | force [N] | t_d [s] | ψ̇_d | outcome | ψ_m | ψ̇_i | l_r |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in summaries:
        lines.append(
            f"| {s['run'].rsplit('__', 1)[0]} | {run_variant(s)} | {_fmt(push_magnitude(s), 1)} | "
            f"{_fmt(s['t_d'])} | "
            f"{_fmt(s['psi_dot_d'])} | {run_outcome(s)} | {_fmt(s['psi_max'], 3)} | "
            f"{_fmt(_impact(s))} | {_fmt(s['l_r'])} |"
        )
    fig, axes = plt.subplots(
        1, len(variants), figsize=(4.2 * len(variants), 3.8), squeeze=False, constrained_layout=True
    )
    for ax, (name, runs) in zip(axes[0], variants.items(), strict=True):
        for s in runs:
            colour = {"recovered": "C2", "fell": "C3", "gave_up_standing": "C0"}.get(run_outcome(s), "C1")
            ax.scatter(push_magnitude(s), s["t_d"], c=colour, s=60, edgecolors="k")
        ax.set_title(name)
        ax.set_xlabel("push force [N]")
        ax.set_ylabel("push duration [s]")
        ax.grid(alpha=0.3)
    fig.suptitle("recovery map: green recovered, red fell, blue gave up (standing), orange neither")
    return "\n".join(lines) + "\n", _png(fig)
