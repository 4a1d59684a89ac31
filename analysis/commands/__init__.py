"""Subcommands of ``visemes``: one module a step, each with ``register(subparsers)``.

A module adds its parser with ``subparsers.add_parser(NAME, help=..., description=...)``
and ``set_defaults(func=run)``; ``run(args)`` returns an exit code (or None for 0) and
raises :class:`~analysis.errors.WorkbenchError` for bad input.
"""
