"""Validated configuration of the robot and of the controller, loaded from YAML.

Two documents drive everything:

* a **robot config** (``configs/robots/*.yaml``): the two-mass parameters of equations (1)–(7), the
  wheels and support triangle, the tilt axes with their distance ``d`` and the base limits;
* a **controller config** (``configs/controllers/*.yaml``): horizon, sampling and re-solve periods,
  the weights of each MPC, the supervisor thresholds and the QP solver.

Each option is documented where it is defined (the ``description`` of its field). Unknown keys,
wrong types and out-of-range values are rejected with :class:`~toolbox.exceptions.ConfigError`, whose
message is one line naming the file, the field path and the allowed range.

Frames and units: SI throughout (m, kg, s, rad). The *base frame* has x forward, y left, z up and its
origin at the ground projection of the mobile-base CoM ``b``.
"""

from __future__ import annotations

import copy
import json
import math
import re
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import BaseModel, Field, ValidationError, model_validator

from toolbox.exceptions import ConfigError
from toolbox.model.strict import Strict, format_validation_error

AXIS_NAMES: tuple[str, ...] = ("front", "left", "right")
"""Names of the three tilt axes (edges of the support triangle)."""

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
PERIOD_RATIO_TOLERANCE = 1e-6
"""Relative tolerance of "a period divides another": ``|T/t − round(T/t)| ≤ 1e-6·T/t`` (0.3/0.02 is
14.999999999999998 in double precision)."""
NonNegativeFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


_Strict = Strict
"""Local name of :class:`toolbox.model.strict.Strict`, the one strict base model."""
_format_validation_error = format_validation_error


# --------------------------------------------------------------------------------------------------
# Robot
# --------------------------------------------------------------------------------------------------


class PointMass(_Strict):
    """One of the two bodies of the reduced model."""

    mass: float = Field(gt=0.0, le=1000.0, description="Mass in kg.")
    com_height: float = Field(
        gt=0.0, le=5.0, description="Height of the CoM above the ground when not tilting, m."
    )


class Wheels(_Strict):
    """The three omniwheels. Positions are the ground contact points in the base frame."""

    radius: float = Field(gt=0.0, le=1.0, description="Wheel radius, m.")
    positions: dict[str, tuple[float, float]] = Field(
        description="Contact point (x, y) of each wheel in the base frame, m. Exactly three wheels."
    )

    @model_validator(mode="after")
    def _three_wheels(self) -> Wheels:
        if len(self.positions) != 3:
            raise ValueError(f"wheels.positions must name exactly 3 wheels, got {len(self.positions)}")
        (ax, ay), (bx, by), (cx, cy) = self.positions.values()
        area = 0.5 * abs((bx - ax) * (cy - ay) - (cx - ax) * (by - ay))
        if area < 1e-4:
            raise ValueError(f"wheels.positions are (nearly) collinear: triangle area {area:.2e} m^2 < 1e-4")
        return self


class TiltAxis(_Strict):
    """An edge of the support triangle about which the base can tilt."""

    wheels: tuple[str, str] = Field(description="The two wheels that stay on the ground.")
    d: float = Field(
        gt=0.0,
        le=1.0,
        description="Distance from the base CoM projection to the axis, m (equation (6)). Checked "
        "against the wheel geometry to 1 mm.",
    )


class BaseLimits(_Strict):
    """Actuation limits of the mobile base and reach of the upper body (constraints (25), (26))."""

    base_velocity: float = Field(gt=0.0, le=20.0, description="|ḃ| per horizontal axis, m/s.")
    base_acceleration: float = Field(gt=0.0, le=100.0, description="|b̈| per horizontal axis, m/s².")
    base_jerk: float | None = Field(
        default=None, gt=0.0, description="|b⃛| per horizontal axis, m/s³; null for no bound."
    )
    upper_body_reach: tuple[PositiveFloat, PositiveFloat] = Field(
        description="Half-widths (x, y) of the box, in the base frame, that holds c − b (the upper-body "
        "CoM relative to the base CoM), m: the joint limits of the upper body (k_max)."
    )


