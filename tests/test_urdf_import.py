"""`toolbox robot import`: a URDF becomes a link table and a robot config; Pepper's URDF (written from the
shipped link table, re-rooted at the base) gives back `configs/robots/pepper.yaml`'s numbers."""

from __future__ import annotations

import subprocess
import sys

import pytest
import yaml

from toolbox.model.config import load_robot
from toolbox.model.link_table import load_link_table
from toolbox.model.urdf_import import import_urdf, read_urdf
from toolbox.plants.pybullet.urdf import build_urdf

from .conftest import ROOT

WHEELS = {"front_left": "WheelFL_link", "front_right": "WheelFR_link", "back": "WheelB_link"}


@pytest.fixture(scope="module")
def pepper_urdf(tmp_path_factory):
    table = load_link_table()
    model = build_urdf(table, wheel_joint_type="continuous")  # rooted at Tibia, other frames than the table's
    path = model.write(tmp_path_factory.mktemp("urdf") / "pepper.urdf")
    joints = {j["name"] for j in read_urdf(path)["joints"]}
    posture = {k: v for k, v in table.posture("StandInit").items() if k in joints}  # hands: dropped links
    return path, posture


def test_reimported_pepper_gives_the_shipped_robot_config(pepper_urdf, tmp_path):
    path, posture = pepper_urdf
    shipped = load_robot(ROOT / "configs/robots/pepper.yaml")
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "toolbox.cli", "robot", "import", str(path), "--base", "Tibia"]
    argv += ["--wheels", ",".join(WHEELS.values()), "--wheel-names", ",".join(WHEELS)]
    argv += ["--posture", ",".join(f"{k}={v}" for k, v in posture.items()), "--out", str(out)]
    proc = subprocess.run(argv, capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    imported = load_robot(out / "pepper.yaml")  # valid: the same checks as any robot config
    # pepper.yaml rounds the forward kinematics (4 digits); the URDF drops 60 mg of finger links
    assert imported.base.mass == pytest.approx(shipped.base.mass, abs=2e-3)
    assert imported.base.com_height == pytest.approx(shipped.base.com_height, abs=1e-4)
    assert imported.upper_body.mass == pytest.approx(shipped.upper_body.mass, abs=2e-3)
    assert imported.upper_body.com_height == pytest.approx(shipped.upper_body.com_height, abs=1e-4)
    for w in WHEELS:
        assert imported.wheels.positions[w] == pytest.approx(shipped.wheels.positions[w], abs=1e-4)
    for axis in ("front", "left", "right"):
        assert set(imported.tilt_axes[axis].wheels) == set(shipped.tilt_axes[axis].wheels)
        assert imported.tilt_axes[axis].d == pytest.approx(shipped.tilt_axes[axis].d, abs=1e-4)
    links = yaml.safe_load((out / "pepper_links.yaml").read_text())
    assert links["mobile_base"]["wheels"] == {
        w: f"Wheel{t}" for w, t in zip(WHEELS, ("FL", "FR", "B"), strict=True)
    }


@pytest.mark.parametrize(
    ("base", "wheels", "needle"),
    [
        ("Nope", list(WHEELS.values()), "--base Nope: no such link"),
        ("Tibia", ["WheelFL_link", "WheelFR_link", "Ghost"], "--wheels Ghost: no such link"),
        ("Tibia", ["WheelFL_link", "WheelFR_link"], "2 wheel links given"),
        ("WheelFL_link", ["Tibia", "WheelFR_link", "WheelB_link"], "the link has no parent joint"),
    ],
)
def test_import_errors_are_one_line(pepper_urdf, base, wheels, needle):
    from toolbox.exceptions import ConfigError

    path, posture = pepper_urdf
    with pytest.raises(ConfigError) as err:
        import_urdf(path, base, wheels, posture)
    assert needle in str(err.value) and "\n" not in str(err.value)


def test_collinear_wheels_and_a_com_outside_are_refused(tmp_path):
    from toolbox.exceptions import ConfigError

    inertia = '<inertia ixx="1e-3" iyy="1e-3" izz="1e-3"/>'

    def robot(wheel_xyz, base_com_x=0.0):
        wheels = "".join(
            f'<link name="w{i}"><inertial><mass value="0.5"/>{inertia}</inertial>'
            f'<collision><geometry><sphere radius="0.05"/></geometry></collision></link>'
            f'<joint name="j{i}" type="continuous"><parent link="base"/><child link="w{i}"/>'
            f'<origin xyz="{x} {y} 0.05"/><axis xyz="0 1 0"/></joint>'
            for i, (x, y) in enumerate(wheel_xyz)
        )
        torso = (
            f'<link name="torso"><inertial><origin xyz="0 0 0.3"/><mass value="5"/>{inertia}'
            "</inertial></link>"
            '<joint name="hip" type="revolute"><parent link="base"/><child link="torso"/>'
            '<origin xyz="0 0 0.4"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/>'
            "</joint>"
        )
        text = (
            f'<robot name="toy"><link name="base"><inertial><origin xyz="{base_com_x} 0 0.2"/>'
            f'<mass value="10"/>{inertia}</inertial></link>{torso}{wheels}</robot>'
        )
        path = tmp_path / "toy.urdf"
        path.write_text(text)
        return path

    ok = import_urdf(robot([(0.2, 0.2), (0.2, -0.2), (-0.2, 0.0)]), "base", ["w0", "w1", "w2"])[1]
    base_com_x = (0.5 * 0.2 + 0.5 * 0.2 + 0.5 * -0.2) / 11.5  # the base link and the three wheels
    assert ok["tilt_axes"]["front"]["d"] == pytest.approx(0.2 - base_com_x, abs=1e-6)  # the edge x = 0.2
    with pytest.raises(ConfigError, match="collinear"):
        import_urdf(robot([(0.2, 0.0), (0.0, 0.0), (-0.2, 0.0)]), "base", ["w0", "w1", "w2"])
    with pytest.raises(ConfigError, match="outside the support polygon"):
        import_urdf(robot([(0.2, 0.2), (0.2, -0.2), (-0.2, 0.0)], base_com_x=0.5), "base", ["w0", "w1", "w2"])
