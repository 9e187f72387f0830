"""The `sportscap` command line: assembles one sub-app per pipeline package and turns errors into one line.

No logic lives here: each command module under `commands/` parses its options, calls one library function
and prints. Heavy imports (torch, cv2, pyvista) happen inside commands, so `sportscap --help` stays fast.
"""
from __future__ import annotations

import logging
import os
import sys

import typer

try:  # typer >= 0.26 vendors click under typer._click; older typer depends on click itself
    from typer._click import exceptions as _click_exc
except ImportError:  # pragma: no cover - depends on the installed typer
    from click import exceptions as _click_exc

from commands import REGISTRY
from core.errors import SportscapError
from core.version import __version__

app = typer.Typer(
    name="sportscap",
    help="Turn motion-capture sessions into SportsCap motion priors: capture, ingest, fit, build priors, train.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _version_callback(value: bool) -> None:
    if value:
        typer.echo(f"sportscap {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version_callback, is_eager=True, help="Print the version and exit."
    ),
) -> None:
    """Turn motion-capture sessions into SportsCap motion priors: capture, ingest, fit, build priors, train."""


for _name, _register in REGISTRY:
    _register(app, _name)


class _OneLineFormatter(logging.Formatter):
    """Library warnings reach the user as `sportscap: warning: ...`, one line each."""

    def format(self, record: logging.LogRecord) -> str:
        return f"sportscap: {record.levelname.lower()}: {' '.join(record.getMessage().split())}"


class _StderrHandler(logging.StreamHandler):
    """Writes to whatever sys.stderr is at the time of the record (tests and tools swap it)."""

    def __init__(self) -> None:
        super().__init__()

    @property
    def stream(self):  # type: ignore[override]
        return sys.stderr

    @stream.setter
    def stream(self, value) -> None:
        pass


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """Python warnings (numpy, h5py, ours) as `sportscap: warning: ...` too, with where they came from."""
    logging.getLogger("py.warnings").warning("%s (%s at %s:%s)", message, category.__name__,
                                             os.path.basename(filename), lineno)


def _configure_logging(own_process: bool = False) -> None:
    if own_process:  # not when called in-process by a test or a tool: their warning capture stays theirs
        import warnings

        warnings.showwarning = _show_warning
    root = logging.getLogger()
    if any(isinstance(h, _StderrHandler) for h in root.handlers):
        return
    handler = _StderrHandler()
    handler.setFormatter(_OneLineFormatter())
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if os.environ.get("SPORTSCAP_DEBUG") else logging.WARNING)


def main(argv: list[str] | None = None) -> int:
    """Console entry point. Returns the exit code (0 ok, 1 user error, 2 usage error, 130 interrupted)."""
    _configure_logging(own_process=argv is None)
    command = typer.main.get_command(app)
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        # Without standalone mode click returns (not raises) the code of typer.Exit(code) raised in a command.
        rc = command.main(args=args, prog_name="sportscap", standalone_mode=False)
    except typer.Exit as exc:  # --help, --version, typer.Exit(code)
        return int(exc.exit_code or 0)
    except getattr(_click_exc, "NoArgsIsHelpError", ()) as exc:  # a bare group: show its help
        typer.echo(exc.ctx.get_help() if exc.ctx is not None else "")
        return 0
    except _click_exc.UsageError as exc:
        where = exc.ctx.command_path if exc.ctx is not None else "sportscap"
        typer.echo(f"{where}: error: {exc.format_message()} (see '{where} --help')", err=True)
        return 2
    except SportscapError as exc:
        typer.echo(f"sportscap: error: {exc}", err=True)
        return exc.exit_code
    except (typer.Abort, KeyboardInterrupt):
        typer.echo("sportscap: interrupted", err=True)
        return 130
    except BrokenPipeError:  # `sportscap ... | head`
        return 0
    return rc if isinstance(rc, int) and not isinstance(rc, bool) else 0


if __name__ == "__main__":
    sys.exit(main())