class RobotConfig(_Strict):
    """Parameters of the robot used by the reduced models (1)–(7) and by the MPCs."""

    name: str = Field(min_length=1, description="Robot name, used in reports.")
    gravity: float = Field(default=9.81, gt=0.0, le=100.0, description="Gravity acceleration g, m/s².")
    base: PointMass = Field(description="Mobile base: mass m_b and CoM height l.")
    upper_body: PointMass = Field(description="Upper body: mass m_c and CoM height h.")
    wheels: Wheels
    support_margin: float = Field(
        default=0.01,
        ge=0.0,
        le=0.2,
        description="Distance by which the support triangle is shrunk for the CoP constraint, m.",
    )
    tilt_axes: dict[Literal["front", "left", "right"], TiltAxis] = Field(
        description="The three edges of the support triangle: 'front', 'left', 'right'."
    )
    limits: BaseLimits

    @model_validator(mode="after")
    def _axes_match_geometry(self) -> RobotConfig:
        missing = [a for a in AXIS_NAMES if a not in self.tilt_axes]
        if missing:
            raise ValueError(f"tilt_axes must define {list(AXIS_NAMES)}, missing {missing}")
        pos = self.wheels.positions
        for name, axis in self.tilt_axes.items():
            for w in axis.wheels:
                if w not in pos:
                    raise ValueError(
                        f"tilt_axes.{name}.wheels names unknown wheel '{w}' (known: {list(pos)})"
                    )
            if axis.wheels[0] == axis.wheels[1]:
                raise ValueError(f"tilt_axes.{name}.wheels must name two different wheels")
            (x1, y1), (x2, y2) = pos[axis.wheels[0]], pos[axis.wheels[1]]
            d_geom = abs(x1 * y2 - x2 * y1) / math.hypot(x2 - x1, y2 - y1)
            if abs(d_geom - axis.d) > 1e-3:
                raise ValueError(
                    f"tilt_axes.{name}.d = {axis.d} m differs from the wheel geometry ({d_geom:.4f} m) "
                    "by more than 0.001 m"
                )
        edges = {frozenset(a.wheels) for a in self.tilt_axes.values()}
        if len(edges) != 3:
            raise ValueError("tilt_axes must be the three distinct edges of the support triangle")
        if self.upper_body.com_height <= self.base.com_height:
            raise ValueError(
                f"upper_body.com_height = {self.upper_body.com_height} m must be > base.com_height = "
                f"{self.base.com_height} m: the upper body stands on the mobile base"
            )
        lever = self.upper_body.com_height - self.base.com_height
        for i, k in enumerate(self.limits.upper_body_reach):
            if k >= lever:
                raise ValueError(
                    f"limits.upper_body_reach.{i} = {k} m must be < upper_body.com_height − base.com_height "
                    f"= {lever:.4g} m: the upper-body CoM cannot move further from the base CoM than it is "
                    "high above it"
                )
        names = list(pos)
        closest = min(
            (math.dist(pos[a], pos[b]), a, b) for i, a in enumerate(names) for b in names[i + 1 :]
        )
        if 2.0 * self.wheels.radius >= closest[0]:
            raise ValueError(
                f"wheels.radius = {self.wheels.radius} m must be < {closest[0] / 2:.4g} m, half the distance "
                f"between the contact points of wheels '{closest[1]}' and '{closest[2]}': wider wheels "
                "would overlap"
            )
        # the base CoM must lie strictly inside the support triangle, else the model makes no sense
        if min(a.d for a in self.tilt_axes.values()) <= self.support_margin:
            raise ValueError("support_margin must be smaller than every tilt axis distance d")
        # d is a distance (unsigned): the origin (the CoMs at rest) must also be on the inner side of
        # every edge, i.e. inside the triangle, else the robot stands outside its own support
        (ax, ay), (bx, by), (cx, cy) = pos.values()
        signs = [
            (x2 - x1) * (0.0 - y1) - (y2 - y1) * (0.0 - x1)
            for (x1, y1), (x2, y2) in (((ax, ay), (bx, by)), ((bx, by), (cx, cy)), ((cx, cy), (ax, ay)))
        ]
        if not (all(v > 0 for v in signs) or all(v < 0 for v in signs)):
            raise ValueError(
                "wheels.positions: the base CoM (the origin of the base frame) lies outside the support "
                "triangle of the wheels"
            )
        return self


# --------------------------------------------------------------------------------------------------
# Controller
# --------------------------------------------------------------------------------------------------


class NoTiltWeights(_Strict):
    """Weights of the no-tilt MPC of reference [1] (all terms ½‖·‖²)."""

    base_velocity: NonNegativeFloat = Field(description="Tracking of the base velocity reference.")
    base_position: NonNegativeFloat = Field(description="Tracking of the base position reference.")
    cop_centring: NonNegativeFloat = Field(description="CoP relative to the base CoM, toward 0.")
    upper_body_centring: NonNegativeFloat = Field(description="Upper-body CoM over the base CoM.")
    jerk: PositiveFloat = Field(description="Regularisation of all jerks (must be > 0: strictly convex QP).")


