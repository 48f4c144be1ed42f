"""Closed-loop golden test: the first 1.2 s of the medium push against a stored reference.

The reference is regenerated only on purpose (``python tests/golden/regenerate.py``) after a reviewed
change of behaviour; any other change of the loop (models, MPCs, solver, supervisor, plant) fails here.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .golden.regenerate import STEPS, golden_run

REFERENCE = Path(__file__).resolve().parent / "golden" / "medium_push_reduced.npz"


def test_medium_push_matches_the_stored_closed_loop():
    ref = np.load(REFERENCE)
    now = golden_run()
    assert now["psi"].shape[0] == STEPS
    assert np.array_equal(now["state"], ref["state"])
    for key in ("psi", "psi_dot", "command_base_velocity", "command_upper_body_velocity", "b", "c"):
        np.testing.assert_allclose(now[key], ref[key], rtol=1e-7, atol=1e-9, err_msg=key)
