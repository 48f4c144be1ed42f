"""Scenario files (``scenarios/*.yaml``): which robot and controller, which backend, which pushes.

A scenario is validated like the configs (unknown keys, wrong types, out-of-range values: one line
naming the field and the range). Paths to the robot and controller configs are relative to the
scenario file. Example::

    name: medium_push
    robot: ../configs/robots/pepper.yaml
    controller: ../configs/controllers/paper.yaml
    controller_overrides: {}          # deep-merged into the controller config
    backend: reduced                  # reduced | pybullet
    duration: 3.0                     # s
    initial: {base_velocity: [0.0, 0.0], yaw: 0.0}
    reference: {base_velocity: [0.0, 0.0], yaw_rate: 0.0}
    pushes:
      - {force: [45.0, 0.0, 0.0], height: 0.9, start: 0.2, duration: 0.2, profile: half_sine}

Forces are in the world frame (N), heights above the ground (m), times in s.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from pydantic import Field, ValidationError, field_validator, model_validator

from toolbox.control.recovery_bound import region_bound
from toolbox.exceptions import ConfigError, ModelError
from toolbox.experiments.campaign_spec import CampaignSpec
from toolbox.experiments.plant_spec import PlantSpec
from toolbox.model.config import (
    AXIS_NAMES,
    PERIOD_RATIO_TOLERANCE,
    ControllerConfig,
    RobotConfig,
    _format_validation_error,
    edge_distances_from_wheels,
    load_robot,
    parse_controller,
    parse_robot,
    read_yaml,
    validate_strict,
)
from toolbox.model.prediction import check_sampling_period, tilt_prediction
from toolbox.model.robot import Robot
from toolbox.model.strict import Strict as _Strict
from toolbox.plants.base import Push
from toolbox.plants.registry import plant_names

BACKEND_NAMES: tuple[str, ...] = plant_names()
"""The backends a scenario may name (the registered plants, :mod:`toolbox.plants.registry`)."""

Speed = Annotated[float, Field(ge=-20.0, le=20.0)]
"""A velocity component, m/s: finite and at most 20 m/s in magnitude."""


class InitialSpec(_Strict):
    """State at t = 0: standing on three wheels at the origin."""

    base_velocity: tuple[Speed, Speed] = Field(
        default=(0.0, 0.0), description="(vx, vy), world frame, m/s; each in [-20, 20]."
    )
    yaw: float = Field(default=0.0, ge=-100.0, le=100.0, description="Heading, rad (finite, |yaw| ≤ 100).")


class ReferenceSpec(_Strict):
    """References of the no-tilt MPC over the whole run."""

    base_velocity: tuple[Speed, Speed] = Field(
        default=(0.0, 0.0), description="(vx, vy), world frame, m/s; each in [-20, 20]."
    )
    yaw_rate: float = Field(default=0.0, ge=-5.0, le=5.0, description="Yaw rate, rad/s.")


class ScenarioSpec(_Strict):
    """A scenario file, validated."""

    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$", description="Name; default output folder.")
    description: str = Field(default="", description="Free text, shown in reports.")
    robot: str = Field(description="Robot config, path relative to the scenario file.")
    controller: str = Field(description="Controller config, path relative to the scenario file.")
    controller_overrides: dict[str, Any] = Field(
        default_factory=dict, description="Deep-merged into the controller config before validation."
    )
    backend: str = Field(
        default="reduced", description="Simulation backend: a registered plant (toolbox.plants.registry)."
    )
    duration: float = Field(gt=0.0, le=600.0, description="Simulated time, s.")
    initial: InitialSpec = Field(default_factory=InitialSpec)
    reference: ReferenceSpec = Field(default_factory=ReferenceSpec)
    pushes: list[Push] = Field(default_factory=list, description="External pushes.")
    plant: PlantSpec = Field(
        default_factory=PlantSpec,
        description="How the simulated robot differs from the controller's model (see "
        "toolbox.experiments.plant_spec): robot_overrides, control_delay, per-backend options.",
    )
    campaign: CampaignSpec | None = Field(
        default=None,
        description="Many runs of this scenario (see toolbox.experiments.campaign); null for one run.",
    )

    @field_validator("backend")
    @classmethod
    def _registered_backend(cls, name: str) -> str:
        names = plant_names()  # at validation time: a plant registered after import is accepted
        if name not in names:
            raise ValueError(f"must be one of {list(names)} (the registered plants), got {name!r}")
        return name

    @model_validator(mode="after")
    def _plant_fits_backend(self) -> ScenarioSpec:
        if self.backend == "pybullet":
            try:
                self.plant.check_pybullet_overrides()
            except ConfigError as exc:
                raise ValueError(str(exc)) from None
        return self

    @model_validator(mode="after")
    def _pushes_inside_run(self) -> ScenarioSpec:
        for i, p in enumerate(self.pushes):
            if p.start >= self.duration:
                raise ValueError(f"pushes.{i}.start = {p.start} s must be < duration = {self.duration} s")
        return self


@dataclass(frozen=True)
class Scenario:
    """A loaded scenario with its configs resolved and validated (``data``: the file as read)."""

    spec: ScenarioSpec
    path: Path
    robot_config: RobotConfig
    controller_config: ControllerConfig
    data: dict[str, Any] | None = None
    plant_robot_config: RobotConfig | None = None
    """The plant's robot when ``plant.robot_overrides`` make it differ from the controller's model."""

    @property
    def simulated_robot_config(self) -> RobotConfig:
        """The robot config the plant simulates (``robot_config`` unless overridden for the plant)."""
        return self.plant_robot_config if self.plant_robot_config is not None else self.robot_config

    @property
    def name(self) -> str:
        return self.spec.name


def deep_merge(base: dict[str, Any], overrides: dict[str, Any]) -> dict[str, Any]:
    """A copy of ``base`` with ``overrides`` merged in (nested dicts merged, other values replaced)."""
    out = copy.deepcopy(base)
    for k, v in overrides.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = deep_merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def parse_scenario(data: dict[str, Any], path: Path) -> Scenario:
    """Validate a scenario dict read from ``path`` and load the configs it names."""
    source = str(path)
    try:
        spec = validate_strict(ScenarioSpec, data)
    except ValidationError as err:
        raise ConfigError(_format_validation_error(source, err)) from None
    folder = path.parent
    robot_path = (folder / spec.robot).resolve()
    ctrl_path = (folder / spec.controller).resolve()
    for field, p in (("robot", robot_path), ("controller", ctrl_path)):
        if not p.is_file():
            raise ConfigError(f"{source}: field '{field}': config file not found: {p}")
    robot_config = load_robot(robot_path)
    ctrl_data = deep_merge(read_yaml(ctrl_path), spec.controller_overrides)
    where = f"{ctrl_path} with the overrides of {source}" if spec.controller_overrides else str(ctrl_path)
    controller_config = parse_controller(ctrl_data, where)
    if spec.duration < controller_config.resolve_period * (1 - PERIOD_RATIO_TOLERANCE):
        raise ConfigError(
            f"{source}: field 'duration': {spec.duration} s is shorter than one control period "
            f"(resolve_period = {controller_config.resolve_period} s of {where}); it must be ≥ that period"
        )
    check_mpc_design(robot_config, controller_config, where)
    plant_robot = None
    if spec.plant.robot_overrides:
        plant_data = deep_merge(read_yaml(robot_path), spec.plant.robot_overrides)
        if "wheels" in spec.plant.robot_overrides and "tilt_axes" not in spec.plant.robot_overrides:
            plant_data = edge_distances_from_wheels(plant_data)  # moved wheels move the edges
        plant_robot = parse_robot(plant_data, f"{robot_path} with plant.robot_overrides of {source}")
    return Scenario(spec, path, robot_config, controller_config, data, plant_robot)


def check_mpc_design(robot_config: RobotConfig, ctrl: ControllerConfig, where: str) -> None:
    """Refuse, at load time, the designs the tilt MPC would refuse when it is built, where that can be
    decided cheaply (milliseconds, no QP condensed): a sampling period within 5 % of T_crit (18), and,
    for the linear tilt model, a tilt matrix of (16) whose condition number exceeds
    ``solver.max_condition_number`` or :data:`~toolbox.model.prediction.TILT_CONDITION_LIMIT` on any
    axis. Without the supervisor no tilt MPC is built and nothing is checked. The QP Hessian's own limit
    (:data:`~toolbox.qp.definition.HESSIAN_CONDITION_LIMIT`) needs the condensed QP (seconds to tens
    of seconds) and is left to the build. The region files of ``supervisor.fallen_region`` are read and
    checked against the robot and limits as the controller will. ConfigError names ``where`` (the
    controller config)."""
    if not ctrl.supervisor.enabled:
        return
    robot = Robot(robot_config)
    try:
        for axis, region in (ctrl.supervisor.fallen_region or {}).items():
            region_bound(region, robot, ctrl, axis)  # exists, is a region of this robot and axis (ms)
        check_sampling_period(robot.params, ctrl.sampling_period)
        if ctrl.tilt.model == "linear":
            for axis in AXIS_NAMES:
                tilt_prediction(
                    robot.params,
                    robot.axis(axis).d,
                    ctrl.horizon,
                    ctrl.sampling_period,
                    ctrl.solver.max_condition_number,
                )
    except (ModelError, ConfigError) as exc:
        raise ConfigError(f"{where}: {exc}") from None


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate ``path``; raises :class:`~toolbox.exceptions.ConfigError` with one line."""
    p = Path(path)
    return parse_scenario(read_yaml(p), p)


