"""Utility, not part of the control pipeline: random measured states near those the robot meets.

Used by the tests (``tests/test_mpc.py``, ``tests/test_backends.py``) and ``benchmarks/bench_mpc.py`` to
exercise an MPC on many states; nothing in the controller, the plants or the export imports it. World
frame, SI units; the states are :class:`~toolbox.mpc.state.MpcState` and
:class:`~toolbox.mpc.state.References` as the MPCs take them. Deterministic for a given generator.
"""

from __future__ import annotations

import numpy as np

from toolbox.mpc.state import MpcState, References

__all__ = ["random_state"]


def random_state(rng: np.random.Generator, mode: str) -> tuple[MpcState, References]:
    """A state with the base anywhere within ±1 m, the upper body within a few cm of it, moderate
    velocities and accelerations, any yaw; for ``mode == 'tilt'`` a tilt ψ ∈ [0, 0.2] rad,
    ψ̇ ∈ [−0.5, 1.2] rad/s, ψ̈ ∈ [−2, 2] rad/s². Not every such state is feasible for every MPC.

    Args:
        rng: the generator the numbers are drawn from (``numpy.random.default_rng(seed)``).
        mode: 'no_tilt', 'tilt' or 'landing' (only 'tilt' draws a tilt).
    """
    b = np.zeros((2, 3))
    b[:, 0] = rng.uniform(-1, 1, 2)
    b[:, 1] = rng.uniform(-0.5, 0.5, 2)
    b[:, 2] = rng.uniform(-0.5, 0.5, 2)
    c = b.copy()
    c[:, 0] += rng.uniform(-0.04, 0.04, 2)
    c[:, 1] += rng.uniform(-0.2, 0.2, 2)
    c[:, 2] = rng.uniform(-0.5, 0.5, 2)
    psi = (
        [rng.uniform(0, 0.2), rng.uniform(-0.5, 1.2), rng.uniform(-2, 2)]
        if mode == "tilt"
        else [0.0, 0.0, 0.0]
    )
    state = MpcState(b=b, c=c, psi=psi, yaw=rng.uniform(-np.pi, np.pi), yaw_rate=rng.uniform(-1, 1))
    return state, References(base_velocity=rng.uniform(-0.8, 0.8, 2))