class TiltWeights(_Strict):
    """Weights w₁, w₂, w₃ of the tilt MPC objective (22)–(24)."""

    tilt_angle: NonNegativeFloat = Field(description="w₁, on O₁ = ½‖Ψ‖².")
    tilt_rate: NonNegativeFloat = Field(description="w₂, on O₂ = ½‖Ψ̇‖².")
    jerk: PositiveFloat = Field(description="w₃, on O₃ = ½‖B⃛‖² + ½‖C⃛‖² (must be > 0).")


class LandingWeights(_Strict):
    """Weights of the landing MPC: the no-tilt MPC with its tracking terms at zero (section V-A)."""

    cop_centring: NonNegativeFloat
    upper_body_centring: NonNegativeFloat
    jerk: PositiveFloat


class NoTiltSection(_Strict):
    """Options of the no-tilt MPC."""

    weights: NoTiltWeights


class TiltSection(_Strict):
    """Options of the tilt MPC: its weights, which model it predicts with, and the nonlinear solver."""

    class Nonlinear(_Strict):
        """The SQP of the nonlinear tilt MPC (``model: nonlinear``, :mod:`toolbox.mpc.tilt_nonlinear`).

        No body inertias about the CoMs: the robot config has two point masses (as the paper and the
        reduced-model plant), so the angular momentum about the pivot is that of their motion.
        """

        sqp_iterations: int = Field(
            default=1,
            ge=1,
            le=100,
            description="SQP iterations per control period: 1 is the real-time iteration (one QP per "
            "step, warm-started from the previous solution shifted); more iterate to convergence.",
        )
        cold_start_iterations: int = Field(
            default=3,
            ge=1,
            le=100,
            description="SQP iterations of a cold start, from zero jerks and Ψ = Ψ̇ = 0: after a reset "
            "(no previous solution) or when the warm-started iterate is rejected; at least "
            "sqp_iterations are done.",
        )
        hessian: Literal["gauss_newton", "exact"] = Field(
            default="gauss_newton",
            description="'gauss_newton': the objective's constant diagonal Hessian (the objective is "
            "quadratic in the lifted variables); 'exact': the Lagrangian Hessian, regularised to keep the "
            "QPs convex (slower: ~3 ms per iteration, linear convergence).",
        )
        tolerance: float = Field(
            default=1e-8,
            gt=0.0,
            le=1e-2,
            description="The SQP stops before sqp_iterations once its primal (rad, rad/s, m/s, m/s², m) "
            "and dual infeasibilities are below this.",
        )
        integration_steps: int = Field(
            default=2, ge=1, le=20, description="RK4 sub-steps per sampling period T for ψ, ψ̇."
        )
        initial_acceleration: Literal["measured", "model"] = Field(
            default="measured",
            description="'measured': the prediction starts from the state's ψ̈₀, the difference with "
            "the model's ψ̈ fading linearly over the first sample (as the linear MPC's cubic ψ does); "
            "'model': ψ̈₀ is ignored, the model alone gives ψ̈.",
        )

    class Disturbance(_Strict):
        """The external moment about the tilt axis (the push) estimated and predicted by the tilt MPC.

        Each control period in tilt, :class:`~toolbox.control.disturbance.TiltDisturbanceObserver`
        computes the residual δ of the tilt relation (7) at the measured state (ψ, ψ̈ and the bodies'
        measured accelerations), low-pass filtered; the linear tilt MPC adds δ to the right side of
        (7) at the horizon's samples within ``hold`` and 0 after. Without it (null) the MPC predicts
        that the push has ended, however long it lasts.
        """

        hold: float = Field(
            gt=0.0,
            le=5.0,
            description="Time over which the prediction keeps the estimated disturbance, s (the samples "
            "t_k = k T ≤ hold; at least the first sample).",
        )
        filter_time_constant: NonNegativeFloat = Field(
            default=0.0,
            le=1.0,
            description="Time constant of the first-order low-pass filter of the estimate, s (0: none).",
        )
        gain: float = Field(
            default=1.0, ge=0.0, le=2.0, description="Factor applied to the estimate (1: as estimated)."
        )
        max_abs: float = Field(
            default=30.0,
            gt=0.0,
            le=1e3,
            description="Largest |δ| taken as a push, kg·m (30: a 330 N push at 0.9 m, twice the largest "
            "0.2 s push Pepper survives); a larger residual is a model failure and gives 0.",
        )
        tipping_only: bool = Field(
            default=True,
            description="Keep only residuals that tip the robot (δ < 0, a push towards the tilt); a "
            "restoring residual gives 0. On PyBullet, after a short push, the rigid body's tilt first "
            "rises and then falls faster than the two-mass model says: taken as a push backwards, that "
            "made the MPC brake and the robot fall.",
        )
        accelerations: Literal["reference", "measured"] = Field(
            default="reference",
            description="Body accelerations in the residual of (7): 'reference', those of the controller's "
            "reference motion (the MPC's state); 'measured', the plant's or estimator's.",
        )

    weights: TiltWeights
    disturbance: TiltSection.Disturbance | None = Field(
        default=None,
        description="Estimate the external moment about the tilt axis and predict it over a hold time "
        "(linear tilt model only); null (default, the paper): the MPC predicts no external force.",
    )
    upper_body_reach_toward_tilt: NonNegativeFloat | None = Field(
        default=0.0,
        description="Largest c̄ − b̄ towards the tilt direction in the tilt MPC's reach constraint (26), m; "
        "the reach away from it stays the robot's. 0 (default): the upper body may lean back, not "
        "towards the pivot; null: the robot's symmetric reach, as in the paper. With the robot's reach "
        "the MPC spends the reach on a forward upper-body acceleration (its quickest effect on ψ̈) and "
        "ends leaning 0.1 m towards the pivot, which moves the CoM 4 cm forward and halves the tilt at "
        "which gravity stops restoring; at the base velocity limit the robot then falls (Fig. 8 "
        "campaign, reduced backend: 7 of 9 rows recovered with null, 9 of 9 with 0).",
    )
    upper_body_reach_cap_delay: int = Field(
        default=0,
        ge=0,
        le=10,
        description="Samples at the start of the horizon at which upper_body_reach_toward_tilt is not "
        "applied (the robot's reach box is), so that a state whose upper body already leans towards "
        "the tilt beyond the cap does not make the tilt QP infeasible at its first samples. 0 "
        "(default, the paper's controller): the cap at every sample.",
    )
    upper_body_acceleration_limit: PositiveFloat | None = Field(
        default=None,
        description="Largest |c̄̈ − b̄̈| along the tilt direction in the tilt MPC, m/s² (a hard bound: it "
        "stays in the soft fallback); null (default, the paper): none. Without it, a falling-back state "
        "whose Ψ ≥ 0 or reach rows cannot hold makes the soft QP buy their slacks with upper-body jerks "
        "of 1e4–1e6 m/s³ (the only unbounded input), which the reference feeds back as its acceleration: "
        "measured on PyBullet, the upper body's reference velocity then reached 1e3 m/s within 0.1 s "
        "and the robot fell. Recoveries on the reduced plant use < 2 m/s².",
    )
    model: Literal["linear", "nonlinear"] = Field(
        default="linear",
        description="'linear': the paper's tilt MPC, linearised rotation (4) and relation (7), a QP; "
        "'nonlinear': the exact rotation (3), heights changing with ψ, solved by SQP.",
    )
    nonlinear: TiltSection.Nonlinear = Field(
        default_factory=lambda: TiltSection.Nonlinear(), description="Solver of model 'nonlinear'."
    )


