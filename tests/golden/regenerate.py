"""Regenerate the golden closed-loop reference (run on purpose only, after a reviewed change):

python tests/golden/regenerate.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import load_scenario

HERE = Path(__file__).resolve().parent
KEYS = ("psi", "psi_dot", "state", "command_base_velocity", "command_upper_body_velocity", "b", "c")
STEPS = 60  # 1.2 s: the push, the lift-off, tilt and landing


def golden_run() -> dict[str, np.ndarray]:
    scenario = load_scenario(HERE.parents[1] / "scenarios" / "medium_push.yaml")
    log = run_scenario(scenario, backend="reduced").log
    return {k: log[k][:STEPS] for k in KEYS}


if __name__ == "__main__":
    np.savez(HERE / "medium_push_reduced.npz", **golden_run())
    print(f"wrote {HERE / 'medium_push_reduced.npz'}")
