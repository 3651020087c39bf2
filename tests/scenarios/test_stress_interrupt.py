"""Nothing lost: an evaluation (and so a stress sweep, which uses the same dispatch) interrupted at any
point keeps every finished run on disk and resumes; a worker process that dies does not stop the
others, and a case that kills its worker every time is reported with that error."""

from __future__ import annotations

import functools
import json
import os
import signal
import uuid
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import pytest
from support.sim_support import make_test_controller

from scenarios.campaign import TIMING_FIELDS, WORKER_DIED
from scenarios.evaluate import evaluate
from scenarios.spec import EgoSpec, EventSpec, RoadSpec, Scenario, VehicleSpec

CONTROLLERS = ["cth", "mpc-cv", "mpc-levelk", "mpc-oracle"]


def _tiny(title: str, brake: float = 3.0) -> Scenario:
    return Scenario(
        title=title,
        description="short test scenario",
        distance=100.0,
        duration=6.0,
        road=RoadSpec(n_lanes=2),
        ego=EgoSpec(lane=0, speed=20.0, set_speed=22.0),
        vehicles=(VehicleSpec(id=1, lane=0, x=40.0, v=20.0, lane_changes=False),),
        events=(EventSpec(time=1.0, vehicle=1, kind="brake", decel=brake, duration=1.0),),
    )


SCENARIOS = [_tiny("tiny a"), _tiny("tiny b", brake=2.0), _tiny("tiny c", brake=4.0)]


@pytest.fixture(autouse=True)
def _fixed_code_digest(monkeypatch):
    monkeypatch.setattr("scenarios.campaign.plan.code_digest", lambda: "test-code")


def interrupting_factory(spec, counter: str, after: int):
    """Raises KeyboardInterrupt (as a Ctrl-C would) once, in the first call that finds ``after``
    controllers already built. Race-free across worker processes: each call leaves its own file
    in the ``counter`` folder, and only the call that creates the ``fired`` marker raises."""
    folder = Path(counter)
    folder.mkdir(exist_ok=True)
    (folder / f"call-{os.getpid()}-{uuid.uuid4().hex}").touch()
    if len(list(folder.glob("call-*"))) > after:
        try:
            os.close(os.open(folder / "fired", os.O_CREAT | os.O_EXCL))
        except FileExistsError:
            pass
        else:
            raise KeyboardInterrupt
    return make_test_controller(spec)


def killing_factory(spec, marker: str):
    """``mpc-cv`` kills its worker process every time; ``mpc-oracle`` once (a flaky crash)."""
    if spec.name == "mpc-cv":
        os.kill(os.getpid(), signal.SIGKILL)
    if spec.name == "mpc-oracle" and not Path(marker).exists():
        Path(marker).write_text("killed once")
        os.kill(os.getpid(), signal.SIGKILL)
    return make_test_controller(spec)


def _files(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))}


def _stable(row: dict) -> dict:
    return {k: v for k, v in row.items() if k not in TIMING_FIELDS}


@pytest.mark.slow
def test_keyboard_interrupt_keeps_finished_runs_and_resume_completes(tmp_path):
    clean = evaluate(SCENARIOS, CONTROLLERS, tmp_path / "clean", factory=make_test_controller, report=False)
    out = tmp_path / "ev"
    factory = functools.partial(interrupting_factory, counter=str(tmp_path / "n"), after=5)
    with pytest.raises(KeyboardInterrupt):
        evaluate(SCENARIOS, CONTROLLERS, out, factory=factory, report=False)
    kept = _files(out)
    assert len(kept) == 5  # the five runs finished before the interrupt, each complete on disk
    assert not list((out / "runs").glob("*.tmp"))
    again = evaluate(SCENARIOS, CONTROLLERS, out, factory=make_test_controller, resume=True, report=False)
    assert again.skipped == 5 and again.ran == 7
    assert clean.ran == 12
    ref, got = _files(tmp_path / "clean"), _files(out)
    assert ref.keys() == got.keys()
    for key in ref:  # the same results as an uninterrupted evaluation
        assert _stable(got[key]["row"]) == _stable(ref[key]["row"]), key
        assert got[key]["series"] == ref[key]["series"], key


@pytest.mark.slow
def test_keyboard_interrupt_in_a_worker_stops_the_pool_and_resume_completes(tmp_path):
    out = tmp_path / "ev"
    factory = functools.partial(interrupting_factory, counter=str(tmp_path / "n"), after=3)
    with pytest.raises(KeyboardInterrupt):
        evaluate(SCENARIOS, CONTROLLERS, out, factory=factory, workers=2, report=False)
    kept = len(_files(out))
    assert 1 <= kept <= 4
    again = evaluate(SCENARIOS, CONTROLLERS, out, factory=make_test_controller, resume=True, report=False)
    assert again.skipped == kept and again.ran == 12 - kept
    assert all(r["status"] != "error" for r in again.rows)


@pytest.mark.slow
def test_a_killed_worker_does_not_stop_the_others(tmp_path):
    factory = functools.partial(killing_factory, marker=str(tmp_path / "marker"))
    res = evaluate(SCENARIOS[:1], CONTROLLERS, tmp_path / "ev", factory=factory, workers=2, report=False)
    by = {r["controller"]: r for r in res.rows}
    assert len(by) == 4
    # the case that kills its worker every time is reported with that error ...
    assert by["mpc-cv"]["status"] == "error" and by["mpc-cv"]["error"] == WORKER_DIED
    # ... the flaky one was rerun and finished, and so did every run that shared the pool
    assert (tmp_path / "marker").exists()
    for name in ("cth", "mpc-levelk", "mpc-oracle"):
        assert by[name]["status"] != "error", (name, by[name]["error"])


class _BreaksOnSecondSubmit(ProcessPoolExecutor):
    """The first pool built refuses its second submit as broken, as a real pool does when a worker
    died between the dispatcher's wait and its next submit (the race seen once in CI)."""

    built = 0

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        type(self).built += 1
        self._first = type(self).built == 1
        self._submits = 0

    def submit(self, fn, /, *args, **kwargs):
        self._submits += 1
        if self._first and self._submits == 2:
            raise BrokenProcessPool("a child process terminated abruptly")
        return super().submit(fn, *args, **kwargs)


@pytest.mark.slow
def test_a_pool_found_broken_at_submit_loses_no_run(tmp_path, monkeypatch):
    monkeypatch.setattr("scenarios.campaign.dispatch.ProcessPoolExecutor", _BreaksOnSecondSubmit)
    res = evaluate(
        SCENARIOS[:1], CONTROLLERS, tmp_path / "ev", factory=make_test_controller, workers=2, report=False
    )
    assert _BreaksOnSecondSubmit.built >= 2  # the pool was rebuilt ...
    by = {r["controller"]: r for r in res.rows}
    assert sorted(by) == sorted(CONTROLLERS)  # ... and every run finished
    assert all(r["status"] != "error" for r in res.rows), [r["error"] for r in res.rows]


def test_sigterm_stops_evaluate_and_stress_as_ctrl_c_does():
    """Both commands run inside ``_sigterm_as_interrupt``: a kill becomes the KeyboardInterrupt whose
    handling the tests above check (workers ended, finished runs kept), and the handler is restored."""
    from scenarios.cli import _sigterm_as_interrupt

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(KeyboardInterrupt), _sigterm_as_interrupt():
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(1000):  # the handler runs at the next bytecode; never reached in practice
            pass
    assert signal.getsignal(signal.SIGTERM) is before
