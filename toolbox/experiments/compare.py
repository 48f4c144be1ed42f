"""Open-loop model comparison: how well do the linear tilt model (7) and the exact model predict the
tilt of the rigid-body robot, and how well do the impact estimators predict its touchdown?

``toolbox compare SCENARIO_OR_CAMPAIGN.yaml`` runs the scenario (each run of a campaign, with its
forces as written: calibrations are not repeated) on a backend (PyBullet by default), then, from every
recorded state where the robot is tilted about one edge with no push acting, predicts ψ and ψ̇ over a
horizon with

* **linear**: relation (7) (the model of the tilt MPC, coefficients from
  :func:`toolbox.model.equations.tilt_relation_coefficients`);
* **exact**: the exact rotation (3) of both masses with vertical motion and pivot acceleration
  (:func:`toolbox.model.equations.tilt_dynamics_exact`, the model of the reduced plant and of the nonlinear
  tilt MPC),

both driven by the *recorded* bar motion of the base and the upper body (the same input sequence), and
compares them with the recorded truth. At every touchdown it also compares the touchdown rates
predicted by the impact estimators ('paper' (28)–(31) and 'exact_rotation') from the states before the
impact with the recorded one. Output: ``compare.json``, ``report.md``, ``report.html`` (figures
embedded) and the PNG figures.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from toolbox import atomic
from toolbox.control.impact import make_impact_estimator
from toolbox.exceptions import ToolboxError
from toolbox.model.config import AXIS_NAMES
from toolbox.model.equations import tilt_dynamics_exact, tilt_relation_coefficients
from toolbox.model.robot import Robot
from toolbox.reports.html import markdown_html


@dataclass(frozen=True)
class Window:
    """One prediction window of a recorded run: samples ``k0 .. k1`` tilted about ``axis``."""

    run: str
    axis: str
    k0: int
    k1: int


def _find_windows(
    run: str, log: dict[str, np.ndarray], pushes: list, horizon_steps: int, min_psi: float, stride: int
) -> list[Window]:
    t, codes, psi = log["t"], log["tilt_axis"], log["psi"]
    out = []
    for k0 in range(0, len(t) - horizon_steps, stride):
        k1 = k0 + horizon_steps
        code = codes[k0]
        if code < 0 or psi[k0] < min_psi or np.any(codes[k0 : k1 + 1] != code) or log["fallen"][k1]:
            continue
        if any(p.start - 1e-9 <= t[k1] and t[k0] <= p.start + p.duration + 1e-9 for p in pushes):
            continue  # a push acts in the window: neither model knows it
        out.append(Window(run, AXIS_NAMES[code], k0, k1))
    return out


class _Predictors:
    """Numerical ψ̈ of the two models, built once (CasADi Functions evaluated on floats)."""

    def __init__(self, robot: Robot):
        self.robot = robot
        P = robot.params
        self.exact: dict[str, ca.Function] = {}
        self.linear = {}
        for a in AXIS_NAMES:
            d = robot.axis(a).d
            q, qd, qdd = ca.SX.sym("q", 6), ca.SX.sym("qd", 6), ca.SX.sym("qdd", 5)
            psi_dd, _, _ = tilt_dynamics_exact(P, d, q, qd, qdd, ca.DM.zeros(3), ca.DM.zeros(3))
            self.exact[a] = ca.Function(f"exact_{a}", [q, qd, qdd], [psi_dd])
            self.linear[a] = tilt_relation_coefficients(P, d)

    def psi_dd(self, model: str, axis: str, psi: float, psi_dot: float, inp: np.ndarray) -> float:
        """ψ̈ for the input row ``inp`` = (b̄x, b̄y, ḃ̄x, ḃ̄y, b̄̈x, b̄̈y, ox, oy, ȯx, ȯy, öx, öy, θ, θ̇)."""
        bx, by, vbx, vby, abx, aby, ox, oy, vox, voy, aox, aoy, th, thd = inp
        if model == "exact":
            q = [bx, by, ox, oy, th, psi]
            qd = [vbx, vby, vox, voy, thd, psi_dot]
            qdd = [abx, aby, aox, aoy, 0.0]
            return float(self.exact[axis](q, qd, qdd))
        co = self.linear[axis]
        u = (math.cos(th), math.sin(th))
        b_u = u[0] * bx + u[1] * by
        c_u = b_u + u[0] * ox + u[1] * oy
        bdd_u = u[0] * abx + u[1] * aby
        cdd_u = bdd_u + u[0] * aox + u[1] * aoy
        rhs = co.kappa + co.k_b * b_u + co.k_c * c_u + co.k_bdd * bdd_u + co.k_cdd * cdd_u
        return (co.a * psi - rhs) / co.beta


def _inputs(log: dict[str, np.ndarray], robot: Robot, axis: str) -> np.ndarray:
    """Per-interval motion of the base, the upper-body offset and the heading from the recorded run.

    Row k describes the interval [t_k, t_{k+1}]: positions and velocities at t_k and the *mean*
    acceleration over the interval, ``(v_{k+1} − v_k)/Δt`` (the actuators' acceleration varies within a
    control period; its mean is what the recorded velocities determine exactly). Columns: b̄ (x, y),
    ḃ̄ (x, y), b̄̈ (x, y), o = c̄ − b̄ (x, y), ȯ, ö, θ (tilt direction), θ̇.
    """
    b, c, yaw, t = log["b"], log["c"], log["yaw"], log["t"]
    o = c - b
    theta = np.unwrap(yaw + robot.axis(axis).normal_angle)
    dt = np.diff(t)
    acc_b = np.diff(b[:, :, 1], axis=0) / dt[:, None]
    acc_o = np.diff(o[:, :, 1], axis=0) / dt[:, None]
    theta_dot = np.diff(theta) / dt
    n = len(t) - 1
    return np.column_stack(
        [
            b[:n, 0, 0],
            b[:n, 1, 0],
            b[:n, 0, 1],
            b[:n, 1, 1],
            acc_b[:, 0],
            acc_b[:, 1],
            o[:n, 0, 0],
            o[:n, 1, 0],
            o[:n, 0, 1],
            o[:n, 1, 1],
            acc_o[:, 0],
            acc_o[:, 1],
            theta[:n],
            theta_dot,
        ]
    )


def _input_at(row: np.ndarray, tau: float) -> np.ndarray:
    """The input row advanced by ``tau`` seconds inside its interval (constant mean acceleration)."""
    bx, by, vbx, vby, abx, aby, ox, oy, vox, voy, aox, aoy, th, thd = row
    h = 0.5 * tau * tau
    return np.array(
        [
            bx + vbx * tau + abx * h,
            by + vby * tau + aby * h,
            vbx + abx * tau,
            vby + aby * tau,
            abx,
            aby,
            ox + vox * tau + aox * h,
            oy + voy * tau + aoy * h,
            vox + aox * tau,
            voy + aoy * tau,
            aox,
            aoy,
            th + thd * tau,
            thd,
        ]
    )


def predict_window(
    pred: _Predictors,
    model: str,
    log: dict[str, np.ndarray],
    inputs: np.ndarray,
    w: Window,
    substeps: int = 2,
) -> np.ndarray:
    """ψ, ψ̇ at the samples k0..k1 predicted by ``model`` from the recorded state at k0 (RK4 with
    ``substeps`` per interval, the inputs of :func:`_inputs`)."""
    t = log["t"]
    x = np.array([log["psi"][w.k0], log["psi_dot"][w.k0]])
    out = [x.copy()]
    for k in range(w.k0, w.k1):
        dt = (t[k + 1] - t[k]) / substeps
        for s in range(substeps):

            def f(xx, tau, row=inputs[k]):
                return np.array([xx[1], pred.psi_dd(model, w.axis, xx[0], xx[1], _input_at(row, tau))])

            t0 = s * dt
            k1_ = f(x, t0)
            k2_ = f(x + 0.5 * dt * k1_, t0 + 0.5 * dt)
            k3_ = f(x + 0.5 * dt * k2_, t0 + 0.5 * dt)
            k4_ = f(x + dt * k3_, t0 + dt)
            x = x + dt / 6 * (k1_ + 2 * k2_ + 2 * k3_ + k4_)
        out.append(x.copy())
    return np.array(out)


def _touchdowns(log: dict[str, np.ndarray]) -> list[tuple[int, int, float]]:
    """(first tilted sample, last tilted sample, recorded rate just before touchdown) per landing."""
    codes = log["tilt_axis"]
    out = []
    k = 0
    while k < len(codes):
        if codes[k] < 0:
            k += 1
            continue
        j = k
        while j + 1 < len(codes) and codes[j + 1] == codes[k]:
            j += 1
        if j + 1 < len(codes) and codes[j + 1] < 0 and not log["fallen"][j + 1]:
            out.append((k, j, float(min(log["psi_dot"][j], 0.0))))
        k = j + 1
    return out


def compare_logs(
    robot: Robot,
    runs: dict[str, tuple[dict[str, np.ndarray], list]],
    horizon: float = 0.3,
    min_psi: float = 0.01,
    stride: int = 20,
) -> dict[str, Any]:
    """Prediction errors of both models and estimator errors over the recorded ``runs``
    (name → (log, pushes)). Errors are model − truth, rad and rad/s."""
    pred = _Predictors(robot)
    rows, impacts = [], []
    for name, (log, pushes) in runs.items():
        dt = float(log["t"][1] - log["t"][0])
        steps = max(1, int(round(horizon / dt)))
        inputs = {a: _inputs(log, robot, a) for a in AXIS_NAMES}
        for w in _find_windows(name, log, pushes, steps, min_psi, stride):
            truth = np.column_stack([log["psi"][w.k0 : w.k1 + 1], log["psi_dot"][w.k0 : w.k1 + 1]])
            row = {
                "run": name,
                "axis": w.axis,
                "t0": float(log["t"][w.k0]),
                "psi0": float(truth[0, 0]),
                "psi_dot0": float(truth[0, 1]),
            }
            for model in ("linear", "exact"):
                p = predict_window(pred, model, log, inputs[w.axis], w)
                err = p - truth
                row[f"{model}_psi_err_end"] = float(err[-1, 0])
                row[f"{model}_psi_dot_err_end"] = float(err[-1, 1])
                row[f"{model}_psi_err_max"] = float(np.abs(err[:, 0]).max())
            rows.append(row)
        estimators = {
            kind: {a: make_impact_estimator(kind, robot, a) for a in AXIS_NAMES}
            for kind in ("paper", "exact_rotation")
        }
        for k0, k1, actual in _touchdowns(log):
            axis = AXIS_NAMES[log["tilt_axis"][k0]]
            # predictions from the last sample with no push and the robot falling back (ψ̇ ≤ 0)
            cands = [
                k
                for k in range(k0, k1 + 1)
                if log["psi_dot"][k] <= 0.0
                and not any(p.start <= log["t"][k] <= p.start + p.duration for p in pushes)
            ]
            if not cands or log["psi"][k0 : k1 + 1].max() < min_psi:
                continue
            k = cands[0]
            entry = {
                "run": name,
                "axis": axis,
                "t": float(log["t"][k]),
                "psi": float(log["psi"][k]),
                "psi_dot": float(log["psi_dot"][k]),
                "actual": actual,
            }
            for kind, est in estimators.items():
                pr = est[axis].predict(max(float(log["psi"][k]), 0.0), float(log["psi_dot"][k]))
                entry[kind] = pr.touchdown_rate if pr.touchdown else None
            impacts.append(entry)
    return {"windows": rows, "impacts": impacts, "horizon_s": horizon}


def _stats(values: list[float]) -> dict[str, float | None]:
    v = np.abs(np.array([x for x in values if x is not None], float))
    if v.size == 0:
        return {"n": 0, "median": None, "p90": None, "max": None}
    return {
        "n": int(v.size),
        "median": float(np.median(v)),
        "p90": float(np.percentile(v, 90)),
        "max": float(v.max()),
    }


PSI0_BINS: tuple[tuple[float, float], ...] = ((0.0, 0.1), (0.1, 0.2), (0.2, 0.3), (0.3, math.inf))
"""Initial-tilt bins (rad) of the comparison table by ψ₀; the last holds the paper's largest tilts."""


