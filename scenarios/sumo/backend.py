"""SUMO itself: whether it is installed, its binaries, and a running simulation (``libsumo`` in
process, fast, or a ``traci`` connection to a ``sumo`` process over a socket; never the GUI).
Install: ``pip install "levelk-acc[sumo]"``.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import itertools
import os
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path
from typing import Any

__all__ = [
    "INSTALL_HINT",
    "SumoError",
    "SumoNotAvailable",
    "SumoSim",
    "choose_backend",
    "require_sumo",
    "sumo_available",
    "sumo_binary",
    "sumo_home",
    "sumo_versions",
]

INSTALL_HINT = 'pip install "levelk-acc[sumo]"  (Eclipse SUMO: eclipse-sumo, libsumo, traci, sumolib)'


class SumoNotAvailable(RuntimeError):
    """SUMO's Python bindings (or its binaries) are missing; the message says how to install them."""


class SumoError(RuntimeError):
    """SUMO refused an input the project generated, or failed during a run (message names the step)."""


def sumo_home() -> Path | None:
    try:
        import sumo  # the eclipse-sumo wheel: binaries and data under sumo.SUMO_HOME

        return Path(sumo.SUMO_HOME)
    except ImportError:
        env = os.environ.get("SUMO_HOME")
        return Path(env) if env else None


def sumo_binary(name: str) -> str | None:
    home = sumo_home()
    if home is not None and (home / "bin" / name).is_file():
        return str(home / "bin" / name)
    return shutil.which(name)


def sumo_available() -> bool:
    """Whether a SUMO co-simulation can run here (``traci`` or ``libsumo``, and ``sumo`` + ``netconvert``)."""
    try:
        require_sumo()
    except SumoNotAvailable:
        return False
    return True


def require_sumo() -> None:
    """Raise :class:`SumoNotAvailable` with the install command unless SUMO can run."""
    missing = []
    try:
        importlib.import_module("traci")
    except ImportError:
        missing.append("the traci Python package")
    for name in ("sumo", "netconvert"):
        if sumo_binary(name) is None:
            missing.append(f"the {name} binary")
    if missing:
        raise SumoNotAvailable(
            f"--simulator sumo needs Eclipse SUMO, but {', '.join(missing)} "
            f"{'is' if len(missing) == 1 else 'are'} missing; install it with: {INSTALL_HINT}"
        )


def sumo_versions() -> dict[str, str]:
    """Versions of the SUMO packages (for the report's provenance)."""
    from importlib import metadata

    out = {}
    for pkg in ("eclipse-sumo", "libsumo", "traci", "sumolib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


_CONNECTION_IDS = itertools.count()


class SumoSim:
    """One running SUMO: ``api`` has the TraCI domains (``api.vehicle``, ``api.simulation``, …) whether
    it is the ``libsumo`` module (in process) or a ``traci`` connection (a ``sumo`` process)."""

    def __init__(self, args: Sequence[str], backend: str) -> None:
        binary = sumo_binary("sumo")
        if binary is None:
            raise SumoNotAvailable(f"the sumo binary is missing; install it with: {INSTALL_HINT}")
        cmd = [binary, *args]
        self.backend = backend
        if backend == "libsumo":
            import libsumo

            libsumo.start(cmd)
            self.api: Any = libsumo
        else:
            import traci

            label = f"levelk-{os.getpid()}-{next(_CONNECTION_IDS)}"
            with contextlib.redirect_stdout(io.StringIO()):  # traci prints " Retrying in 1 seconds"
                traci.start(cmd, label=label, stdout=subprocess.DEVNULL)
            self.api = traci.getConnection(label)
        self.closed = False

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            try:
                self.api.close()
            except Exception:  # closing a simulation that already ended must not hide the run's result
                pass


def choose_backend(requested: str) -> str:
    if requested == "traci":
        return "traci"
    try:
        importlib.import_module("libsumo")
        return "libsumo"
    except ImportError:
        if requested == "libsumo":
            raise SumoNotAvailable(f"libsumo is not importable; install it with: {INSTALL_HINT}") from None
        return "traci"