_MPC_CACHE: dict[str, Any] = {}  # per worker process: MPCs condensed once per configuration


def mpcs_for(scenario, backend_mpc: str | None = None):
    """The MPCs of a scenario's robot and controller config, condensed once per process and config."""
    from toolbox.control.controller import build_mpcs
    from toolbox.model.robot import Robot

    key = scenario.robot_config.model_dump_json() + scenario.controller_config.model_dump_json()
    if key not in _MPC_CACHE:
        _MPC_CACHE[key] = build_mpcs(Robot(scenario.robot_config), scenario.controller_config, backend_mpc)
    return _MPC_CACHE[key]


def with_push_force(
    data: dict[str, Any], push: int, magnitude: float, duration: float | None
) -> dict[str, Any]:
    """A copy of the scenario data ``data`` whose push ``push`` has the force magnitude ``magnitude`` (N,
    same direction) and, if given, the run ``duration`` (s)."""
    d = copy.deepcopy(data)
    pushes = d.get("pushes") or []
    if push >= len(pushes):
        raise ConfigError(f"calibrate.push = {push}: the scenario has {len(pushes)} push(es)")
    f = [float(v) for v in pushes[push]["force"]]
    norm = math.sqrt(sum(v * v for v in f))
    if norm == 0.0:
        raise ConfigError(f"calibrate.push = {push}: the push force must give a direction (non-zero)")
    pushes[push]["force"] = [v / norm * magnitude for v in f]
    if duration is not None:
        d["duration"] = duration
    return d
