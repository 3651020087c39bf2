import json
import subprocess
import sys

from scenarios.cli import main


def _exit_code(argv: list[str]) -> int | str | None:
    """The exit status of ``levelk-acc ARGV``: what main() returns, or the code of the SystemExit it
    raises (argparse's --version and --help exit)."""
    try:
        return main(argv)
    except SystemExit as exc:
        return exc.code


def test_version_and_help(capsys):
    assert _exit_code(["--version"]) == 0
    assert "levelk-acc" in capsys.readouterr().out
    out = subprocess.run(
        [sys.executable, "-m", "scenarios.cli", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert "truck" in out


def test_truck_command(capsys):
    assert main(["truck", "--speeds-kmh", "72,90"]) == 0
    table = json.loads(capsys.readouterr().out)
    rates = [row["evaluation_fuel_g_per_s"] for row in table["rows"]]
    assert rates == [4.4289, 6.9219]


def test_user_errors_are_one_line(capsys):
    assert main(["truck", "--speeds-kmh", "fast"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not a list of numbers" in err
    assert main(["truck", "--speeds-kmh", "-5"]) == 2
    assert "outside" in capsys.readouterr().err