def summarize_comparison(result: dict[str, Any]) -> dict[str, Any]:
    """Error statistics per model and per estimator, and by initial tilt (ψ₀ < 0.1 rad, ≥ 0.1 rad)."""
    rows = result["windows"]
    out: dict[str, Any] = {"horizon_s": result["horizon_s"], "windows": len(rows), "models": {}}
    for model in ("linear", "exact"):
        m = {
            "psi_end": _stats([r[f"{model}_psi_err_end"] for r in rows]),
            "psi_dot_end": _stats([r[f"{model}_psi_dot_err_end"] for r in rows]),
        }
        for label, sel in (
            ("psi0_below_0.1", lambda r: r["psi0"] < 0.1),
            ("psi0_from_0.1", lambda r: r["psi0"] >= 0.1),
        ):
            m[f"psi_end_{label}"] = _stats([r[f"{model}_psi_err_end"] for r in rows if sel(r)])
        out["models"][model] = m
    # by initial tilt: each model's error against the truth and the two models' difference (linear −
    # exact = the difference of their errors, same truth) after the horizon
    out["by_psi0"] = []
    for lo, hi in PSI0_BINS:
        sel = [r for r in rows if lo <= r["psi0"] < hi]
        out["by_psi0"].append(
            {
                "psi0_from": lo,
                "psi0_to": None if math.isinf(hi) else hi,  # None: no upper bound (JSON has no inf)
                "windows": len(sel),
                "linear": _stats([r["linear_psi_err_end"] for r in sel]),
                "exact": _stats([r["exact_psi_err_end"] for r in sel]),
                "linear_minus_exact": _stats([r["linear_psi_err_end"] - r["exact_psi_err_end"] for r in sel]),
            }
        )
    imp = result["impacts"]
    out["impacts"] = {"n": len(imp)}
    for kind in ("paper", "exact_rotation"):
        errs = [None if e[kind] is None else e[kind] - e["actual"] for e in imp]
        out["impacts"][kind] = {
            **_stats(errs),
            "no_touchdown_predicted": sum(1 for e in imp if e[kind] is None),
        }
    return out


