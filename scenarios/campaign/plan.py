"""The plan of a campaign: one :class:`RunSpec` per scenario × controller, with its key and digest.

A run's ``digest`` hashes everything that determines its result — the scenario (as TOML), the
controller and its options, the fusion model file, the seed, the simulator options, the project's
version and source code (:func:`code_digest`) and, for SUMO runs, the simulator and the scenario's
SUMO demand — so that ``--resume`` can tell a finished run of this very plan from a stale one.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from scenarios.controllers import ControllerSpec
from scenarios.sim import SimOptions
from scenarios.spec import Scenario, scenarios_to_toml
from vehicle_models._version import __version__

__all__ = ["CODE_PACKAGES", "SIMULATORS", "RunSpec", "code_digest", "file_digest", "plan_runs"]

# The closed loops a run can use: the project's simulator, or SUMO's traffic (scenarios.sumo).
SIMULATORS: tuple[str, ...] = ("project", "sumo")
CODE_PACKAGES = ("vehicle_models", "prediction", "acc_mpc", "scenarios")


@dataclass(frozen=True)
class RunSpec:
    """One run to do: plain data (picklable), with a ``key`` (file name) and a ``digest`` of
    everything that determines its result (scenario, controller, model file, seed, options, the
    project's version and source code)."""

    scenario: Scenario
    controller: ControllerSpec
    seed: int
    options: SimOptions
    key: str
    digest: str
    simulator: str = "project"  # "sumo" runs the scenario in SUMO (scenarios.sumo)


def file_digest(path: str | None) -> str:
    """SHA-256 (hex) of the file at ``path``, ``"none"`` when ``path`` is ``None``."""
    if path is None:
        return "none"
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def code_digest() -> str:
    """SHA-256 (16 hex digits) of the project's source and package data: a run made by other code is
    not "finished" for ``--resume`` (the controllers and the predictor change what a run gives)."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256()
    for pkg in CODE_PACKAGES:
        folder = root / pkg
        for path in sorted(folder.rglob("*")):
            if (
                path.suffix in (".py", ".toml", ".json")
                and "__pycache__" not in path.parts
                and path.is_file()
            ):
                h.update(str(path.relative_to(root)).encode())
                h.update(b"\0")
                h.update(path.read_bytes())
    return h.hexdigest()[:16]


def check_simulator(simulator: str) -> None:
    """Raise ``ValueError`` unless ``simulator`` is one of :data:`SIMULATORS`."""
    if simulator not in SIMULATORS:
        raise ValueError(f"--simulator must be one of {', '.join(SIMULATORS)}, got {simulator!r}")


def plan_runs(
    scenarios: Sequence[Scenario],
    controllers: Sequence[str],
    *,
    seed: int = 0,
    options: SimOptions | None = None,
    model: str | None = None,
    controller_options: Mapping[str, Mapping[str, Any]] | None = None,
    simulator: str = "project",
) -> list[RunSpec]:
    """One :class:`RunSpec` per scenario × controller, in suite order then controller order."""
    check_simulator(simulator)
    opts = options or SimOptions()
    model_digest = file_digest(model)
    code = code_digest()
    specs = []
    for sc in scenarios:
        sc_text = scenarios_to_toml([sc])
        for name in controllers:
            cspec = ControllerSpec(
                name=name,
                model=model if name == "mpc-levelk" else None,
                options=dict((controller_options or {}).get(name, {})),
            )
            h = hashlib.sha256()
            for part in (
                __version__,
                code,
                sc_text,
                name,
                model_digest if name == "mpc-levelk" else "",
                repr(sorted(cspec.options.items())),
                str(seed),
                repr(opts),
                *(() if simulator == "project" else (simulator, repr(getattr(sc, "sumo", None)))),
            ):
                h.update(part.encode())
                h.update(b"\0")
            specs.append(
                RunSpec(
                    scenario=sc,
                    controller=cspec,
                    seed=int(seed),
                    options=opts,
                    key=f"{sc.slug}__{name}",
                    digest=h.hexdigest()[:16],
                    simulator=simulator,
                )
            )
    return specs
