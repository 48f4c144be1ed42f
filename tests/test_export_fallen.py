"""The C export of the supervisor's region criterion (``fallen_criterion: region``), step by step against
the Python controller (slow: a second short-horizon export is built)."""

from __future__ import annotations

import shutil

import pytest
import yaml

from toolbox.experiments.scenario import Scenario, load_scenario
from toolbox.export import export_controller
from toolbox.export.cabi import ExportedLibrary
from toolbox.export.verify import compare, example_scenario, record_scenarios, run_make

from .conftest import CONTROLLER_YAML, ROBOT_YAML, SCENARIOS
from .test_export import TOLERANCE, _controller_yaml


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None, reason="no C toolchain")
def test_region_criterion_export_matches_python(tmp_path):
    sup = {"fallen_criterion": "region", "fallen_confirm_time": 0.06}
    base = yaml.safe_load(CONTROLLER_YAML.read_text())["supervisor"]
    ctrl_yaml = _controller_yaml(tmp_path, "region.yaml", horizon=6, supervisor={**base, **sup})
    out = tmp_path / "export"
    _, prep = export_controller(ROBOT_YAML, ctrl_yaml, out, prefix="tbx")
    proc = run_make(out, "lib", variables={"CASADI_OPT": "-O0"})
    assert "warning" not in (proc.stdout + proc.stderr).lower()
    lib = ExportedLibrary(out / "build" / "libtbx.so", "tbx")
    rc, cc = prep.robot_config, prep.controller_config
    assert cc.supervisor.fallen_criterion == "region"
    shipped = [load_scenario(SCENARIOS / f"{name}.yaml") for name in ("strong_push", "medium_push")]
    scenarios = [example_scenario(rc, cc), *(Scenario(s.spec, s.path, rc, cc) for s in shipped)]
    recs = record_scenarios(scenarios, rc, cc, prep.mpcs)
    cmp = compare(lib, prep.robot, cc, prep.mpcs, recs)
    assert cmp.decisions_identical, cmp.first_mismatches
    assert cmp.max_number_difference <= TOLERANCE
    assert "fallen" in set(cmp.states_visited)  # the strong push: given up by the region criterion
