"""scenarios.spec is the bottom layer of scenarios, and the old module paths still work (with a warning)."""

import importlib
import subprocess
import sys

import pytest

import scenarios.perception
import scenarios.spec
import scenarios.traffic

OLD_NAMES = {
    "scenarios.suite": (
        "DRIVER_KINDS EGO_ID EVENT_KINDS MAX_LANES MAX_VEHICLES EgoSpec EventSpec MergeSpec "
        "RandomTrafficSpec ReplaySpec RoadSpec Scenario VehicleSpec default_suite scenario_road slug"
    ),
    "scenarios.scenario_io": (
        "DEFAULT_SUITE_FILE FORMAT VERSION check_unique_titles load_default_suite load_scenarios "
        "parse_scenarios scenarios_to_toml write_scenarios"
    ),
}


@pytest.mark.parametrize("old", sorted(OLD_NAMES))
def test_old_module_warns_and_re_exports_the_same_objects(old):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} is deprecated; import from scenarios.spec"):
        module = importlib.import_module(old)
    for name in OLD_NAMES[old].split():
        assert getattr(module, name) is getattr(scenarios.spec, name), name
    sys.modules.pop(old, None)


def test_replay_scenarios_stays_importable_from_the_old_module():
    sys.modules.pop("scenarios.scenario_io", None)
    with pytest.warns(DeprecationWarning):
        module = importlib.import_module("scenarios.scenario_io")
    assert module.replay_scenarios is scenarios.traffic.replay_scenarios
    sys.modules.pop("scenarios.scenario_io", None)


def test_records_stay_importable_from_the_behaviour_modules():
    for name in ("FaultSpec", "FaultRecord", "PerceptionConfig", "FAULT_KINDS", "SOLVER_FAULTS"):
        assert getattr(scenarios.perception, name) is getattr(scenarios.spec, name)
    for name in ("Body", "TrafficConfig", "REPLAY_KIND", "LEVEL_OF_KIND"):
        assert getattr(scenarios.traffic, name) is getattr(scenarios.spec, name)
    for module in (scenarios.spec, scenarios.traffic, scenarios.perception):
        for name in module.__all__:
            assert hasattr(module, name), (module.__name__, name)


def test_spec_imports_no_behaviour_module():
    code = (
        "import sys, scenarios.spec\n"
        "bad = sorted(m for m in sys.modules if m.startswith('scenarios.')\n"
        "             and not m.startswith('scenarios.spec'))\n"
        "assert not bad, bad\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr


@pytest.mark.parametrize(
    "old,new", [("scenarios.sumo_suite", "scenarios.sumo.suite"), ("scenarios.sumo_report", None)]
)
def test_the_moved_sumo_modules_warn_and_re_export(old, new):
    sys.modules.pop(old, None)
    with pytest.warns(DeprecationWarning, match=f"{old} is deprecated"):
        module = importlib.import_module(old)
    if new is not None:
        target = importlib.import_module(new)
        for name in target.__all__:
            assert getattr(module, name) is getattr(target, name), name
    sys.modules.pop(old, None)