class LandingSection(_Strict):
    """Options of the landing MPC."""

    weights: LandingWeights


class SupervisorConfig(_Strict):
    """Thresholds of the supervisor of Fig. 4 (used by the closed-loop controller)."""

    enabled: bool = Field(
        default=True,
        description="false keeps only the no-tilt MPC of reference [1] (the baseline controller).",
    )
    psi_dot_direct: PositiveFloat = Field(description="ψ̇_l: above this tilt rate go straight to tilt, rad/s.")
    psi_dot_impact_limit: PositiveFloat = Field(description="ψ̇_lim: largest safe touchdown rate, rad/s.")
    tilt_detection_angle: PositiveFloat = Field(description="ψ above which a tilt is detected, rad.")
    tilt_detection_rate: PositiveFloat = Field(description="ψ̇ above which a tilt is detected, rad/s.")
    landed_angle: PositiveFloat = Field(description="ψ below which the base counts as on three wheels, rad.")
    settle_time: NonNegativeFloat = Field(
        description="Time on three wheels before landing returns to no tilt, s."
    )
    fallen_angle: PositiveFloat = Field(
        le=math.pi / 2,
        description="ψ beyond which the robot is declared fallen, rad (> tilt_detection_angle, ≤ π/2; "
        "``fallen_criterion: angle``)."
    )
    fallen_criterion: Literal["angle", "region"] = Field(
        default="angle",
        description="'angle' (default, the paper's controller): fallen when ψ > fallen_angle. 'region': "
        "fallen when the tilt state (ψ, ψ̇) stays outside the recoverable region of its axis "
        "(ψ̇ > ψ̇_max(ψ) + fallen_rate_margin) for fallen_confirm_time; the region is the file of "
        "fallen_region for that axis, else the closed-form outer bound of "
        "toolbox.control.recovery_bound (fallen_angle is then not used).",
    )
    fallen_region: dict[Literal["front", "left", "right"], str] | None = Field(
        default=None,
        description="fallen_criterion 'region': precomputed viability region files (JSON of toolbox "
        "viability) by axis; a relative path is taken from the current directory, else from the "
        "project root. Axes not listed use the closed-form outer bound.",
    )
    fallen_rate_margin: NonNegativeFloat = Field(
        default=0.2, description="rad/s added to the region's ψ̇_max before declaring fallen."
    )
    fallen_confirm_time: NonNegativeFloat = Field(
        default=0.1,
        description="s the state must stay outside the region before fallen is declared (impacts and "
        "flight phases of a rigid body give rate peaks of a few control periods).",
    )
    external_force_margin: float | None = Field(
        default=2.0,
        ge=0.0,
        description="rad/s²: from no_tilt, a safe landing is not concluded while the measured ψ̈ exceeds "
        "the estimator's gravity-only tilt acceleration by more than this (a push still acts); null "
        "disables the check.",
    )
    tilt_exit_rate: float | None = Field(
        default=None,
        gt=0.0,
        le=100.0,
        description="rad/s: tilt goes to landing only once ψ̇ ≤ this (and the touchdown predicted "
        "safe); null (default, the paper): psi_dot_direct. Lower than psi_dot_direct, the tilt MPC keeps "
        "the robot until the tilt has nearly stopped rising (a long push may still act).",
    )
    tilt_push_margin: float | None = Field(
        default=None,
        gt=0.0,
        le=1e3,
        description="rad/s²: from no_tilt or landing, a detected tilt whose measured ψ̈ exceeds the "
        "estimator's gravity-only tilt acceleration by more than this goes to tilt at once (a push strong "
        "enough to tip the robot still acts; the impact prediction assumes it has ended); null (default, "
        "the paper): not checked.",
    )
    tilt_exit_push: float | None = Field(
        default=None,
        gt=0.0,
        le=100.0,
        description="kg·m: tilt does not hand over to landing while the tilt MPC's push estimate δ "
        "(tilt.disturbance, the last tilt period's value; a push F at height z gives −F z / g) is below "
        "−tilt_exit_push, i.e. while a push tipping the robot further is still estimated to act; needs "
        "tilt.disturbance; null (default, the paper): not checked.",
    )
    impact_estimator: Literal["paper", "exact_rotation"] = Field(
        default="paper", description="'paper': (28)–(31); 'exact_rotation': from the exact model (3)."
    )

    @property
    def exit_rate(self) -> float:
        """ψ̇ (rad/s) above which tilt does not hand over to landing: tilt_exit_rate, or psi_dot_direct."""
        return self.psi_dot_direct if self.tilt_exit_rate is None else self.tilt_exit_rate

    @model_validator(mode="after")
    def _angles_ordered(self) -> SupervisorConfig:
        if self.fallen_angle <= self.tilt_detection_angle:
            raise ValueError(
                f"supervisor.fallen_angle = {self.fallen_angle} rad must be > tilt_detection_angle = "
                f"{self.tilt_detection_angle} rad"
            )
        if self.landed_angle >= self.tilt_detection_angle:
            raise ValueError(
                f"supervisor.landed_angle = {self.landed_angle} rad must be < tilt_detection_angle = "
                f"{self.tilt_detection_angle} rad"
            )
        if self.tilt_exit_rate is not None and self.tilt_exit_rate > self.psi_dot_direct:
            raise ValueError(
                f"supervisor.tilt_exit_rate = {self.tilt_exit_rate} rad/s must be ≤ psi_dot_direct = "
                f"{self.psi_dot_direct} rad/s (landing would re-enter tilt at once)"
            )
        return self

    @model_validator(mode="after")
    def _region_only(self) -> SupervisorConfig:
        if self.fallen_region is not None and self.fallen_criterion != "region":
            raise ValueError("fallen_region is only used with fallen_criterion 'region'")
        return self


