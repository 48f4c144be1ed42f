"""The three QP backends (DAQP, clarabel + active-set polish, qpOASES) agree on the optimal jerks."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.mpc.sampling import random_state
from toolbox.mpc.solve_mpc import build_mpc

CASES = [("no_tilt", None), ("tilt", "front"), ("tilt", "left"), ("landing", "right")]


@pytest.mark.parametrize("mode,axis", CASES)
def test_backends_agree_on_200_random_feasible_states(robot, controller, mode, axis):
    rng = np.random.default_rng(11)
    mpcs = {name: build_mpc(robot, controller, mode, axis, name) for name in ("daqp", "clarabel", "qpoases")}
    worst = {"clarabel": 0.0, "qpoases": 0.0}
    feasible = tries = 0
    while feasible < 200 and tries < 2000:
        tries += 1
        state, refs = random_state(rng, mode)
        ref = mpcs["daqp"].solve(state, refs)
        mpcs["daqp"].reset()
        if ref.fallback != "none":
            continue
        feasible += 1
        scale = max(1.0, float(np.abs(ref.decision).max()))
        for name in worst:
            plan = mpcs[name].solve(state, refs)
            mpcs[name].reset()
            assert plan.fallback == "none", f"{name} failed where daqp solved: {plan.status}"
            worst[name] = max(worst[name], float(np.abs(plan.decision - ref.decision).max()) / scale)
    assert feasible == 200
    assert worst["clarabel"] < 1e-6 and worst["qpoases"] < 1e-6, worst
