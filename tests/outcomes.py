"""Small helpers shared by the closed-loop tests: the supervisor states visited and finiteness of a log."""

from __future__ import annotations

import numpy as np


def visited_states(summary: dict) -> list[str]:
    """Supervisor states of a run's summary, in order."""
    return [x["state"] for x in summary["states"]]


def log_is_finite(log: dict[str, np.ndarray]) -> bool:
    """Every logged number finite (the impact estimate is NaN by design when there is none)."""
    return all(np.all(np.isfinite(v)) for k, v in log.items() if k != "impact_rate_estimate")