class SolverConfig(_Strict):
    """QP solver and its tolerances."""

    backend: Literal["daqp", "clarabel", "qpoases"] = Field(
        default="daqp",
        description="'daqp' (dual active set through CasADi, the fast default), 'clarabel' (interior "
        "point, called directly, the reference), 'qpoases' (active set through CasADi, a cross-check).",
    )
    primal_tolerance: float = Field(
        default=1e-9, gt=0.0, le=1e-3, description="Primal feasibility tolerance."
    )
    dual_tolerance: float = Field(default=1e-12, gt=0.0, le=1e-3, description="Dual feasibility tolerance.")
    max_iterations: int = Field(default=1000, ge=10, le=100000, description="Iteration limit per solve.")
    feasibility_check: float = Field(
        default=1e-6,
        gt=0.0,
        le=1e-2,
        description="Largest constraint violation (constraint units) accepted from any backend before "
        "the solve is treated as failed.",
    )
    soft_constraint_weight: float = Field(
        default=1e6,
        gt=0.0,
        le=1e12,
        description="Weight of the squared slacks of the soft fallback problem (CoP, reach and Ψ ≥ 0 "
        "constraints); a linear term of the same weight makes the relaxation exact when feasible.",
    )
    max_condition_number: float = Field(
        default=1e9,
        gt=1.0,
        le=1e15,
        description="Largest accepted condition number of the tilt matrix of (16); larger (N, T) pairs "
        "are refused because its inverse amplifies rounding errors. Values above 3e7 have no effect: the "
        "tilt MPC refuses such pairs anyway (toolbox.model.prediction.TILT_CONDITION_LIMIT, the measured "
        "limit of double precision for the tilt QP).",
    )


