"""The provenance header of every report: version, git commit, date, machine, solver and library
versions, seed and fusion model."""

from __future__ import annotations

import datetime as _dt
import hashlib
import os
import platform
import socket
import subprocess
import sys
from collections.abc import Mapping
from importlib import metadata
from pathlib import Path
from typing import Any

from vehicle_models._version import __version__

__all__ = ["PACKAGES", "provenance", "utc_now"]

PACKAGES = (
    "casadi",
    "numpy",
    "scipy",
    "numba",
    "osqp",
    "scikit-learn",
    "control",
    "dask",
    "distributed",
    "matplotlib",
)


def _git(*args: str) -> str | None:
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", *args], cwd=root, capture_output=True, text=True, timeout=10, check=True
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return out


def _sha256(path: str) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _cpu_model() -> str:
    """The CPU's model name (Linux /proc/cpuinfo), else what platform knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def utc_now() -> str:
    """Now, UTC, to the second, ISO 8601 (the provenance's ``date_utc`` and ``finished_utc``)."""
    return _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()


def provenance(
    model: str | None = None, seed: int = 0, extra: Mapping[str, Any] | None = None
) -> dict[str, Any]:
    """Version, git commit, date (UTC), machine and solver/library versions of this evaluation."""
    commit = _git("rev-parse", "HEAD")
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            versions[pkg] = "not installed"
    try:
        import casadi as ca

        plugins = [p for p in ("ipopt", "osqp", "qpoases", "fatrop") if ca.has_nlpsol(p) or ca.has_conic(p)]
        versions["casadi_plugins"] = ", ".join(plugins)
    except Exception:  # pragma: no cover - casadi is a dependency
        pass
    prov: dict[str, Any] = {
        "levelk_acc_version": __version__,
        "git_commit": commit or "unknown (not a git checkout)",
        "git_dirty": bool(dirty) if dirty is not None else None,
        "date_utc": utc_now(),  # when it started
        "machine": {
            "hostname": socket.gethostname(),
            "platform": platform.platform(),
            "processor": _cpu_model(),
            "cpu_count": os.cpu_count(),
            "python": sys.version.split()[0],
        },
        "versions": versions,
        "seed": seed,
        "model": {"path": model, "sha256": _sha256(model)} if model else None,
    }
    if extra:
        prov.update(dict(extra))
    return prov
