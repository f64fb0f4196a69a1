"""The ``bvm`` command line. Each subcommand lives in its own module under ``bvm.commands``.

A command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

__all__ = ["main", "build_parser"]

#: Subcommand modules, in the order ``bvm --help`` lists them.
COMMAND_MODULES: tuple[str, ...] = (
    "bvm.commands.demo",
    "bvm.commands.run",
    "bvm.commands.sweep",
    "bvm.commands.grid_info",
    "bvm.commands.calibrate_stereo",
    "bvm.commands.calibrate_imu_camera",
    "bvm.commands.calibrate_audio",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="bvm", description="Bayesian Volumetric Map: active multimodal perception"
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module_name in COMMAND_MODULES:
        module = importlib.import_module(module_name)
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, FileExistsError) as exc:
        # Bad input (a malformed scenario, a bad option value, an existing output folder):
        # one clear line, not a traceback.
        print(f"bvm {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
