"""The recovery-map report: per cell (push duration × direction × speed), the controller variants side
by side: largest recovered force F*, the push-inclusive limit F_lim and the force ratio F* / F_lim, the
tilt rate at the push end (open loop), viability limit, short-push (open-loop) recovery ratio, touchdown
rate of the recovered run.

Input: the campaign summaries whose ``recovery_map`` entry
:func:`toolbox.experiments.recovery_map.execute_cell` wrote. Output: Markdown (referring to
``report.png``) and the PNG bytes.
"""

from __future__ import annotations

from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from toolbox.reports.plots import figure_png  # noqa: E402

TOUCHDOWN_MARGIN = 0.05  # rad/s above psi_dot_impact_limit still counted as a soft landing


def _fmt(v: Any, digits: int = 2) -> str:
    if v is None:
        return "—"
    return f"{v:.{digits}f}"


def _variant(s: dict[str, Any]) -> str:
    return s["run"].rsplit("__", 1)[1] if "__" in s["run"] else "default"


def _cell_key(e: dict[str, Any]) -> tuple:
    return (e["direction"], e["duration"], e["speed"])


def _touchdown(s: dict[str, Any]) -> float | None:
    """|ψ̇| at the largest-rate touchdown of a recovered run (None otherwise)."""
    v = s.get("psi_dot_impact")
    return None if v is None or not s.get("recovered") else abs(v)


def _ratio(e: dict[str, Any], key: str = "ratio") -> float | None:
    r = e.get("ratio") or {}
    return r.get(key)


def _f_lim(e: dict[str, Any]) -> float | None:
    return (e.get("push_limit") or {}).get("force")


def _stats(values: list[float]) -> tuple[str, str, str]:
    if not values:
        return "—", "—", "—"
    return _fmt(float(np.median(values))), _fmt(min(values)), _fmt(max(values))


