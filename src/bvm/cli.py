"""The ``bvm`` command line. Each subcommand lives in its own module under ``bvm.commands``.

A command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
Every failure is one line, ``bvm <command>: error: <what to fix>``, and exit status 2 (set
``BVM_TRACEBACK=1`` to see the traceback instead); an interrupted run exits with 130 (Ctrl-C)
or 143 (SIGTERM) after saving what it computed.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from importlib.metadata import PackageNotFoundError, version

__all__ = ["main", "build_parser"]

#: Exit status of a command that failed on its input (argparse's convention).
EXIT_BAD_INPUT = 2
#: Exit status after Ctrl-C when no signal number is known (128 + SIGINT).
EXIT_INTERRUPTED = 130
#: Set to 1 to get tracebacks instead of one-line errors.
TRACEBACK_ENV = "BVM_TRACEBACK"
#: Exceptions that mean "the input or the environment is wrong": their message is the error.
_INPUT_ERRORS = (ValueError, TypeError, KeyError, OSError, EOFError)

#: Subcommand modules, in the order ``bvm --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "bvm.commands.demo",
    "bvm.commands.run",
    "bvm.commands.sweep",
    "bvm.commands.grid_info",
    "bvm.commands.calibrate_stereo",
    "bvm.commands.calibrate_imu_camera",
    "bvm.commands.calibrate_audio",
    "bvm.commands.adapt_audio",
    "bvm.commands.replay",
    "bvm.commands.export",
)


class _Parser(argparse.ArgumentParser):
    """argparse with the one-line error of every other failure (no usage block)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="bvm", description="Bayesian Volumetric Map: active multimodal perception"
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    for module_name in COMMAND_MODULES:
        module = importlib.import_module(module_name)
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def _version() -> str:
    try:
        return version("bvm")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree without install
        return "unknown (not installed)"


def error_line(command: str, exc: BaseException) -> str:
    """The one line a failure prints: the message, with the exception's kind where it helps."""
    message = str(exc) if str(exc) else type(exc).__name__
    if not isinstance(exc, _INPUT_ERRORS):
        message = f"{type(exc).__name__}: {message} (set {TRACEBACK_ENV}=1 to see where)"
    elif isinstance(exc, KeyError):
        message = f"missing key {message}"
    return f"bvm {command}: error: {message}"


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a bad option (already printed)
        return exc.code if isinstance(exc.code, int) else EXIT_BAD_INPUT
    try:
        return int(args._run(args))
    except KeyboardInterrupt as exc:
        print("interrupted", file=sys.stderr)
        return 128 + getattr(exc, "signum", EXIT_INTERRUPTED - 128)
    except Exception as exc:  # noqa: BLE001 - every failure is one line (module docstring)
        if os.environ.get(TRACEBACK_ENV) == "1":
            raise
        print(error_line(args.command, exc), file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
