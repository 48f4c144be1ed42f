"""The one fallback chain of every MPC: the hard problem, its soft version, the previous plan shifted by
one sample, zero jerks.

An MPC (:class:`~toolbox.mpc.solve_mpc.Mpc`, :class:`~toolbox.mpc.tilt_nonlinear.NonlinearTiltMpc`)
gives :meth:`FallbackChain.decide` its two solver attempts as callables, tried in order and only as far
as needed; each returns its decision vector (jerk sequences, m/s³, each of length N, stacked) or None
when it was not accepted. The chain remembers the decision it returned, for the ``previous_plan``
fallback of the next solve. The exported C runs the same decisions (``templates/mpc.c.in``,
``templates/nonlinear.c.in``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np

Fallback = Literal["none", "soft", "previous_plan", "zero_jerk"]
FALLBACKS: tuple[str, ...] = ("none", "soft", "previous_plan", "zero_jerk")
"""The values of :attr:`toolbox.mpc.plan.Plan.fallback`, in the order they are tried."""


def shift_sequences(x: np.ndarray, horizon: int) -> np.ndarray:
    """Each length-``horizon`` jerk sequence of ``x`` advanced by one sample, a zero jerk appended."""
    seqs = x.reshape(-1, horizon)
    return np.hstack([seqs[:, 1:], np.zeros((seqs.shape[0], 1))]).ravel()


class FallbackChain:
    """The fallback decisions of one MPC and its previous plan.

    Args:
        n_decision: length of the decision vector (the jerk sequences), > 0.
        horizon: samples N of each sequence (``n_decision`` is a multiple of it).
    """

    def __init__(self, n_decision: int, horizon: int):
        if horizon < 1 or n_decision < 1 or n_decision % horizon:
            raise ValueError(
                f"n_decision ({n_decision}) must be a positive multiple of horizon ({horizon})"
            )
        self.n_decision, self.horizon = int(n_decision), int(horizon)
        self.previous: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous plan."""
        self.previous = None

    def decide(
        self,
        hard: Callable[[], np.ndarray | None],
        soft: Callable[[], np.ndarray | None],
    ) -> tuple[np.ndarray, Fallback]:
        """The decision and which fallback gave it: ``hard()`` if accepted ('none'), else ``soft()``
        ('soft', called only then), else the previous plan shifted ('previous_plan'), else zero jerks
        ('zero_jerk'). The result is remembered as the previous plan (a copy)."""
        x = hard()
        fallback: Fallback = "none"
        if x is None:
            x, fallback = soft(), "soft"
        if x is None:
            if self.previous is not None:
                x, fallback = shift_sequences(self.previous, self.horizon), "previous_plan"
            else:
                x, fallback = np.zeros(self.n_decision), "zero_jerk"
        self.previous = x.copy()
        return x, fallback

    def zero_jerk(self) -> tuple[np.ndarray, Fallback]:
        """Zero jerks, replacing what :meth:`decide` returned (e.g. when the plan it gives is not
        finite); remembered as the previous plan."""
        x = np.zeros(self.n_decision)
        self.previous = x.copy()
        return x, "zero_jerk"
