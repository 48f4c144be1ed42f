"""The supervisor of Fig. 4: one test per transition with a stub estimator whose predictions are
chosen by the test, and an end-to-end sequence with the real paper estimator whose expected switching
times are computed here from (30)–(31) written independently."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from toolbox.control.impact import ImpactPrediction, make_impact_estimator
from toolbox.control.supervisor import FALLEN, LANDING, NO_TILT, TILT, Supervisor
from toolbox.model.config import SupervisorConfig, load_robot
from toolbox.model.robot import Robot

ROOT = Path(__file__).resolve().parents[1]

CFG = SupervisorConfig(
    enabled=True,
    psi_dot_direct=1.5,
    psi_dot_impact_limit=0.8,
    tilt_detection_angle=0.01,
    tilt_detection_rate=0.15,
    landed_angle=0.005,
    settle_time=0.1,
    fallen_angle=0.45,
)

SAFE = ImpactPrediction(True, -0.5)
UNSAFE = ImpactPrediction(True, -0.9)
NONE = ImpactPrediction(False, None)


class StubEstimator:
    """Returns ``prediction`` whatever the state; records the states it was asked about."""

    def __init__(self, prediction: ImpactPrediction = SAFE):
        self.prediction = prediction
        self.calls: list[tuple[float, float]] = []

    def predict(self, psi: float, psi_dot: float) -> ImpactPrediction:
        self.calls.append((psi, psi_dot))
        return self.prediction

    def tilt_acceleration(self, psi: float) -> float:
        return -3.0  # rad/s², a fixed gravity-only acceleration for rule 3b


class StubFactory:
    def __init__(self, prediction: ImpactPrediction = SAFE):
        self.estimators: dict[str, StubEstimator] = {}
        self.prediction = prediction

    def __call__(self, axis: str) -> StubEstimator:
        self.estimators[axis] = StubEstimator(self.prediction)
        return self.estimators[axis]

    def set(self, prediction: ImpactPrediction) -> None:
        self.prediction = prediction
        for est in self.estimators.values():
            est.prediction = prediction


def make(
    prediction: ImpactPrediction = SAFE, cfg: SupervisorConfig = CFG, **kw
) -> tuple[Supervisor, StubFactory]:
    factory = StubFactory(prediction)
    return Supervisor(cfg, factory, **kw), factory


def to_tilt(sup: Supervisor, t: float = 0.0, axis: str = "front") -> None:
    sup.update(t, 0.05, 1.6, axis)
    assert sup.state == TILT


def to_landing(sup: Supervisor, factory: StubFactory, t: float = 0.0, psi: float = 0.02) -> None:
    factory.set(SAFE)
    sup.update(t, psi, 0.2, "front")
    assert sup.state == LANDING


# --------------------------------------------------------------------------------------------------
# no_tilt
# --------------------------------------------------------------------------------------------------


def test_no_tilt_stays_without_detection() -> None:
    sup, factory = make(NONE)
    for t, psi, psi_dot, axis in [(0.0, 0.0, 0.0, None), (0.1, 0.009, 0.14, "front"), (0.2, 0.3, 2.0, None)]:
        dec = sup.update(t, psi, psi_dot, axis)
        assert dec.state == NO_TILT and not dec.changed and dec.impact is None
    assert sup.transitions == [] and factory.estimators == {}


def test_no_tilt_to_tilt_above_psi_dot_l_without_asking_the_estimator() -> None:
    sup, factory = make(SAFE)
    dec = sup.update(0.3, 0.0, 1.62, "left")
    assert (dec.state, dec.axis, dec.changed, dec.impact) == (TILT, "left", True, None)
    assert "psi_dot 1.62 > psi_dot_l 1.50" in dec.reason
    assert factory.estimators.get("left") is None or factory.estimators["left"].calls == []
    (tr,) = sup.transitions
    assert (tr.t, tr.from_state, tr.to_state) == (0.3, NO_TILT, TILT) and tr.reason == dec.reason


@pytest.mark.parametrize("prediction", [NONE, UNSAFE])
@pytest.mark.parametrize("psi, psi_dot", [(0.02, 0.0), (0.0, 0.5)])  # detected by angle, by rate
def test_no_tilt_to_tilt_by_the_estimator(prediction: ImpactPrediction, psi: float, psi_dot: float) -> None:
    sup, factory = make(prediction)
    dec = sup.update(0.0, psi, psi_dot, "right")
    assert dec.state == TILT and dec.changed and dec.impact == prediction
    assert factory.estimators["right"].calls == [(psi, psi_dot)]
    assert ("no touchdown" in dec.reason) if prediction is NONE else ("-0.90" in dec.reason)


@pytest.mark.parametrize("rate", [-0.5, -0.8])  # the limit itself is safe (|ψ̇_td| ≤ ψ̇_lim)
def test_no_tilt_to_landing(rate: float) -> None:
    sup, _ = make(ImpactPrediction(True, rate))
    dec = sup.update(0.0, 0.0, 1.4, "front")  # below ψ̇_l: the estimator decides
    assert (dec.state, dec.axis, dec.changed) == (LANDING, "front", True)


# --------------------------------------------------------------------------------------------------
# tilt
# --------------------------------------------------------------------------------------------------


def test_tilt_to_landing() -> None:
    sup, factory = make(UNSAFE)
    to_tilt(sup)
    assert sup.update(0.02, 0.08, 1.0, "front").state == TILT  # unsafe prediction
    factory.set(NONE)
    assert sup.update(0.04, 0.1, 0.8, "front").state == TILT
    factory.set(SAFE)
    assert sup.update(0.06, 0.1, 1.6, "front").state == TILT  # still above ψ̇_l
    at_limit = ImpactPrediction(True, -CFG.psi_dot_impact_limit)  # |ψ̇_td| ≤ ψ̇_lim: the limit is safe
    factory.set(at_limit)
    dec = sup.update(0.08, 0.1, 0.3, "front")
    assert (dec.state, dec.changed, dec.impact) == (LANDING, True, at_limit)
    assert [(tr.from_state, tr.to_state, tr.t) for tr in sup.transitions] == [
        (NO_TILT, TILT, 0.0),
        (TILT, LANDING, 0.08),
    ]


def test_tilt_keeps_its_axis_when_the_base_reads_flat() -> None:
    sup, factory = make(UNSAFE)
    to_tilt(sup, axis="left")
    factory.set(SAFE)
    dec = sup.update(0.02, 0.0, -0.3, None)
    assert (dec.state, dec.axis) == (LANDING, "left")
    assert factory.estimators["left"].calls[-1] == (0.0, -0.3)


# --------------------------------------------------------------------------------------------------
# landing
# --------------------------------------------------------------------------------------------------


def test_landing_to_no_tilt_after_settle_time_but_not_before() -> None:
    sup, factory = make()
    to_landing(sup, factory, t=0.0, psi=0.02)
    assert sup.update(0.02, 0.004, -0.1, "front").state == LANDING  # timer starts
    assert sup.update(0.10, 0.001, 0.0, "front").state == LANDING  # 0.08 s
    assert sup.update(0.11, 0.006, 0.1, "front").state == LANDING  # lifted again: timer restarts
    assert sup.update(0.12, 0.003, -0.1, "front").state == LANDING
    assert sup.update(0.21, 0.0, 0.0, "front").state == LANDING  # 0.09 s
    dec = sup.update(0.22, 0.0, 0.0, "front")  # 0.10 s continuously
    assert (dec.state, dec.axis, dec.changed) == (NO_TILT, None, True)
    assert "settle_time" in dec.reason
    assert sup.transitions[-1].t == 0.22


def test_landing_timer_starts_at_entry_when_already_on_three_wheels() -> None:
    sup, _ = make(SAFE)
    assert sup.update(1.0, 0.0, 0.3, "front").state == LANDING  # detected by rate at ψ = 0
    assert sup.update(1.06, 0.0, 0.0, "front").state == LANDING
    assert sup.update(1.1, 0.0, 0.0, "front").state == NO_TILT


def test_landing_to_tilt_with_hysteresis() -> None:
    lim, margin = CFG.psi_dot_impact_limit, CFG.tilt_detection_rate
    sup, factory = make()
    to_landing(sup, factory)
    # unsafe, but within the hysteresis band ψ̇_lim + tilt_detection_rate: stays
    factory.set(ImpactPrediction(True, -(lim + 0.5 * margin)))
    assert sup.update(0.02, 0.05, -0.3, "front").state == LANDING
    # beyond the band, but ψ below the detection angle (close to the ground): stays
    factory.set(ImpactPrediction(True, -(lim + 2 * margin)))
    assert sup.update(0.04, 0.009, -0.9, "front").state == LANDING
    factory.set(NONE)
    assert sup.update(0.06, 0.008, 0.5, "front").state == LANDING
    # above the detection angle: back to tilt
    dec = sup.update(0.08, 0.02, 0.5, "front")
    assert (dec.state, dec.changed) == (TILT, True) and "no touchdown" in dec.reason
    # the same with an unsafe rate beyond the band, and with a direct ψ̇ > ψ̇_l
    for prediction, psi_dot in [(ImpactPrediction(True, -(lim + 2 * margin)), -0.3), (SAFE, 1.6)]:
        sup, factory = make()
        to_landing(sup, factory)
        factory.set(prediction)
        assert sup.update(0.02, 0.05, psi_dot, "front").state == TILT


def test_landing_to_tilt_without_margin() -> None:
    sup, factory = make(retilt_rate_margin=0.0)
    to_landing(sup, factory)
    factory.set(ImpactPrediction(True, -0.81))
    assert sup.update(0.02, 0.05, -0.3, "front").state == TILT


# --------------------------------------------------------------------------------------------------
# fallen, disabled, reset
# --------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("start", [NO_TILT, TILT, LANDING])
def test_any_state_to_fallen_is_absorbing_until_reset(start: str) -> None:
    sup, factory = make()
    if start == TILT:
        to_tilt(sup)
    elif start == LANDING:
        to_landing(sup, factory)
    assert sup.state == start
    dec = sup.update(0.52, 0.46, 0.5, "front")
    assert (dec.state, dec.changed) == (FALLEN, True) and "fallen_angle" in dec.reason
    assert sup.transitions[-1].from_state == start
    for t in (0.6, 0.7, 0.8):
        dec = sup.update(t, 0.0, 0.0, "front")
        assert dec.state == FALLEN and not dec.changed
    sup.reset()
    assert sup.state == NO_TILT and sup.transitions == []
    assert sup.update(0.0, 0.0, 0.0, None).state == NO_TILT  # time may restart after reset


def test_disabled_supervisor_stays_in_no_tilt_then_falls() -> None:
    sup, factory = make(NONE, cfg=CFG.model_copy(update={"enabled": False}))
    for t, psi, psi_dot in [(0.0, 0.0, 3.0), (0.1, 0.2, 1.0), (0.2, 0.45, 0.5)]:  # 0.45: not beyond
        assert sup.update(t, psi, psi_dot, "front").state == NO_TILT
    assert factory.estimators == {}
    assert sup.update(0.3, 0.5, 0.5, "front").state == FALLEN
    assert [(tr.from_state, tr.to_state) for tr in sup.transitions] == [(NO_TILT, FALLEN)]


def test_input_validation() -> None:
    sup, _ = make()
    sup.update(1.0, 0.0, 0.0, None)
    with pytest.raises(ValueError):
        sup.update(0.5, 0.0, 0.0, None)  # time goes back
    with pytest.raises(ValueError):
        sup.update(2.0, 0.0, 0.0, "back")
    with pytest.raises(ValueError):
        sup.update(2.0, float("nan"), 0.0, "front")


# --------------------------------------------------------------------------------------------------
# End to end with the real paper estimator
# --------------------------------------------------------------------------------------------------


def paper_touchdown_rate(psi: float, psi_dot: float, l: float, d: float, g: float) -> float | None:
    """(30)–(31) written here: None if the tilt does not come back."""
    theta = math.atan2(l, d)
    delta = psi_dot**2 + 2 * g / l * math.cos(psi + theta) * psi
    if delta < 0 or (psi >= math.pi / 2 - theta and psi_dot > 0):
        return None
    return -math.sqrt(delta)


def test_end_to_end_with_the_paper_estimator() -> None:
    robot = Robot(load_robot(ROOT / "configs" / "robots" / "pepper.yaml"))
    P, d = robot.params, robot.axis("front").d
    sup = Supervisor(CFG, lambda axis: make_impact_estimator("paper", robot, axis))
    dt = 0.01
    # a scripted tilt: strong push at t = 0.2 s, ψ = A s e^{−s/τ} (the tilt controller bringing it back),
    # then a second, slow push from t = 1.5 s growing until the robot falls
    A, tau = 2.0, 0.1
    times = np.round(np.arange(0.0, 2.6, dt), 10)
    states = []
    for t in times:
        if t < 0.2:
            psi, psi_dot = 0.0, 0.0
        elif t < 1.5:
            s = t - 0.2
            psi, psi_dot = A * s * math.exp(-s / tau), A * math.exp(-s / tau) * (1 - s / tau)
        else:
            psi, psi_dot = 0.5 * (t - 1.5), 0.5
        states.append((float(t), psi, psi_dot))
    decisions = [sup.update(t, psi, psi_dot, "front") for t, psi, psi_dot in states]

    # expected, from the script and the independent (30)–(31)
    lim, t_push = CFG.psi_dot_impact_limit, 0.2
    k_tilt = next(k for k, (t, _, _) in enumerate(states) if t >= t_push)
    assert states[k_tilt][2] > CFG.psi_dot_direct
    k_land = next(
        k
        for k in range(k_tilt + 1, len(states))
        if states[k][2] <= CFG.psi_dot_direct
        and (r := paper_touchdown_rate(states[k][1], states[k][2], P.l, d, P.g)) is not None
        and abs(r) <= lim
    )
    assert states[k_land][1] < CFG.tilt_detection_angle  # (28) with the base l lands only very close to 0
    k_low = next(k for k in range(k_land, len(states)) if states[k][1] <= CFG.landed_angle)
    assert all(s[1] <= CFG.landed_angle for s in states[k_low : k_low + 12])
    k_settled = next(
        k for k in range(k_low, len(states)) if states[k][0] - states[k_low][0] >= CFG.settle_time - 1e-9
    )
    # second push, ψ̇ = 0.5 > detection rate, from ψ = 0: (31) gives −0.5, safe → landing; then once ψ
    # exceeds the detection angle the prediction is unsafe beyond the band → tilt; then fallen
    k_push2 = next(k for k in range(k_settled, len(states)) if states[k][2] > CFG.tilt_detection_rate)
    assert paper_touchdown_rate(states[k_push2][1], 0.5, P.l, d, P.g) == pytest.approx(-0.5)
    k_retilt = next(
        k
        for k in range(k_push2 + 1, len(states))
        if states[k][1] > CFG.tilt_detection_angle
        and (
            (r := paper_touchdown_rate(states[k][1], states[k][2], P.l, d, P.g)) is None
            or abs(r) > lim + CFG.tilt_detection_rate
        )
    )
    k_fall = next(k for k in range(len(states)) if states[k][1] > CFG.fallen_angle)
    expected = [
        (states[k_tilt][0], NO_TILT, TILT),
        (states[k_land][0], TILT, LANDING),
        (states[k_settled][0], LANDING, NO_TILT),
        (states[k_push2][0], NO_TILT, LANDING),
        (states[k_retilt][0], LANDING, TILT),
        (states[k_fall][0], TILT, FALLEN),
    ]
    assert [(tr.t, tr.from_state, tr.to_state) for tr in sup.transitions] == expected
    assert all(tr.reason for tr in sup.transitions)
    assert sum(dec.changed for dec in decisions) == len(expected)
    assert decisions[k_land].impact.touchdown_rate == pytest.approx(
        paper_touchdown_rate(states[k_land][1], states[k_land][2], P.l, d, P.g), rel=1e-12
    )


def test_no_landing_decision_while_the_measured_acceleration_shows_a_push():
    """Rule 3b: a safe prediction with ψ̈ above the gravity-only −3.0 + margin 2.0 = −1.0 rad/s² keeps
    no_tilt (the push still acts); the same state with a passive ψ̈ goes to landing."""
    sup, _ = make(SAFE)
    d = sup.update(0.0, 0.02, 0.3, "front", psi_ddot=-0.9)
    assert d.state == NO_TILT and "still pushed" in d.reason
    d = sup.update(0.02, 0.02, 0.3, "front", psi_ddot=-1.1)
    assert d.state == LANDING and sup.transitions[-1].to_state == LANDING


def test_a_pushed_unsafe_state_still_goes_to_tilt():
    sup, _ = make(UNSAFE)
    assert sup.update(0.0, 0.02, 0.3, "front", psi_ddot=5.0).state == TILT


def test_the_push_check_can_be_disabled():
    cfg = CFG.model_copy(update={"external_force_margin": None})
    sup, _ = make(SAFE, cfg=cfg)
    assert sup.update(0.0, 0.02, 0.3, "front", psi_ddot=5.0).state == LANDING


def test_a_strong_push_goes_to_tilt_at_once_with_tilt_push_margin():
    """tilt_push_margin 7.5 rad/s²: a detected tilt with ψ̈ above the gravity-only −3.0 + 7.5 = 4.5
    rad/s² goes to tilt although the impact prediction (assuming the push ended) is safe; just below it
    the paper's rules apply (landing, margin check off); without a measured ψ̈ it is not checked."""
    cfg = CFG.model_copy(update={"external_force_margin": None, "tilt_push_margin": 7.5})
    sup, _ = make(SAFE, cfg=cfg)
    d = sup.update(0.0, 0.02, 0.3, "front", psi_ddot=4.6)
    assert d.state == TILT and "tilt_push_margin" in d.reason
    sup, _ = make(SAFE, cfg=cfg)
    assert sup.update(0.0, 0.02, 0.3, "front", psi_ddot=4.4).state == LANDING
    sup, _ = make(SAFE, cfg=cfg)
    assert sup.update(0.0, 0.02, 0.3, "front", psi_ddot=None).state == LANDING
    sup, _ = make(SAFE, cfg=cfg)
    assert sup.update(0.0, 0.005, 0.1, "front", psi_ddot=50.0).state == NO_TILT  # not detected


