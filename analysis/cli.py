"""The ``visemes`` command: every step of the pipeline, headless.

Each step is a module in :mod:`analysis.commands` with a ``register(subparsers)``
function that adds its subcommand and sets ``func`` to the function that runs it.
A :class:`~analysis.errors.WorkbenchError` (bad input) becomes a one-line
message on stderr and exit code 2, never a traceback; any other exception is a
bug, reported in one line with exit code 1 (``--debug`` shows the traceback).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from typing import Sequence

import analysis
from analysis import commands
from analysis.errors import Cancelled, WorkbenchError

EXIT_USAGE = 2
EXIT_INTERNAL = 1


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand found in :mod:`analysis.commands`."""
    parser = argparse.ArgumentParser(
        prog="visemes",
        description="Measure visual speech from stereo video and audio, build a database of "
                    "context-dependent visemes, and animate a face from it "
                    "(De Martino et al., 2006).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {analysis.__version__}")
    parser.add_argument("--debug", action="store_true",
                        help="show the traceback of an internal error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    modules = sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))
    for name in modules:
        module = importlib.import_module(f"analysis.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code.

    Exit codes: 0 success, 2 bad input (a one-line message naming the file
    and the problem), 1 an internal error (a bug: one line, and the
    traceback with ``--debug``), 130 cancelled.
    """
    try:
        parser = build_parser()     # seconds of imports on a busy machine: Ctrl-C may come
    except KeyboardInterrupt:
        print("visemes: cancelled", file=sys.stderr)
        return 130
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except (Cancelled, KeyboardInterrupt):
        print(f"visemes {args.command}: cancelled", file=sys.stderr)
        return 130
    except (WorkbenchError, FileNotFoundError, IsADirectoryError, NotADirectoryError,
            PermissionError) as exc:
        print(f"visemes {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:
        if args.debug:
            raise
        print(f"visemes {args.command}: internal error: {type(exc).__name__}: {_one_line(exc)} "
              "(a bug in the workbench; run again with --debug for the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL
    return int(result or 0)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


if __name__ == "__main__":
    sys.exit(main())