class CommandSection(_Strict):
    """How the first period of a plan becomes the velocity command (the wheels' velocity loop)."""

    base_velocity_time_constant: float = Field(
        default=0.0,
        ge=0.0,
        le=1.0,
        allow_inf_nan=False,
        description="τ of the wheels' velocity loop the base command compensates, s. 0 (default, the "
        "paper's controller): the command is the planned velocity, so a loop of time constant τ realises "
        "only 1 − e^(−dt/τ) of each period's planned change (63 % for τ = resolve_period). > 0: the "
        "command inverts the loop b̄̈ = clip((v_cmd − b̄̇)/τ, ±base_acceleration) over one period "
        "(toolbox.control.lag), so that the planned velocity is reached at the end of the period. "
        "The reduced plant's loop has τ 0.02 s, PyBullet's PI wheel loop about 0.019 s.",
    )
    tilt_acceleration: Literal["first_jerk", "first_sample"] = Field(
        default="first_jerk",
        description="How the tilt plan's first period is applied along the tilt direction. 'first_jerk' "
        "(default, the paper's): the reference integrates the plan's first jerk over the period, so its "
        "acceleration only ramps toward the plan's acceleration at the first sample t + T (from 0 to "
        "the 4 m/s² limit in 0.1 s at T = 0.1 s, re-planned every period: the closed loop reaches the "
        "limit after ~0.4 s). 'first_sample': the reference takes the plan's acceleration at its first "
        "sample at once and holds it over the period (the wheels' velocity loop can step the base "
        "acceleration; the plan's jerk pieces of length T cannot). No-tilt and landing are unchanged.",
    )
    upper_body_source: Literal["measured", "reference"] = Field(
        default="measured",
        description="The upper-body state the MPCs start from. 'measured' (default, the paper's "
        "controller): the measured c̄ (position, velocity). 'reference': the measured base plus the "
        "controller's own reference offset c̄ − b̄ (position and velocity, world frame), i.e. where the "
        "upper body was commanded relative to the base. A compliant joint loop then no longer makes the "
        "hard QPs infeasible: on PyBullet a side push bends the hips (HipRoll, 10 N·m) and the measured "
        "offset leaves the ±0.06 m reach box at 0.3 m/s, which made nearly every landing QP 'soft'. On a "
        "plant whose upper body follows its command both are about the same.",
    )


