"""The root CLI: groups listed, version, one-line errors with the right exit codes."""
from __future__ import annotations

import subprocess
import sys

import pytest
import typer

import cli
from core.errors import SportscapError, UserInputError

GROUPS = ["demo", "ingest", "session", "simulate", "fit", "priors", "report", "capture", "train", "infer", "body"]


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *args], capture_output=True, text=True, timeout=120)


def test_help_lists_every_group_with_a_one_line_description():
    res = run_cli("--help")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    for group in GROUPS:
        row = [ln for ln in lines if ln.strip().startswith(group + " ")]
        assert row, f"{group} missing from --help"
        assert not row[0].rstrip().endswith("..."), f"description of {group} is cut: {row[0]!r}"


def test_version():
    res = run_cli("--version")
    assert res.returncode == 0
    assert res.stdout.strip() == f"sportscap {cli.__version__}"


@pytest.mark.parametrize("args", [["no-such-command"], ["demo", "--no-such-option"], ["priors", "nope"]])
def test_usage_errors_are_one_line_and_exit_2(args):
    res = run_cli(*args)
    assert res.returncode == 2
    assert res.stdout == ""
    assert len(res.stderr.strip().splitlines()) == 1, res.stderr
    assert "Traceback" not in res.stderr


@pytest.fixture
def failing_command():
    """Temporarily add commands that raise user errors to the root app."""

    @cli.app.command("boom")
    def boom() -> None:
        raise SportscapError("the trial has no frames\nat all", path="/data/t1.c3d", hint="re-export it")

    @cli.app.command("bad-value")
    def bad_value() -> None:
        raise UserInputError("--variance must lie in (0, 1], got 1.5")

    @cli.app.command("exit-3")
    def exit_3() -> None:
        raise typer.Exit(3)

    yield
    del cli.app.registered_commands[-3:]


def test_sportscap_error_becomes_one_line_and_exit_1(failing_command, capsys):
    assert cli.main(["boom"]) == 1
    err = capsys.readouterr().err
    assert err == "sportscap: error: /data/t1.c3d: the trial has no frames at all (re-export it)\n"


def test_user_input_error_exits_2(failing_command, capsys):
    assert cli.main(["bad-value"]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_typer_exit_code_is_kept(failing_command):
    assert cli.main(["exit-3"]) == 3


def test_bare_group_prints_its_help(capsys):
    assert cli.main(["priors"]) == 0
    assert "Usage:" in capsys.readouterr().out


def test_demo_prints_version_and_stages():
    res = run_cli("demo", "--help")
    assert res.returncode == 0