def _figures(result: dict[str, Any]) -> dict[str, bytes]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = result["windows"]
    figs: dict[str, bytes] = {}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for ax, key, lab in (
        (axes[0], "psi0", "initial tilt ψ₀ [rad]"),
        (axes[1], "psi_dot0", "initial tilt rate ψ̇₀ [rad/s]"),
    ):
        for model, col in (("linear", "C0"), ("exact", "C1")):
            ax.scatter(
                [r[key] for r in rows],
                [abs(r[f"{model}_psi_err_end"]) for r in rows],
                s=10,
                c=col,
                label=f"{model} model",
            )
        ax.set_xlabel(lab)
        ax.set_ylabel(f"|ψ error| after {result['horizon_s']:g} s [rad]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend()
    figs["prediction_error.png"] = _png(fig)
    imp = result["impacts"]
    fig, ax = plt.subplots(figsize=(5.5, 4.5), constrained_layout=True)
    for kind, col in (("paper", "C3"), ("exact_rotation", "C2")):
        pts = [(-e["actual"], -e[kind]) for e in imp if e[kind] is not None]
        if pts:
            ax.scatter(*zip(*pts, strict=True), c=col, label=f"{kind} estimator")
    lim = max(
        [0.1]
        + [-e["actual"] for e in imp]
        + [-e[k] for e in imp for k in ("paper", "exact_rotation") if e[k] is not None]
    )
    ax.plot([0, lim], [0, lim], "k:", lw=1, label="exact prediction")
    ax.set_xlabel("recorded touchdown rate |ψ̇| [rad/s]")
    ax.set_ylabel("predicted touchdown rate |ψ̇| [rad/s]")
    ax.legend()
    ax.grid(alpha=0.3)
    figs["impact_estimators.png"] = _png(fig)
    return figs


def _png(fig) -> bytes:
    from toolbox.reports.plots import figure_png

    return figure_png(fig, dpi=100)


def _fmt(v) -> str:
    return "—" if v is None else f"{v:.3g}"


def write_comparison(result: dict[str, Any], out: Path, title: str, backend: str) -> dict[str, Path]:
    """compare.json, report.md, report.html (figures embedded) and the PNG figures in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize_comparison(result)
    figs = _figures(result)
    for name, data in figs.items():
        atomic.write_bytes(out / name, data)
    m = summary["models"]
    lines = [
        f"# Model comparison: {title}",
        "",
        f"Backend **{backend}** as ground truth; {summary['windows']} prediction windows of "
        f"{summary['horizon_s']:g} s (robot tilted about one edge, no push acting), both models driven "
        "by the recorded motion of the base and the upper body.",
        "",
        "| model | median abs ψ error [rad] | p90 | max | median abs ψ̇ error [rad/s] | p90 ψ̇ | "
        "ψ₀ < 0.1: median | ψ₀ ≥ 0.1: median |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for model in ("linear", "exact"):
        s = m[model]
        lines.append(
            f"| {model} | {_fmt(s['psi_end']['median'])} | {_fmt(s['psi_end']['p90'])} | "
            f"{_fmt(s['psi_end']['max'])} | {_fmt(s['psi_dot_end']['median'])} | "
            f"{_fmt(s['psi_dot_end']['p90'])} | {_fmt(s['psi_end_psi0_below_0.1']['median'])} | "
            f"{_fmt(s['psi_end_psi0_from_0.1']['median'])} |"
        )
    lines += [
        "",
        f"By initial tilt: median abs ψ error after {summary['horizon_s']:g} s of each model, and median "
        "abs difference between the two models' predictions (same recorded inputs):",
        "",
        "| ψ₀ [rad] | windows | linear [rad] | exact [rad] | linear − exact [rad] |",
        "| --- | --- | --- | --- | --- |",
    ]
    for b in summary["by_psi0"]:
        hi = "" if b["psi0_to"] is None else f"{b['psi0_to']:g}"
        lines.append(
            f"| {b['psi0_from']:g} – {hi} | {b['windows']} | {_fmt(b['linear']['median'])} | "
            f"{_fmt(b['exact']['median'])} | {_fmt(b['linear_minus_exact']['median'])} |"
        )
    imp = summary["impacts"]
    lines += [
        "",
        f"Touchdowns: {imp['n']}. Error of the predicted touchdown rate (prediction − recorded), "
        "from the first state falling back with no push acting:",
        "",
        "| estimator | median abs error [rad/s] | p90 | max | no touchdown predicted |",
        "| --- | --- | --- | --- | --- |",
    ]
    for kind in ("paper", "exact_rotation"):
        s = imp[kind]
        lines.append(
            f"| {kind} | {_fmt(s['median'])} | {_fmt(s['p90'])} | {_fmt(s['max'])} | "
            f"{s['no_touchdown_predicted']} |"
        )
    lines += ["", "## What the numbers say", ""] + _conclusions(summary)
    lines += [
        "",
        "![prediction errors](prediction_error.png)",
        "",
        "![impact estimators](impact_estimators.png)",
        "",
    ]
    md = "\n".join(lines)
    atomic.write_text(out / "report.md", md)
    atomic.write_text(out / "report.html", markdown_html(md, figs))
    atomic.write_json(out / "compare.json", {"summary": summary, **result})
    return {"report": out / "report.md", "html": out / "report.html", "data": out / "compare.json"}


def _conclusions(s: dict[str, Any]) -> list[str]:
    """Statements the numbers support, and only those."""
    out = []
    lin, ex = s["models"]["linear"]["psi_end"], s["models"]["exact"]["psi_end"]
    if lin["median"] is not None and ex["median"] is not None:
        better = "exact" if ex["median"] < lin["median"] else "linear"
        ratio = max(lin["median"], ex["median"]) / max(min(lin["median"], ex["median"]), 1e-12)
        out.append(
            f"- Over {s['windows']} windows the {better} model's median ψ error after "
            f"{s['horizon_s']:g} s is {ratio:.1f}× smaller ({_fmt(lin['median'])} rad linear, "
            f"{_fmt(ex['median'])} rad exact)."
        )
    for model in ("linear", "exact"):
        lo, hi = s["models"][model]["psi_end_psi0_below_0.1"], s["models"][model]["psi_end_psi0_from_0.1"]
        if lo["median"] is not None and hi["median"] is not None:
            out.append(
                f"- {model}: median error {_fmt(lo['median'])} rad from ψ₀ < 0.1 rad ({lo['n']} windows), "
                f"{_fmt(hi['median'])} rad from ψ₀ ≥ 0.1 rad ({hi['n']} windows)."
            )
    top = s["by_psi0"][-1] if s.get("by_psi0") else None
    if top and top["windows"]:
        out.append(
            f"- From ψ₀ ≥ {top['psi0_from']:g} rad (the paper's largest tilts, {top['windows']} windows) "
            f"the two models' predictions after {s['horizon_s']:g} s differ by "
            f"{_fmt(top['linear_minus_exact']['median'])} rad (median)."
        )
    imp = s["impacts"]
    for kind in ("paper", "exact_rotation"):
        if imp[kind]["median"] is not None:
            out.append(
                f"- {kind} estimator: median touchdown-rate error {_fmt(imp[kind]['median'])} rad/s over "
                f"{imp[kind]['n']} touchdowns; {imp[kind]['no_touchdown_predicted']} predicted none."
            )
    return out or ["- Not enough tilted, unpushed samples to compare (push harder or longer)."]


def run_comparison(
    scenario,
    backend: str = "pybullet",
    horizon: float = 0.3,
    out: Path | None = None,
    progress: bool = True,
    fine_substeps: int = 10,
) -> dict[str, Path]:
    """Run the scenario (or each run of its campaign) on ``backend`` and write the comparison.

    The true motion is recorded ``fine_substeps`` times per control period (2 ms with the paper
    config), so that the models are driven by the recorded inputs at that resolution."""
    from toolbox.experiments.campaign import expand_runs
    from toolbox.experiments.runner import run_scenario
    from toolbox.experiments.scenario import parse_scenario

    if scenario.spec.campaign is not None:
        items = [
            (run.name, parse_scenario(d, scenario.path))
            for run, d in expand_runs(scenario.data, scenario.spec.campaign)
        ]
    else:
        items = [(scenario.name, scenario)]
    runs = {}
    iterator = items
    if progress:
        from tqdm import tqdm

        iterator = tqdm(items, desc="compare", unit="run")
    from toolbox.experiments.scenario import mpcs_for

    for name, sc in iterator:
        # MPCs condensed once per configuration (campaign variants have different controller configs)
        log = run_scenario(sc, backend=backend, mpcs=mpcs_for(sc), fine_substeps=fine_substeps).fine_log
        pushes = list(sc.spec.pushes)
        runs[name] = (log, pushes)
    robot = Robot(scenario.robot_config)
    result = compare_logs(robot, runs, horizon)
    if not result["windows"] and not result["impacts"]:
        peak = max(float(np.max(log["psi"])) for log, _ in runs.values())
        raise ToolboxError(
            f"{scenario.path}: nothing to compare: the robot never tilted beyond 0.01 rad on backend "
            f"'{backend}' (largest tilt {peak:.4f} rad); use a stronger push"
        )
    out = out or Path("reports") / scenario.name / "compare"
    paths = write_comparison(result, out, scenario.name, backend)
    campaign = scenario.spec.campaign
    if campaign is not None and campaign.variants:
        paths.update(_append_closed_loop(scenario, backend, out, progress))
    return paths


def _append_closed_loop(scenario, backend: str, out: Path, progress: bool) -> dict[str, Path]:
    """Run the campaign's controller variants (resumable) and add the closed-loop comparison — a table
    per controller and the recovery maps — to the same report (Markdown and HTML)."""
    from toolbox.experiments.campaign import run_campaign
    from toolbox.reports.campaign_report import comparison_report

    summaries = run_campaign(
        scenario.data, scenario.path, scenario.spec.campaign, out / "closed_loop", backend, progress=progress
    )
    md_closed, png = comparison_report(summaries, scenario.data)
    atomic.write_bytes(out / "recovery_maps.png", png)
    body = md_closed.split("\n", 1)[1]  # drop its title: it becomes a section of the report
    md = (out / "report.md").read_text() + "\n## Closed loop: the same pushes with each controller\n" + body
    md += "\n![recovery maps](recovery_maps.png)\n"
    figs = {
        name: (out / name).read_bytes()
        for name in ("prediction_error.png", "impact_estimators.png", "recovery_maps.png")
    }
    atomic.write_text(out / "report.md", md)
    atomic.write_text(out / "report.html", markdown_html(md, figs))
    return {"closed_loop": out / "closed_loop" / "results.json"}
