"""The prediction modules that moved keep working at their old import paths, with a deprecation
warning, and give the very objects of their new homes."""

import importlib
import sys

import pytest

MOVED = {
    "prediction.reward": "prediction.levelk.reward",
    "prediction.belief": "prediction.levelk.belief",
    "prediction.policies": "prediction.levelk.policies",
    "prediction.ngsim": "prediction.data.ngsim",
    "prediction.commonroad": "prediction.data.commonroad",
    "prediction.tracks": "prediction.data.tracks",
    "prediction.dataset": "prediction.data.dataset",
    "prediction.labels": "prediction.data.labels",
    "prediction.features": "prediction.data.features",
    "prediction.packaging": "prediction.data.packaging",
    "prediction.scene_io": "prediction.data.scene_io",
}


@pytest.mark.parametrize("old,new", sorted(MOVED.items()))
def test_old_path_warns_and_reexports(old, new, monkeypatch):
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(DeprecationWarning, match=new.replace(".", r"\.")):
        shim = importlib.import_module(old)
    target = importlib.import_module(new)
    for name in target.__all__:
        assert getattr(shim, name) is getattr(target, name), name


def test_levelk_package_keeps_the_old_modules_names():
    import prediction.levelk as lk

    old_all = [
        "Aggregation", "Labelling", "LevelKConfig", "LevelKPredictor", "LevelKSolution", "Neighbourhood",
        "Policy", "SequenceCodes", "Workspace", "best_response", "default_targets", "lane_bounds_of",
        "load_config", "neighbourhood", "predict_scene", "predict_targets", "solve_levels",
    ]  # fmt: skip
    assert sorted(lk.__all__) == sorted(old_all)
    for name in [*old_all, "plan_games", "N_MANEUVERS"]:
        assert hasattr(lk, name), name
