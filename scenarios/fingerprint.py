"""Closed-loop fingerprints: has a change altered any number the closed loop computes?

``levelk-acc fingerprint OUT.json [--compare BEFORE.json] [--seconds S] [--workers N]`` (also
``python -m scenarios.fingerprint``)
runs the default suite's scenarios and the ``bench sim`` scenario for ``S`` simulated seconds each
(default 40) under ``mpc-cv``, ``mpc-levelk`` (the default fusion model) and ``mpc-oracle``, and
writes one SHA-256 per run over the bytes of its recorded series (time, position, speed,
acceleration, command, gap, fuel rate, lead speed). With ``--compare`` it lists the runs whose
fingerprint differs from the earlier file's and exits 1 if any does.

A speed-up meant to keep every number (docs/performance.md) is checked this way: fingerprint before,
change, fingerprint after with ``--compare``. Timings are not part of a fingerprint.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

__all__ = [
    "CONTROLLERS",
    "SERIES",
    "add_arguments",
    "compare",
    "fingerprint_run",
    "fingerprints",
    "main",
    "run",
]

CONTROLLERS = ("mpc-cv", "mpc-levelk", "mpc-oracle")
SERIES = ("t", "x", "v", "a", "a_cmd", "gap", "fuel_rate", "lead_v")


def _scenarios(seconds: float):
    from scenarios.bench import bench_scenario
    from scenarios.spec import default_suite

    return [replace(s, duration=min(s.duration, seconds)) for s in default_suite()] + [
        bench_scenario(seconds, 0)
    ]


def fingerprint_run(index: int, controller: str, seconds: float) -> dict[str, object]:
    """The fingerprint of scenario ``index`` (of the default suite, then the bench scenario) under
    ``controller``: ``{"scenario", "controller", "steps", "sha256"}``."""
    from scenarios.controllers import ControllerSpec, build_controller
    from scenarios.default_model import default_model_path
    from scenarios.evaluate import _limit_threads
    from scenarios.simulator import run_scenario

    _limit_threads()
    scenario = _scenarios(seconds)[index]
    model = str(default_model_path(train=False)) if controller == "mpc-levelk" else None
    result = run_scenario(scenario, build_controller(ControllerSpec(controller, model=model)), seed=0)
    digest = hashlib.sha256()
    for name in SERIES:
        digest.update(name.encode())
        digest.update(np.ascontiguousarray(result.series[name], dtype=float).tobytes())
    return {
        "scenario": scenario.title,
        "controller": controller,
        "steps": len(result.series["t"]),
        "sha256": digest.hexdigest(),
    }


def _one(job: tuple[int, str, float]) -> dict[str, object]:
    return fingerprint_run(*job)


def fingerprints(seconds: float = 40.0, workers: int = 2) -> list[dict[str, object]]:
    """Every run's fingerprint (module docstring), in a fixed order."""
    if not seconds > 0:
        raise ValueError(f"fingerprints: seconds must be positive, got {seconds!r}")
    from scenarios.default_model import default_model_path

    default_model_path(train=True)  # train once here, not in every worker
    jobs = [(i, c, float(seconds)) for i in range(len(_scenarios(seconds))) for c in CONTROLLERS]
    if workers <= 1:
        return [_one(j) for j in jobs]
    with ProcessPoolExecutor(workers) as pool:
        return list(pool.map(_one, jobs))


def compare(before: list[dict], after: list[dict]) -> list[str]:
    """Lines naming each run whose fingerprint differs (or that only one side has)."""
    key = lambda r: (r["scenario"], r["controller"])  # noqa: E731
    old = {key(r): r for r in before}
    new = {key(r): r for r in after}
    out = []
    for k in sorted(set(old) | set(new)):
        if k not in old or k not in new:
            out.append(f"{k[0]} / {k[1]}: only in {'the new' if k in new else 'the earlier'} file")
        elif (old[k]["sha256"], old[k]["steps"]) != (new[k]["sha256"], new[k]["steps"]):
            out.append(f"{k[0]} / {k[1]}: differs")
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``levelk-acc fingerprint`` / ``python -m scenarios.fingerprint``."""
    p.add_argument("out", type=Path, help="where to write the fingerprints (JSON)")
    p.add_argument("--compare", type=Path, default=None, help="an earlier fingerprint file")
    p.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per run (default 40)")
    p.add_argument("--workers", type=int, default=2, help="parallel runs (default 2)")


def run(args: argparse.Namespace) -> int:
    """Fingerprint, write, compare (module docstring); 1 if a run differs from ``--compare``'s."""
    before = None
    if args.compare is not None:
        try:
            before = json.loads(Path(args.compare).read_text())
        except (OSError, ValueError) as exc:
            raise ValueError(f"--compare {args.compare}: {exc}") from None
        if not isinstance(before, list) or not all(isinstance(r, dict) and "sha256" in r for r in before):
            raise ValueError(f"--compare {args.compare}: not a fingerprint file")
    runs = fingerprints(args.seconds, args.workers)
    Path(args.out).write_text(json.dumps(runs, indent=1) + "\n")
    print(f"{len(runs)} run(s) fingerprinted into {args.out}")
    if before is None:
        return 0
    diff = compare(before, runs)
    for line in diff:
        print(line)
    print(f"{len(runs) - len(diff)} of {len(runs)} identical" if diff else f"all {len(runs)} runs identical")
    return 1 if diff else 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m scenarios.fingerprint", description=__doc__.split("\n\n")[0])
    add_arguments(ap)
    try:
        return run(ap.parse_args(argv))
    except (OSError, ValueError) as exc:
        print(f"fingerprint: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