class ControllerConfig(_Strict):
    """Horizon, periods, weights, supervisor thresholds and solver of the MPC controller."""

    horizon: int = Field(ge=2, le=100, description="N, number of samples in the horizon.")
    sampling_period: float = Field(gt=0.0, le=2.0, description="T, sampling period of the MPC, s.")
    resolve_period: float = Field(
        gt=0.0, le=1.0, description="Control period: the MPC is re-solved this often, s (≤ T)."
    )
    no_tilt: NoTiltSection
    tilt: TiltSection
    landing: LandingSection
    supervisor: SupervisorConfig
    solver: SolverConfig = Field(default_factory=SolverConfig)
    command: CommandSection = Field(
        default_factory=CommandSection, description="The velocity command of each period."
    )

    @model_validator(mode="after")
    def _periods(self) -> ControllerConfig:
        if self.resolve_period > self.sampling_period:
            raise ValueError(
                f"resolve_period = {self.resolve_period} s must be ≤ sampling_period = "
                f"{self.sampling_period} s"
            )
        ratio = self.sampling_period / self.resolve_period
        if abs(ratio - round(ratio)) > PERIOD_RATIO_TOLERANCE * ratio:
            lower = self.sampling_period / math.ceil(ratio)
            raise ValueError(
                f"resolve_period = {self.resolve_period} s must divide sampling_period = "
                f"{self.sampling_period} s (ratio {ratio:.6g}, not a whole number): the MPC's samples must "
                f"fall on control periods; e.g. resolve_period = {lower:.6g} s"
            )
        if self.tilt.upper_body_acceleration_limit is not None and self.tilt.model != "linear":
            raise ValueError(
                "tilt.upper_body_acceleration_limit is implemented for tilt.model 'linear' only; set it to "
                "null or the model to 'linear'"
            )
        if self.tilt.disturbance is not None and self.tilt.model != "linear":
            raise ValueError(
                "tilt.disturbance is implemented for tilt.model 'linear' only; set it to null or the model "
                "to 'linear'"
            )
        if self.supervisor.tilt_exit_push is not None and self.tilt.disturbance is None:
            raise ValueError(
                "supervisor.tilt_exit_push needs the push estimate tilt.disturbance (set it, or set "
                "tilt_exit_push to null)"
            )
        return self


# --------------------------------------------------------------------------------------------------
# Loading
# --------------------------------------------------------------------------------------------------


class _UniqueKeyLoader(yaml.SafeLoader):
    """The safe YAML loader with two changes: a key repeated in one mapping is an error (the plain
    loader keeps the last value silently), and ``1e-5`` is a float (YAML 1.1 wants ``1.0e-5``; the
    plain loader reads ``1e-5`` as a string)."""


def _construct_unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            first = seen.get(key)
        except TypeError:  # an unhashable key: the plain constructor reports it
            continue
        if first is not None:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (first at line {first + 1})", key_node.start_mark
            )
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping)
_EXPONENT_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")
_UniqueKeyLoader.add_implicit_resolver("tag:yaml.org,2002:float", _EXPONENT_FLOAT, list("-+0123456789"))


def _exponent_floats(data: Any) -> Any:
    """``data`` with the strings a YAML 1.1 loader left for ``1e-5`` or ``1.0e6`` made floats."""
    if isinstance(data, str):
        return float(data.replace("_", "")) if _EXPONENT_FLOAT.match(data) else data
    if isinstance(data, dict):
        return {k: _exponent_floats(v) for k, v in data.items()}
    if isinstance(data, list | tuple):
        return [_exponent_floats(v) for v in data]
    return data


MAX_EXPANDED_NODES = 1_000_000
"""Most values (counted with repetition) a YAML file may expand to through its aliases."""
MAX_DEPTH = 100
"""Deepest nesting of mappings and lists in a YAML file."""


def _alias_problem(data: Any) -> str | None:
    """Why ``data`` (as read from YAML) cannot be a config: an alias that contains itself (a cycle) or
    that expands beyond :data:`MAX_EXPANDED_NODES` values; None if it is fine. Stops early."""
    count = 0
    stack: list[tuple[Any, int]] = [(data, 0)]
    while stack:
        node, depth = stack.pop()
        count += 1
        if count > MAX_EXPANDED_NODES:
            return f"expands to more than {MAX_EXPANDED_NODES} values through YAML aliases"
        if depth > MAX_DEPTH:
            return f"nested deeper than {MAX_DEPTH} levels (or a YAML alias contains itself)"
        if isinstance(node, dict):
            stack.extend((v, depth + 1) for v in node.values())
        elif isinstance(node, list):
            stack.extend((v, depth + 1) for v in node)
    return None