def test_tilt_exit_rate_keeps_tilt_until_the_rate_has_dropped():
    """tilt_exit_rate 0.15: with a safe prediction, tilt stays while ψ̇ > 0.15 (although ψ̇ < ψ̇_l) and
    goes to landing below it; above psi_dot_direct it is refused at load."""
    cfg = CFG.model_copy(update={"tilt_exit_rate": 0.15})
    sup, _ = make(SAFE, cfg=cfg)
    sup.update(0.0, 0.02, 2.0, "front")  # psi_dot > psi_dot_l: tilt
    assert sup.state == TILT
    d = sup.update(0.02, 0.03, 0.3, "front")
    assert d.state == TILT and "tilt_exit_rate" in d.reason
    assert sup.update(0.04, 0.03, 0.1, "front").state == LANDING
    sup, _ = make(SAFE)
    sup.update(0.0, 0.02, 2.0, "front")
    assert sup.update(0.02, 0.03, 0.3, "front").state == LANDING  # the paper's rule
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="tilt_exit_rate"):
        SupervisorConfig.model_validate({**CFG.model_dump(), "tilt_exit_rate": CFG.psi_dot_direct + 1})


def test_landing_goes_back_to_tilt_when_pushed_over():
    """With tilt_push_margin 7.5, landing re-enters tilt when ψ̈ exceeds passive + 7.5 (with ψ above the
    detection angle) although ψ̇ < ψ̇_l and the prediction is safe; without ψ̈ or below it, it stays."""
    cfg = CFG.model_copy(update={"external_force_margin": None, "tilt_push_margin": 7.5})
    sup, _ = make(SAFE, cfg=cfg)
    assert sup.update(0.0, 0.02, 0.3, "front", psi_ddot=0.0).state == LANDING
    assert sup.update(0.02, 0.02, 0.3, "front", psi_ddot=4.4).state == LANDING
    assert sup.update(0.04, 0.02, 0.3, "front").state == LANDING
    d = sup.update(0.06, 0.02, 0.3, "front", psi_ddot=4.6)
    assert d.state == TILT and "tilt_push_margin" in d.reason


