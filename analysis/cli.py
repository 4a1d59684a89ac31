"""The ``visemes`` command: every step of the pipeline, headless.

Each step is a module in :mod:`analysis.commands` with a ``register(subparsers)``
function that adds its subcommand and sets ``func`` to the function that runs it.
A :class:`~analysis.errors.WorkbenchError` (or any ``ValueError``) becomes a
one-line message on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys
from typing import Sequence

import analysis
from analysis import commands
from analysis.errors import Cancelled

EXIT_USAGE = 2


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand found in :mod:`analysis.commands`."""
    parser = argparse.ArgumentParser(
        prog="visemes",
        description="Measure visual speech from stereo video and audio, build a database of "
                    "context-dependent visemes, and animate a face from it "
                    "(De Martino et al., 2006).")
    parser.add_argument("--version", action="version", version=f"%(prog)s {analysis.__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    modules = sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))
    for name in modules:
        module = importlib.import_module(f"analysis.commands.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except Cancelled:
        print("visemes: cancelled", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print("visemes: interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        message = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"visemes {args.command}: error: {message}", file=sys.stderr)
        return EXIT_USAGE
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
