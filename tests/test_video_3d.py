"""The 3-D view: PyBullet's software camera renders the robot itself during a run (headless)."""

from __future__ import annotations

import numpy as np
import pytest

from toolbox.exceptions import ToolboxError
from toolbox.experiments.runner import run_scenario
from toolbox.experiments.scenario import mpcs_for, parse_scenario
from toolbox.reports.animation import write_frames

from .conftest import ROOT


def _scenario(backend: str):
    data = {
        "name": "view",
        "robot": str(ROOT / "configs/robots/pepper.yaml"),
        "controller": str(ROOT / "configs/controllers/paper.yaml"),
        "backend": backend,
        "duration": 0.6,
        "reference": {"base_velocity": [0.5, 0.0]},
    }
    return parse_scenario(data, ROOT / "scenarios" / "view.yaml")


def test_pybullet_camera_frames_show_the_robot_moving(tmp_path):
    pytest.importorskip("pybullet")
    sc = _scenario("pybullet")
    result = run_scenario(sc, mpcs=mpcs_for(sc), camera_fps=10.0)
    frames = result.frames
    assert len(frames) == 6  # 0.6 s at 10 frames/s: one picture every 5 control periods of 20 ms
    assert all(f.shape == (240, 320, 3) and f.dtype == np.uint8 for f in frames)
    assert frames[0].std() > 10  # a picture, not a blank
    # the camera follows the base; the robot driving at 0.5 m/s moves against the checkered floor
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 1.0
    from PIL import Image

    gif = write_frames(frames, tmp_path / "v.gif", 10.0)
    assert Image.open(gif).n_frames == 6
    with pytest.raises(ToolboxError, match="must end in .gif or .mp4"):
        write_frames(frames, tmp_path / "v.avi", 10.0)


def test_a_plant_without_camera_is_refused_before_the_run():
    sc = _scenario("reduced")
    with pytest.raises(ToolboxError, match="a 3-D view needs a plant with a camera"):
        run_scenario(sc, mpcs=mpcs_for(sc), camera_fps=10.0)