def test_tilt_exit_push_keeps_tilt_while_a_push_is_estimated():
    """tilt_exit_push 2 kg·m: with a safe prediction and ψ̇ below the exit rate, tilt stays while the push
    estimate is below −2 (a push tipping the robot still acts) and hands over to landing once it is not
    (−1.9, or no estimate given); without the option the same −5 estimate does not hold tilt; it needs
    tilt.disturbance in a controller config."""
    cfg = CFG.model_copy(update={"tilt_exit_push": 2.0})
    sup, _ = make(SAFE, cfg=cfg)
    sup.update(0.0, 0.02, 2.0, "front")
    assert sup.state == TILT
    d = sup.update(0.02, 0.03, 0.05, "front", push_estimate=-5.0)
    assert d.state == TILT and "tilt_exit_push" in d.reason
    assert sup.update(0.04, 0.03, 0.05, "front", push_estimate=-2.1).state == TILT
    assert sup.update(0.06, 0.03, 0.05, "front", push_estimate=-1.9).state == LANDING
    sup, _ = make(SAFE, cfg=cfg)
    sup.update(0.0, 0.02, 2.0, "front")
    assert sup.update(0.02, 0.03, 0.05, "front").state == LANDING  # no estimate: not checked
    sup, _ = make(SAFE)
    sup.update(0.0, 0.02, 2.0, "front")
    assert sup.update(0.02, 0.03, 0.05, "front", push_estimate=-5.0).state == LANDING  # the paper's rule
    from toolbox.exceptions import ConfigError
    from toolbox.model.config import load_controller, parse_controller

    root = Path(__file__).resolve().parents[1]
    data = load_controller(root / "configs/controllers/paper.yaml").model_dump()
    data["supervisor"]["tilt_exit_push"] = 2.0
    with pytest.raises(ConfigError, match="tilt_exit_push needs the push estimate tilt.disturbance"):
        parse_controller(data, "test")
