"""The level-k kernels' plumbing: the game's parameter arrays are packed in one place by name, and the
cache tag of a kernel follows the sources of the modules whose compiled code it calls."""

import sys
import types

import numpy as np

from prediction.levelk import LevelKConfig
from prediction.levelk.kernels import game as game_module
from prediction.levelk.kernels import game_params
from vehicle_models.compiled import dependency_tag
from vehicle_models.scene import Road


def test_game_params_are_packed_by_name_in_the_kernels_order():
    cfg = LevelKConfig()
    road = Road(3, lane_width=3.5)
    ints, floats = game_params(cfg, road, cfg.n_levels, 20, cfg.n_steps)
    assert ints.dtype == np.int64 and ints.shape == (len(game_module.INT_PARAMS),)
    assert floats.dtype == np.float64 and floats.shape == (len(game_module.FLOAT_PARAMS),)
    assert ints[game_module.I_LEVELS] == cfg.n_levels
    assert ints[game_module.I_STEPS] == cfg.n_steps
    assert ints[game_module.I_LANES] == 3
    assert ints[game_module.I_REUSE] == int(game_module.REUSE_FIXED_POINT)
    assert floats[game_module.F_DT] == cfg.dt
    assert floats[game_module.F_LANE_WIDTH] == 3.5
    assert floats[game_module.F_TEMPERATURE] == cfg.temperature
    assert tuple(floats[[game_module.F_A_W0, game_module.F_A_DECAY]]) == cfg.maneuver.accel_blend(cfg.dt)
    assert game_module.F_A_DECAY == len(game_module.FLOAT_PARAMS) - 1
    assert game_module.I_REUSE == len(game_module.INT_PARAMS) - 1


def _module(name, path, **attrs):
    mod = types.ModuleType(name)
    mod.__file__ = str(path)
    mod.__dict__.update(attrs)
    return mod


def test_dependency_tag_follows_the_called_modules_sources_transitively(tmp_path, monkeypatch):
    """A kernel calling ``a.kernel``, which calls ``b.kernel``: editing ``b``'s source renames the
    caller (a stale cache entry is never served)."""
    (tmp_path / "a.py").write_text("a = 1\n")
    (tmp_path / "b.py").write_text("b = 1\n")

    def fn_b():
        pass

    def fn_a():
        pass

    fn_b.__module__ = "fake_b"
    fn_a.__module__ = "fake_a"
    kernel_b = types.SimpleNamespace(py_func=fn_b)
    kernel_a = types.SimpleNamespace(py_func=fn_a)
    monkeypatch.setitem(sys.modules, "fake_b", _module("fake_b", tmp_path / "b.py", kernel=kernel_b))
    monkeypatch.setitem(
        sys.modules, "fake_a", _module("fake_a", tmp_path / "a.py", kernel=kernel_a, b=kernel_b)
    )
    before = dependency_tag(kernel_a)
    assert dependency_tag(kernel_a) == before and len(before) == 12
    (tmp_path / "b.py").write_text("b = 2\n")
    assert dependency_tag(kernel_a) != before