def read_yaml(path: str | Path, what: str = "config file") -> dict[str, Any]:
    """A YAML mapping from ``path``; :class:`ConfigError` in one line if the file is missing, is not
    UTF-8 text, is not YAML, repeats a key in one mapping, or is not a mapping (``what`` names the
    file in the message)."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{p}: is a folder, not a {what}")
    if not p.is_file():
        raise ConfigError(f"{p}: {what} not found")
    try:
        text = p.read_bytes().decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(
            f"{p}: not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})"
        ) from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read the {what} ({exc.strerror})") from None
    cached = _PARSED.get(text)
    if cached is not None:  # the same bytes as a file read before: a copy of what they gave
        return copy.deepcopy(cached)
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 (a SafeLoader subclass)
    except RecursionError:
        raise ConfigError(f"{p}: nested deeper than {MAX_DEPTH} levels") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None)
        detail = f": {problem}" if problem and problem.startswith("duplicate key") else ""
        raise ConfigError(f"{p}: not valid YAML{where}{detail}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{p}: top level must be a mapping of keys to values")
    problem = _alias_problem(data)
    if problem is not None:
        raise ConfigError(f"{p}: {problem}")
    if len(_PARSED) >= _PARSED_KEPT:
        _PARSED.pop(next(iter(_PARSED)))
    _PARSED[text] = copy.deepcopy(data)
    return data


_PARSED: dict[str, dict[str, Any]] = {}
"""Valid YAML mappings by the text they were parsed from: a campaign of a thousand runs reads the same
robot and controller files a thousand times, and parsing is ~50 ms a file. Keyed by content, so an edited
file is parsed again."""
_PARSED_KEPT = 64


def validate_strict(model: type[BaseModel], data: Any) -> Any:
    """``model`` validated from ``data`` (what a YAML or JSON file gave) with strict types: a boolean or
    a string where a number is expected is an error (lax validation reads ``true`` as 1.0 and ``"3"``
    as 3.0), an integer field refuses 3.5, and, with the sections' ``allow_inf_nan=False``, NaN and
    ±inf are refused with the field's path. Raises :class:`pydantic.ValidationError`.

    The data goes through JSON so that lists validate as tuples (strict Python validation wants real
    tuples); values JSON cannot hold (a YAML date) become strings, which then fail where a number is
    expected. The one string accepted as a number is an exponent literal such as ``1.0e6``, which
    ``yaml.safe_load`` (YAML 1.1) leaves as a string."""
    text = json.dumps(_exponent_floats(data), allow_nan=True, default=str)
    return model.model_validate_json(text, strict=True)


def edge_distances_from_wheels(data: dict[str, Any]) -> dict[str, Any]:
    """A copy of robot config ``data`` whose tilt axes' ``d`` are derived from its wheel positions
    (the distance of each edge's line to the origin), e.g. after wheel positions were overridden.
    Data that does not have the expected shape is returned unchanged (validation reports it)."""
    import copy

    out = copy.deepcopy(data)
    try:
        pos = out["wheels"]["positions"]
        for axis in out["tilt_axes"].values():
            (x1, y1), (x2, y2) = (pos[w] for w in axis["wheels"])
            axis["d"] = round(abs(x1 * y2 - x2 * y1) / math.hypot(x2 - x1, y2 - y1), 6)
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return data
    return out


def parse_robot(data: dict[str, Any], source: str = "robot config") -> RobotConfig:
    """Validate a robot config given as a dict (strict types, see :func:`validate_strict`)."""
    try:
        return validate_strict(RobotConfig, data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(source, err)) from None


def parse_controller(data: dict[str, Any], source: str = "controller config") -> ControllerConfig:
    """Validate a controller config given as a dict (strict types, see :func:`validate_strict`)."""
    try:
        return validate_strict(ControllerConfig, data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(source, err)) from None


def load_robot(path: str | Path) -> RobotConfig:
    """Load and validate ``configs/robots/*.yaml``."""
    return parse_robot(read_yaml(path), str(path))


def load_controller(path: str | Path) -> ControllerConfig:
    """Load and validate ``configs/controllers/*.yaml``."""
    return parse_controller(read_yaml(path), str(path))
