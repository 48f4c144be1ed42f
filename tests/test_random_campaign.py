"""Seeded random campaigns (campaign.random): the laws drawn as stated, reproducible from the seed, each
run replayable alone, bad sections refused in one line."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
import yaml
from scipy import stats

from toolbox.exceptions import ConfigError
from toolbox.experiments.campaign import expand_runs
from toolbox.experiments.campaign_spec import load_campaign_spec
from toolbox.experiments.random_spec import RandomSpec, draw_run

from .conftest import ROOT


def _spec(sample, runs=2000, seed=3):
    return RandomSpec.model_validate({"runs": runs, "seed": seed, "sample": sample})


def _draws(sample, n=2000, seed=3):
    spec = _spec(sample, n, seed)
    return [draw_run(spec, i)["x"] for i in range(n)]


def test_uniform_integer_and_choice_follow_their_laws():
    u = np.array(_draws({"x": {"uniform": [2.0, 5.0]}}))
    assert u.min() >= 2.0 and u.max() <= 5.0
    assert stats.kstest(u, stats.uniform(loc=2.0, scale=3.0).cdf).pvalue > 1e-3
    k = np.array(_draws({"x": {"integer": [0, 2]}}))
    counts = np.bincount(k, minlength=3)
    assert set(np.unique(k)) == {0, 1, 2} and stats.chisquare(counts).pvalue > 1e-3
    c = _draws({"x": {"choice": [[1, 0, 0], "a"]}})
    assert {json.dumps(v) for v in c} == {"[1, 0, 0]", '"a"'}
    assert abs(sum(v == "a" for v in c) / len(c) - 0.5) < 0.05


def test_truncated_normal_matches_scipys_truncnorm():
    n = np.array(_draws({"x": {"normal": {"mean": 0.25, "std": 0.1, "low": 0.0, "high": 0.3}}}))
    assert n.min() >= 0.0 and n.max() <= 0.3
    law = stats.truncnorm((0.0 - 0.25) / 0.1, (0.3 - 0.25) / 0.1, loc=0.25, scale=0.1)
    assert stats.kstest(n, law.cdf).pvalue > 1e-3
    assert abs(n.mean() - law.mean()) < 4 * law.std() / math.sqrt(n.size)


def test_polar_gives_a_vector_of_the_drawn_magnitude_and_direction():
    v = np.array(
        _draws(
            {"x": {"polar": {"magnitude": {"uniform": [50, 300]}, "angle_deg": {"choice": [0, 90]}, "z": 1}}}
        )
    )
    m = np.hypot(v[:, 0], v[:, 1])
    assert m.min() >= 50 - 1e-9 and m.max() <= 300 + 1e-9 and np.all(v[:, 2] == 1)
    on_x = np.isclose(v[:, 1], 0.0, atol=1e-9) & (v[:, 0] > 0)
    on_y = np.isclose(v[:, 0], 0.0, atol=1e-9) & (v[:, 1] > 0)
    assert np.all(on_x | on_y) and 0.4 < on_x.mean() < 0.6


def test_draws_depend_only_on_seed_index_and_path():
    a = _spec({"x": {"uniform": [0, 1]}, "y": {"uniform": [0, 1]}}, runs=10)
    b = _spec({"y": {"uniform": [0, 1]}}, runs=50)  # fewer paths, more runs: y's values unchanged
    assert [draw_run(a, i)["y"] for i in range(10)] == [draw_run(b, i)["y"] for i in range(10)]
    assert draw_run(a, 4) == draw_run(a, 4)
    other = _spec({"x": {"uniform": [0, 1]}, "y": {"uniform": [0, 1]}}, runs=10, seed=4)
    assert draw_run(other, 4) != draw_run(a, 4) and draw_run(a, 3) != draw_run(a, 4)


@pytest.mark.parametrize(
    ("sample", "needle"),
    [
        ({"x": {"uniform": [2, 1]}}, "sample.x: uniform: [low, high] must be finite with low ≤ high"),
        ({"x": {"gauss": [0, 1]}}, "sample.x: must be one of {uniform: …"),
        ({"x": {"normal": {"mean": 0, "std": 0}}}, "sample.x: normal.std: Input should be greater than 0"),
        ({"x": {"normal": {"mean": 0, "std": 1, "low": 50, "high": 60}}}, "holds no probability"),
        ({"x": {"integer": [3, 1]}}, "low ≤ high"),
        ({"x": {"polar": {"magnitude": {"uniform": [0, 1]}}}}, "angle_deg"),
    ],
)
def test_bad_random_sections_are_one_line_errors(sample, needle):
    with pytest.raises(ConfigError) as err:
        load_campaign_spec({"random": {"runs": 3, "seed": 1, "sample": sample}}, "f.yaml")
    assert needle in str(err.value) and "\n" not in str(err.value)


def _campaign_file(tmp_path):
    data = {
        "name": "rnd",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "backend": "reduced",
        "duration": 0.6,
        "pushes": [{"force": [60.0, 0, 0], "height": 0.9, "start": 0.1, "duration": 0.1}],
        "campaign": {
            "run_plots": False,
            "random": {
                "runs": 3,
                "seed": 11,
                "sample": {
                    "pushes.0.force": {
                        "polar": {"magnitude": {"uniform": [60, 120]}, "angle_deg": {"uniform": [0, 360]}}
                    },
                    "pushes.0.height": {"uniform": [0.5, 1.0]},
                },
            },
        },
    }
    path = tmp_path / "rnd.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_random_runs_carry_their_values_and_replay_alone(tmp_path):
    path = _campaign_file(tmp_path)
    env_cmd = [sys.executable, "-m", "toolbox.cli", "run", str(path), "--no-progress"]
    subprocess.run(
        [*env_cmd, "--workers", "1", "--out", str(tmp_path / "camp")],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    results = {s["run"]: s for s in json.loads((tmp_path / "camp" / "results.json").read_text())}
    assert sorted(results) == ["random_0000", "random_0001", "random_0002"]
    one = results["random_0001"]
    assert one["seed"] == [11, 1]
    data = yaml.safe_load(path.read_text())
    runs = dict((r.name, d) for r, d in expand_runs(data, load_campaign_spec(data["campaign"], "rnd")))
    assert runs["random_0001"]["pushes"][0]["height"] == one["sampled"]["pushes.0.height"]
    assert one["push_force"][0] == pytest.approx(one["sampled"]["pushes.0.force"])
    proc = subprocess.run(
        [*env_cmd, "--only", "random_0001", "--out", str(tmp_path / "alone")],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stderr
    alone = json.loads((tmp_path / "alone" / "summary.json").read_text())
    assert alone["psi_max"] == one["psi_max"] and alone["states"] == one["states"]
    bad = subprocess.run([*env_cmd, "--only", "random_001"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "did you mean random_0001" in bad.stderr


def test_vector_draws_each_component_from_its_own_law():
    v = np.array(_draws({"x": {"vector": [{"uniform": [0.0, 1.0]}, {"choice": [5, 6]}]}}, n=500))
    assert v.shape == (500, 2) and v[:, 0].min() >= 0 and v[:, 0].max() <= 1
    assert set(np.unique(v[:, 1])) == {5.0, 6.0}
    with pytest.raises(ConfigError, match="vector.1: must be one of"):
        load_campaign_spec(
            {
                "random": {
                    "runs": 1,
                    "seed": 0,
                    "sample": {"x": {"vector": [{"uniform": [0, 1]}, {"polar": {}}]}},
                }
            },
            "f",
        )


def test_overridden_wheel_positions_move_the_plants_edges():
    """Wheels moved for the plant move its edges: each edge's d is the distance of the line through its
    two wheels to the origin (computed here independently), the controller's model keeps its own."""
    from toolbox.experiments.scenario import parse_scenario

    moved = {"front_left": [0.0975, 0.155], "front_right": [0.0875, -0.155], "back": [-0.1725, 0.0]}
    data = {
        "name": "w",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "duration": 1.0,
        "plant": {"robot_overrides": {"wheels": {"positions": moved}}},
    }
    sc = parse_scenario(data, ROOT / "scenarios" / "w.yaml")

    def distance(a, b):
        (x1, y1), (x2, y2) = moved[a], moved[b]
        return abs(x1 * y2 - x2 * y1) / math.hypot(x2 - x1, y2 - y1)

    axes = sc.simulated_robot_config.tilt_axes
    assert axes["front"].d == pytest.approx(distance("front_left", "front_right"), abs=1e-6)
    assert axes["left"].d == pytest.approx(distance("back", "front_left"), abs=1e-6)
    assert sc.robot_config.tilt_axes["front"].d == 0.0875
