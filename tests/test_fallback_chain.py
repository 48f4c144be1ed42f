"""The one fallback chain (toolbox.qp.fallback) against its definition, attempt by attempt."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.qp.fallback import FALLBACKS, FallbackChain, shift_sequences


def _never():
    raise AssertionError("must not be tried")


def test_each_level_in_order_and_the_previous_plan_shifted_by_one_sample():
    chain = FallbackChain(n_decision=6, horizon=3)
    calls = []
    x, fb = chain.decide(lambda: calls.append("hard") or None, lambda: calls.append("soft") or None)
    assert calls == ["hard", "soft"] and fb == "zero_jerk" and np.array_equal(x, np.zeros(6))
    x, fb = chain.decide(lambda: np.arange(1.0, 7.0), _never)
    assert fb == "none" and np.array_equal(x, [1, 2, 3, 4, 5, 6])
    x, fb = chain.decide(lambda: None, lambda: None)
    # two sequences of 3 samples, each advanced by one sample with a zero jerk appended
    assert fb == "previous_plan" and np.array_equal(x, [2, 3, 0, 5, 6, 0])
    x, fb = chain.decide(lambda: None, lambda: np.full(6, 7.0))
    assert fb == "soft" and np.array_equal(x, np.full(6, 7.0))
    chain.reset()
    assert chain.decide(lambda: None, lambda: None)[1] == "zero_jerk"
    assert [fb for fb in FALLBACKS] == ["none", "soft", "previous_plan", "zero_jerk"]


def test_the_remembered_plan_is_a_copy_and_zero_jerk_replaces_it():
    chain = FallbackChain(4, 2)
    hard = np.ones(4)
    chain.decide(lambda: hard, _never)
    hard[:] = 9.0  # the caller's array changes afterwards: the chain kept its own copy
    assert np.array_equal(chain.decide(lambda: None, lambda: None)[0], [1, 0, 1, 0])
    x, fb = chain.zero_jerk()
    assert fb == "zero_jerk" and np.array_equal(chain.previous, np.zeros(4))
    assert np.array_equal(shift_sequences(np.array([1.0, 2.0, 3.0]), 3), [2.0, 3.0, 0.0])
    with pytest.raises(ValueError, match="multiple of horizon"):
        FallbackChain(5, 2)