def recovery_map_report(summaries: list[dict[str, Any]], scenario: dict[str, Any]) -> tuple[str, bytes]:
    """Markdown and PNG of a recovery map (see the module docstring)."""
    rows = [s for s in summaries if s.get("recovery_map")]
    variants: list[str] = []
    for s in rows:
        if _variant(s) not in variants:
            variants.append(_variant(s))
    by_cell: dict[tuple, dict[str, dict[str, Any]]] = {}
    for s in rows:
        by_cell.setdefault(_cell_key(s["recovery_map"]), {})[_variant(s)] = s
    keys = list(by_cell)
    lines = [
        f"# Recovery map: {scenario.get('name', '')}",
        "",
        scenario.get("description", ""),
        "",
        "For each cell (push direction, duration t_d, forward speed v before the push) and controller "
        "variant: the largest constant push the closed loop recovers (bisection on the force, F*), the "
        "tilt rate at the end of that push measured **open loop** (the same push with the controller off, "
        "the wheels holding the pre-push velocity and the upper body held: ψ̇_end), the viability limit "
        "at that push-end state (the largest ψ̇ the robot could recover from at the push-end ψ and base "
        "motion, exact model with the configured limits: ψ̇_max) and the **recovery ratio** "
        "ψ̇_end / ψ̇_max. That **short-push ratio** is an open-loop measure: it judges the state the push "
        "leaves when nothing reacts, so it is valid only for pushes short enough that no controller acts "
        "during them (for longer pushes a controller that acts early reaches ratios above 1). The "
        "**force ratio** F* / F_lim compares forces of the same push instead: F_lim is the largest push "
        "of that shape (direction, duration, height, profile, from the same start) that *some* admissible "
        "control survives, computed by optimal control over the push and the recovery on the exact model "
        "with the same limits (`toolbox.viability.push`; 1: the controller survives everything the robot "
        "could). ψ̇_i: the largest touchdown rate of the recovered run at F*.",
        "",
        "## Side by side",
        "",
    ]
    head = "| cell | F_lim [N] | " + " | ".join(
        f"{v}: F* [N] | {v}: F*/F_lim | {v}: short-push ratio | {v}: ψ̇_i [rad/s]" for v in variants
    )
    lines += [head + " |", "| --- | --- |" + " --- | --- | --- | --- |" * len(variants)]
    for key in keys:
        lims = {_fmt(_f_lim(s["recovery_map"]), 1) for s in by_cell[key].values()}
        cells = [" / ".join(sorted(lims))]
        for v in variants:
            s = by_cell[key].get(v)
            e = s["recovery_map"] if s else {}
            cells += [
                _fmt(e.get("largest_force"), 1),
                _fmt(e.get("force_ratio") if e else None),
                _fmt(_ratio(e) if e else None),
                _fmt(_touchdown(s) if s and e.get("largest_force") is not None else None),
            ]
        lines.append(f"| {_label(key)} | " + " | ".join(cells) + " |")
    lines += ["", "## Per variant", ""]
    lines += [
        "| variant | cells | force ratio: median | min | max | short-push ratio: median | min | max | "
        "median short-push ratio at the ψ̇ peak |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for v in variants:
        es = [s["recovery_map"] for s in rows if _variant(s) == v]
        fr = [r for r in (e.get("force_ratio") for e in es) if r is not None]
        rs = [r for r in (_ratio(e) for e in es) if r is not None]
        rp = [r for r in (_ratio(e, "ratio_peak") for e in es) if r is not None]
        lines.append(
            f"| {v} | {len(es)} | " + " | ".join(_stats(fr)) + " | " + " | ".join(_stats(rs)) + " | "
            f"{_fmt(float(np.median(rp)) if rp else None)} |"
        )
    lines += [
        "",
        "## Details",
        "",
        "F_fail: the smallest force found not recovered. ψ̇_d: the closed-loop rate at the push end (as the "
        "paper measures it). ψ, v_b: open-loop tilt angle and base velocity towards the pivot at the push "
        "end. Peak: the largest open-loop ψ̇ in the window after the push end, the ψ there, the limit there "
        "and their ratio. F_lim: the push-inclusive limit, t_l: the lift-off time of its optimal control "
        "(= t_d: it stays on three wheels through the push), ψ̇ at the end of its push.",
        "",
        "| cell | variant | F* [N] | F_fail [N] | trials | ψ̇_d [rad/s] | ψ̇_end [rad/s] | ψ [rad] | "
        "v_b [m/s] | ψ̇_max [rad/s] | ratio | peak ψ̇ [rad/s] | ψ at peak [rad] | ψ̇_max at peak | "
        "ratio at peak | ψ̇_i [rad/s] | F_lim [N] | F*/F_lim | t_l [s] | F_lim: push-end ψ̇ [rad/s] |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- "
        "| --- | --- | --- | --- |",
    ]
    notes: list[str] = []
    for key in keys:
        for v in variants:
            s = by_cell[key].get(v)
            if s is None:
                continue
            e = s["recovery_map"]
            ol = e.get("open_loop") or {}
            r = e.get("ratio") or {}
            pl = e.get("push_limit") or {}
            search = e["search"]
            recovered_any = e.get("largest_force") is not None
            lines.append(
                f"| {_label(key)} | {v} | {_fmt(e.get('largest_force'), 1)} | "
                f"{_fmt(search.get('smallest_failed'), 1)} | {len(search['trials'])} | "
                f"{_fmt(s['psi_dot_d'] if recovered_any else None)} | {_fmt(ol.get('psi_dot_end'))} | "
                f"{_fmt(ol.get('psi_end'), 3)} | {_fmt(ol.get('base_velocity'))} | {_fmt(r.get('limit'))} | "
                f"{_fmt(r.get('ratio'))} | {_fmt(ol.get('psi_dot_peak'))} | "
                f"{_fmt(ol.get('psi_at_peak'), 3)} | "
                f"{_fmt(r.get('limit_peak'))} | {_fmt(r.get('ratio_peak'))} | "
                f"{_fmt(_touchdown(s) if recovered_any else None)} | {_fmt(_f_lim(e), 1)} | "
                f"{_fmt(e.get('force_ratio'))} | {_fmt(pl.get('liftoff_time'), 3)} | "
                f"{_fmt((pl.get('push_end') or {}).get('psi_dot'))} |"
            )
            notes += _notes(_label(key), v, s)
    lines += ["", "## Notes", ""] + (notes or ["- Every search converged on a monotonic bracket."])
    lines += ["", "![recovery map](report.png)", ""]
    return "\n".join(lines) + "\n", _figure(keys, variants, by_cell)


def _label(key: tuple) -> str:
    direction, duration, speed = key
    return f"{direction}, t_d {duration:g} s, v {speed:g} m/s"


def _notes(label: str, variant: str, s: dict[str, Any]) -> list[str]:
    e = s["recovery_map"]
    search = e["search"]
    out = []
    where = f"- {label}, {variant}:"
    if e.get("largest_force") is None:
        out.append(
            f"{where} not even the weakest push tried ({min(f for f, _ in search['trials']):.1f} N) "
            "was recovered."
        )
        return out
    if search.get("smallest_failed") is None:
        out.append(
            f"{where} recovered up to the largest force tried ({e['largest_force']:.1f} N): "
            "the bracket is open."
        )
    elif not search.get("converged"):
        out.append(
            f"{where} the bisection stopped at the trial limit with the bracket "
            f"[{e['largest_force']:.1f}, {search['smallest_failed']:.1f}] N."
        )
    if search.get("non_monotonic"):
        forces = ", ".join(f"{f:.1f}" for f in search["non_monotonic"])
        out.append(
            f"{where} **non-monotonic**: recovered again at {forces} N above the failure at "
            f"{search['smallest_failed']:.1f} N (F* is the bracket from the small forces)."
        )
    r = e.get("ratio") or {}
    if r.get("ratio") is None:
        out.append(f"{where} no ratio: viability limit {r.get('limit_status')!s}.")
    elif r["ratio"] > 1.0:
        ol_rate = (e.get("open_loop") or {}).get("psi_dot_end", 0.0)
        out.append(
            f"{where} ratio {r['ratio']:.2f} > 1: the controller already acted during the push (closed-loop "
            f"ψ̇_d {s['psi_dot_d']:.2f} rad/s against {ol_rate:.2f} open loop), so the open-loop push-end "
            "state is beyond what it had to recover from."
        )
    pl = e.get("push_limit")
    if pl is not None and pl.get("force") is None:
        out.append(f"{where} no push-inclusive limit: {pl.get('status')!s}.")
    if e.get("force_ratio") is not None and e["force_ratio"] > 1.0:
        out.append(
            f"{where} force ratio {e['force_ratio']:.2f} > 1: the closed loop survives a push above "
            "F_lim; the limit's restrictions (motion along the tilt direction only, one lift-off and one "
            "touchdown) exclude what it did, or the limit's solve is not the global optimum."
        )
    ol = e.get("open_loop") or {}
    if ol.get("fell"):
        out.append(f"{where} open loop, the robot fell within the peak window.")
    lim = s.get("psi_dot_impact_limit")
    td = _touchdown(s)
    if td is not None and lim is not None and td > lim + TOUCHDOWN_MARGIN:
        out.append(
            f"{where} touchdown at {td:.2f} rad/s exceeds ψ̇_lim + {TOUCHDOWN_MARGIN} = {lim + 0.05:.2f}."
        )
    return out


def _figure(keys: list[tuple], variants: list[str], by_cell: dict) -> bytes:
    fig, axes = plt.subplots(3, 1, figsize=(max(7.0, 0.55 * len(keys) * max(1, len(variants)) + 2), 10.0))
    x = np.arange(len(keys))
    width = 0.8 / max(1, len(variants))
    for i, v in enumerate(variants):
        ratio, force, fratio = [], [], []
        for key in keys:
            s = by_cell[key].get(v)
            e = s["recovery_map"] if s else {}
            r = _ratio(e) if e else None
            ratio.append(np.nan if r is None else r)
            f = e.get("largest_force") if e else None
            force.append(np.nan if f is None else f)
            fr = e.get("force_ratio") if e else None
            fratio.append(np.nan if fr is None else fr)
        offset = (i - 0.5 * (len(variants) - 1)) * width
        axes[0].bar(x + offset, fratio, width, label=v)
        axes[1].bar(x + offset, ratio, width, label=v)
        axes[2].bar(x + offset, force, width, label=v)
    lim = []
    for key in keys:
        vals = [_f_lim(s["recovery_map"]) for s in by_cell[key].values()]
        vals = [f for f in vals if f is not None]
        lim.append(max(vals) if vals else np.nan)
    axes[2].plot(x, lim, "k_", ms=24, mew=2, label="F_lim")
    for ax in axes[:2]:
        ax.axhline(1.0, color="k", lw=0.8)
        ax.axhline(0.9, color="C3", ls=":", lw=0.8, label="0.90")
    axes[0].set_ylabel("force ratio F* / F_lim")
    axes[1].set_ylabel("short-push ratio ψ̇_end / ψ̇_max")
    axes[2].set_ylabel("largest recovered force F* [N]")
    axes[2].set_yscale("log")
    for ax in axes:
        ax.set_xticks(x, [_label(k).replace(", ", "\n") for k in keys], fontsize=6)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=7)
    fig.suptitle("recovery map: variants side by side")
    fig.tight_layout()
    return figure_png(fig, dpi=110)
