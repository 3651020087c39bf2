"""The dependency audit (issue 10): the offline check can fail, and the default install passes it."""

import builtins
import json

import pytest
from packaging.specifiers import SpecifierSet

from scenarios.audit import Advisory, dependency_closure, load_advisories, offline_audit, run_audit
from scenarios.cli import main


def test_advisory_table_loads():
    reviewed, advisories = load_advisories()
    assert reviewed != "unknown" and len(advisories) >= 20
    assert all(a.affected for a in advisories)


def test_offline_check_flags_an_affected_version():
    adv = (Advisory("setuptools", "CVE-2025-47273", SpecifierSet("<78.1.1"), "path traversal"),)
    assert [f.advisory.id for f in offline_audit({"setuptools": "65.5.0"}, adv)] == ["CVE-2025-47273"]
    assert offline_audit({"setuptools": "80.9.0"}, adv) == []
    assert offline_audit({"setuptools": None}, adv) == []  # required but absent: nothing to flag


def test_default_install_has_no_known_vulnerable_dependency():
    closure = dependency_closure()
    assert closure.get("numpy") and closure.get("casadi")  # the walk really follows requirements
    assert "commonroad-io" not in closure  # an extra, not in the default install
    report = run_audit()
    assert report["offline_findings"] == [], report["offline_findings"]
    assert report["ok"] is True


def test_audit_command(capsys, tmp_path):
    assert main(["audit"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["packages"]["numpy"]
    # a table that declares every numpy vulnerable makes the command fail with status 1
    table = tmp_path / "adv.toml"
    table.write_text('reviewed = "test"\n[[advisory]]\npackage = "numpy"\nid = "TEST-1"\naffected = ">=0"\n')
    assert main(["audit", "--advisories", str(table)]) == 1
    assert json.loads(capsys.readouterr().out)["offline_findings"][0]["id"] == "TEST-1"


def test_commonroad_extra_missing_says_how_to_install(monkeypatch, tmp_path):
    from prediction.data.commonroad import load_commonroad_xml
    from prediction.guards import DataFormatError

    real_import = builtins.__import__

    def no_commonroad(name, *args, **kwargs):
        if name.startswith("commonroad"):
            raise ImportError("no commonroad")
        return real_import(name, *args, **kwargs)

    xml = tmp_path / "s.xml"
    xml.write_text('<?xml version="1.0"?><commonRoad></commonRoad>')
    monkeypatch.setattr(builtins, "__import__", no_commonroad)
    with pytest.raises(DataFormatError, match=r"levelk-acc\[commonroad\]"):
        load_commonroad_xml(xml)
