"""Symbolic motion over the horizon, shared by the three MPCs.

:class:`AxisMotion` is the prediction (9)–(11) of one CoM along one axis driven by N jerk symbols;
the MPC modules combine these into objectives and constraints. Nothing here depends on the mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from toolbox.model.prediction import PredictionMatrices

if TYPE_CHECKING:
    from toolbox.model.config import ControllerConfig
    from toolbox.model.robot import Robot


@dataclass
class AxisMotion:
    """Position, velocity and acceleration at samples 1..N of one CoM along one axis (SX, N × 1)."""

    jerk: ca.SX
    pos: ca.SX
    vel: ca.SX
    acc: ca.SX

    @classmethod
    def predict(cls, pm: PredictionMatrices, jerk: ca.SX, x0: ca.SX) -> AxisMotion:
        """``X = U @ jerk + S @ x0`` for position, velocity and acceleration (equations (9)–(11))."""
        return cls(
            jerk=jerk,
            pos=ca.mtimes(ca.DM(pm.U_pos), jerk) + ca.mtimes(ca.DM(pm.S_pos), x0),
            vel=ca.mtimes(ca.DM(pm.U_vel), jerk) + ca.mtimes(ca.DM(pm.S_vel), x0),
            acc=ca.mtimes(ca.DM(pm.U_acc), jerk) + ca.mtimes(ca.DM(pm.S_acc), x0),
        )


def sample_times(N: int, T: float) -> np.ndarray:
    """Times of samples 1..N after the measurement, s."""
    return T * np.arange(1, N + 1)


def rotate_to_frame(angle, x, y):
    """Components along a frame rotated by ``angle`` (rad) of the world vector (x, y)."""
    c, s = ca.cos(angle), ca.sin(angle)
    return c * x + s * y, -s * x + c * y


def rotate_from_frame(angle, u, v):
    """World components of the vector (u, v) given in a frame rotated by ``angle``."""
    c, s = ca.cos(angle), ca.sin(angle)
    return c * u - s * v, s * u + c * v


def tilt_reach_bounds(robot: Robot, ctrl: ControllerConfig, axis: str) -> tuple[float, float]:
    """Bounds of ``c̄ − b̄`` along the tilt direction in the tilt MPCs' reach constraint (26), m.

    Away from the tilt direction: the robot's reach box along it; towards it: the smaller of that and
    ``ctrl.tilt.upper_body_reach_toward_tilt`` (``None``: the robot's reach, symmetric as in the paper).
    Shared by the linear (:mod:`toolbox.mpc.tilt`) and the nonlinear (:mod:`toolbox.mpc.tilt_nonlinear`)
    tilt MPCs.
    """
    k_n = robot.reach_along(robot.axis(axis).normal)
    toward = ctrl.tilt.upper_body_reach_toward_tilt
    return -k_n, k_n if toward is None else min(k_n, float(toward))


def tilt_reach_upper(robot: Robot, ctrl: ControllerConfig, axis: str) -> np.ndarray:
    """Upper bound of ``c̄ − b̄`` along the tilt direction at each of the N samples of the tilt MPCs'
    reach constraint (26), m: the robot's reach along it at the first
    ``ctrl.tilt.upper_body_reach_cap_delay`` samples, the bound of :func:`tilt_reach_bounds` after."""
    k_n = robot.reach_along(robot.axis(axis).normal)
    hi = np.full(ctrl.horizon, tilt_reach_bounds(robot, ctrl, axis)[1])
    hi[: ctrl.tilt.upper_body_reach_cap_delay] = k_n
    return hi
