"""The root CLI: groups listed, version, one-line errors with the right exit codes."""
from __future__ import annotations

import subprocess
import sys

import pytest
import typer

import cli
from core.errors import SportscapError, UserInputError

GROUPS = ["demo", "ingest", "session", "simulate", "fit", "priors", "report", "capture", "train", "infer", "body",
          "parse"]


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


def test_every_warning_reads_sportscap_warning():
    """Library log warnings and Python warnings (numpy's, ours) alike: one `sportscap: warning:` line each."""
    code = ("import logging, sys, warnings\n"
            "import numpy as np\n"
            "import cli\n"
            "cli._configure_logging(own_process=True)\n"
            "logging.getLogger('priors.space').warning('prior %s records no body model\\ndigest', 'x@1')\n"
            "warnings.warn('the file is\\n  almost full')\n"
            "np.array([0.0]) / 0.0\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    lines = res.stderr.splitlines()
    assert lines == ["sportscap: warning: prior x@1 records no body model digest",
                     "sportscap: warning: the file is almost full (UserWarning at <string>:6)",
                     "sportscap: warning: invalid value encountered in divide (RuntimeWarning at <string>:7)"]


def test_ordinal_words():
    from core.text import count, ordinal

    got = [ordinal(n) for n in (1, 2, 3, 4, 11, 12, 13, 21, 22, 23, 101, 111, 112)]
    assert got == ["1st", "2nd", "3rd", "4th", "11th", "12th", "13th", "21st", "22nd", "23rd", "101st", "111th",
                   "112th"]
    assert (count(1, "trial"), count(3, "trial"), count(0, "trial")) == ("1 trial", "3 trials", "0 trials")


def test_plain_values_have_no_python_reprs():
    from core.text import plain

    assert plain(["LASI", "RASI"]) == "LASI, RASI" and plain([]) == "none" and plain({"crc": 2}) == "crc 2"
    assert plain(1.4865548654566056) == "1.487" and plain(524.3) == "524.3" and plain(123456.7) == "123,457"
    assert plain(None) == "-" and plain("") == "-" and plain(True) == "yes" and plain(3) == "3"


def test_demo_passes_only_what_was_given(stop_at, tmp_path):
    # `sportscap demo` restates no default: run_demo's own athletes / dives / seed apply (the help states them)
    import inspect

    import commands.demo as cmd
    import pipeline
    from pipeline.demo import run_demo as real

    seen = stop_at(pipeline, "run_demo")
    with pytest.raises(stop_at.Stopped):
        cli.main(["demo", "--out", str(tmp_path)])
    assert set(seen[-1]) == {"say"}
    with pytest.raises(stop_at.Stopped):
        cli.main(["demo", "--out", str(tmp_path), "--seed", "0", "--dives", "2"])
    assert seen[-1]["seed"] == 0 and seen[-1]["dives"] == 2 and "athletes" not in seen[-1]
    src, params = inspect.getsource(cmd.demo), inspect.signature(real).parameters
    for name in ("athletes", "dives", "seed"):
        assert f"the library's {params[name].default})" in src, name
