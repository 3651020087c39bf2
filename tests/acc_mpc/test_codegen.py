"""The MPC's stage function compiled to C (acc_mpc/codegen.py): the same numbers, cached, and the
virtual machine wherever compiling is not possible."""

import os
import shutil

import casadi as ca
import numpy as np
import pytest

from acc_mpc import codegen
from acc_mpc.mpc import LongitudinalMPC

needs_cc = pytest.mark.skipif(shutil.which(os.environ.get("CC", "cc")) is None, reason="no C compiler")


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("LEVELK_ACC_CACHE", str(tmp_path))
    monkeypatch.delenv("LEVELK_ACC_CODEGEN", raising=False)
    codegen._warned.clear()
    return tmp_path / "casadi"


@pytest.fixture(scope="module")
def stage_function():
    return LongitudinalMPC().ocp.stage_function


@needs_cc
def test_compiled_stage_function_gives_the_virtual_machines_numbers_and_is_cached(cache, stage_function):
    fast = codegen.compiled(stage_function)
    assert fast is not stage_function and fast.is_a("External")
    (library,) = cache.glob("*.so")
    rng = np.random.default_rng(1)
    for _ in range(20):
        z = rng.normal(0.0, 5.0, size=(4, 20))
        p = rng.uniform(-2.0, 30.0, size=(stage_function.size1_in(1), 20))
        np.testing.assert_array_equal(np.asarray(fast(z, p)), np.asarray(stage_function(z, p)))
    stamp = library.stat().st_mtime_ns
    again = codegen.compiled(stage_function)
    assert again.is_a("External") and library.stat().st_mtime_ns == stamp  # loaded, not rebuilt
    assert list(cache.glob("*.so")) == [library]


def test_no_compiler_or_a_failing_one_falls_back_to_the_virtual_machine(cache, monkeypatch, stage_function):
    monkeypatch.setenv("CC", "false")  # a "compiler" that always fails
    with pytest.warns(RuntimeWarning, match="not compiled"):
        assert codegen.compiled(stage_function) is stage_function
    monkeypatch.setenv("CC", "/nonexistent/cc")
    with pytest.warns(RuntimeWarning, match="no C compiler"):
        assert codegen.compiled(stage_function) is stage_function
    monkeypatch.setenv("LEVELK_ACC_CODEGEN", "0")
    assert codegen.compiled(stage_function) is stage_function
    assert not cache.exists() or not list(cache.glob("*.so"))


@needs_cc
def test_a_library_that_changes_the_numbers_is_not_used(cache, monkeypatch):
    x = ca.SX.sym("x", 3)
    fn = ca.Function("probe", [x], [ca.sin(x) * 2.0])
    assert codegen.compiled(fn).is_a("External")
    monkeypatch.setattr(codegen, "_same_numbers", lambda a, b, trials=3: False)
    with pytest.warns(RuntimeWarning, match="does not reproduce"):
        assert codegen.compiled(fn) is fn


@needs_cc
def test_a_damaged_cached_library_is_built_again(cache):
    x = ca.SX.sym("x", 2)
    fn = ca.Function("probe2", [x], [x * x + 1.0])
    assert codegen.compiled(fn).is_a("External")
    (library,) = cache.glob("probe2-*.so")
    library.write_bytes(b"not a shared object")
    again = codegen.compiled(fn)
    assert again.is_a("External") and library.stat().st_size > 100
    np.testing.assert_array_equal(np.asarray(again([1.5, -2.0])), np.asarray(fn([1.5, -2.0])))


def test_bench_mpc_times_the_stage_function_both_ways(cache):
    from acc_mpc.bench import stage_function_timing

    fig = stage_function_timing(evaluations=30)
    assert fig["same_numbers"] is True and fig["evaluations"] == 30
    assert fig["compiled_us_p50"] > 0 and fig["virtual_machine_us_p50"] > 0
    assert fig["compiled"] is (shutil.which(os.environ.get("CC", "cc")) is not None)


def test_bind_buffer_evaluates_in_place_and_refuses_copies():
    """The buffer reads and writes the given arrays themselves; an array that would be bound through a
    copy (C-ordered 2-D) is refused instead of silently evaluating on stale memory."""
    import casadi as ca
    import numpy as np

    from acc_mpc.codegen import bind_buffer

    x = ca.SX.sym("x", 2, 3)
    fn = ca.Function("twice", [x], [2 * x])
    arg = np.asfortranarray(np.arange(6.0).reshape(2, 3))
    out = np.zeros((2, 3), order="F")
    _buffer, evaluate = bind_buffer(fn, [arg], out)
    evaluate()
    np.testing.assert_array_equal(out, 2 * arg)
    arg[:] = 1.0  # new values in the same memory: the next evaluation sees them
    evaluate()
    np.testing.assert_array_equal(out, np.full((2, 3), 2.0))
    with pytest.raises(ValueError, match="Fortran-contiguous"):
        bind_buffer(fn, [np.zeros((2, 3))], out)
