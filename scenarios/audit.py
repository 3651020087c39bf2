"""Dependency audit: no dependency of the default install with a known vulnerability.

Two checks, both reported by ``levelk-acc audit``:

* **Offline** (always; the gate in the tests): walk the *installed* dependency closure of the
  ``levelk-acc`` distribution — its default requirements, no extras, environment markers evaluated,
  requested extras of dependencies followed — and compare every installed version with the advisory
  table shipped in ``scenarios/data/advisories.toml`` (PEP 440 specifier sets). The table is a floor
  reviewed on the date it records; it cannot know advisories published after that date.
* **Online** (``--online``): run ``pip-audit`` on the same pinned set when it is installed and a
  vulnerability service answers. On a machine whose package index is a mirror without the
  vulnerability API (this project's build machines), pip-audit answers "not found on PyPI" for every
  package; the report says so instead of claiming a clean result.

Findings of the first audit, acted on in ``pyproject.toml``: ``osqp`` needs ``setuptools`` at run time
and a new Python 3.11 virtual environment already holds setuptools 65.5.0 (CVE-2024-6345,
CVE-2025-47273), which pip keeps unless asked for more, so the project requires ``setuptools>=78.1.1``;
``commonroad-io`` pins ``protobuf==3.20.2`` (CVE-2025-4565), so CommonRoad support is the optional
extra ``levelk-acc[commonroad]`` (the project parses CommonRoad XML, never protobuf messages).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from importlib import metadata, resources
from pathlib import Path

from packaging.requirements import Requirement
from packaging.specifiers import SpecifierSet
from packaging.utils import canonicalize_name
from packaging.version import InvalidVersion, Version

__all__ = ["Advisory", "Finding", "dependency_closure", "load_advisories", "offline_audit", "run_audit"]

DISTRIBUTION = "levelk-acc"


@dataclass(frozen=True)
class Advisory:
    package: str
    id: str
    affected: SpecifierSet
    summary: str


@dataclass(frozen=True)
class Finding:
    package: str
    version: str
    advisory: Advisory


def load_advisories(path: str | Path | None = None) -> tuple[str, tuple[Advisory, ...]]:
    """The advisory table (review date, entries); ``path`` defaults to the packaged table."""
    if path is None:
        text = resources.files("scenarios").joinpath("data/advisories.toml").read_text("utf-8")
        source = "scenarios/data/advisories.toml"
    else:
        text = Path(path).read_text("utf-8")
        source = str(path)
    try:
        data = tomllib.loads(text)
        entries = tuple(
            Advisory(
                package=canonicalize_name(e["package"]),
                id=str(e["id"]),
                affected=SpecifierSet(e["affected"]),
                summary=str(e.get("summary", "")),
            )
            for e in data.get("advisory", [])
        )
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{source}: not a valid advisory table ({exc})") from None
    return str(data.get("reviewed", "unknown")), entries


def dependency_closure(root: str = DISTRIBUTION, extras: tuple[str, ...] = ()) -> dict[str, str | None]:
    """Installed versions of ``root`` and everything its requirements pull in (``None``: required but
    not installed, e.g. a platform-specific dependency)."""
    seen: dict[str, str | None] = {}
    todo: list[tuple[str, tuple[str, ...]]] = [(root, tuple(extras))]
    expanded: set[tuple[str, str]] = set()
    while todo:
        name, wanted = todo.pop()
        key = canonicalize_name(name)
        try:
            dist = metadata.distribution(name)
        except metadata.PackageNotFoundError:
            seen.setdefault(key, None)
            continue
        seen[key] = dist.version
        for extra in ("", *wanted):
            if (key, extra) in expanded:
                continue
            expanded.add((key, extra))
            for line in dist.requires or []:
                req = Requirement(line)
                if req.marker is not None and not req.marker.evaluate({"extra": extra}):
                    continue
                if req.marker is None and extra:
                    continue  # unconditional requirements were taken with extra ""
                todo.append((req.name, tuple(sorted(req.extras))))
    return seen


def offline_audit(closure: dict[str, str | None], advisories: tuple[Advisory, ...]) -> list[Finding]:
    """Installed versions in ``closure`` that an advisory's affected range contains."""
    findings = []
    for adv in advisories:
        version = closure.get(adv.package)
        if version is None:
            continue
        try:
            v = Version(version)
        except InvalidVersion:
            continue
        if adv.affected.contains(v, prereleases=True):
            findings.append(Finding(adv.package, version, adv))
    return findings


def _online(closure: dict[str, str | None]) -> dict:
    beside = Path(sys.executable).parent / "pip-audit"  # installed in this environment, not on PATH
    exe = str(beside) if beside.exists() else shutil.which("pip-audit")
    if exe is None:
        return {"ran": False, "reason": "pip-audit is not installed (pip install pip-audit)"}
    pins = [f"{k}=={v}" for k, v in sorted(closure.items()) if v and k != canonicalize_name(DISTRIBUTION)]
    with tempfile.NamedTemporaryFile("w", suffix=".txt", delete=False) as fh:
        fh.write("\n".join(pins) + "\n")
        req_file = fh.name
    try:
        proc = subprocess.run(
            [exe, "--no-deps", "--disable-pip", "-r", req_file, "-f", "json", "--progress-spinner", "off"],
            capture_output=True,
            text=True,
            timeout=600,
            check=False,
        )
    except subprocess.TimeoutExpired:
        return {"ran": False, "reason": "pip-audit did not finish within 600 s"}
    finally:
        Path(req_file).unlink(missing_ok=True)
    try:
        report = json.loads(proc.stdout or "{}")
    except json.JSONDecodeError:
        return {"ran": False, "reason": f"pip-audit failed: {proc.stderr.strip()[-300:]}"}
    deps = report.get("dependencies", [])
    skipped = [d for d in deps if d.get("skip_reason")]
    vulns = [
        {"package": d["name"], "version": d.get("version"), "ids": [v["id"] for v in d.get("vulns", [])]}
        for d in deps
        if d.get("vulns")
    ]
    if deps and len(skipped) == len(deps):
        return {
            "ran": False,
            "reason": "no vulnerability service answered: pip-audit could not audit any "
            "package (" + skipped[0].get("skip_reason", "") + ")",
        }
    return {"ran": True, "audited": len(deps) - len(skipped), "skipped": len(skipped), "vulnerable": vulns}


def run_audit(online: bool = False, advisories_path: str | Path | None = None) -> dict:
    """The audit report: the closure, the offline findings and (optionally) pip-audit's result."""
    reviewed, advisories = load_advisories(advisories_path)
    closure = dependency_closure()
    findings = offline_audit(closure, advisories)
    report = {
        "distribution": DISTRIBUTION,
        "packages": {k: v for k, v in sorted(closure.items())},
        "advisory_table_reviewed": reviewed,
        "advisories_checked": len(advisories),
        "offline_findings": [
            {
                "package": f.package,
                "version": f.version,
                "id": f.advisory.id,
                "affected": str(f.advisory.affected),
                "summary": f.advisory.summary,
            }
            for f in findings
        ],
    }
    if online:
        report["online"] = _online(closure)
    report["ok"] = not findings and not (online and report["online"].get("vulnerable"))
    return report
