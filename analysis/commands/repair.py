"""``visemes repair SESSION``: rebuild a damaged project file from what can be read."""

from __future__ import annotations

import argparse

from analysis.errors import DamagedStoreError, StoreError


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "repair", help="rebuild a damaged project.sqlite from what can still be read",
        description="Check project.sqlite with SQLite's integrity check; when it is damaged, "
                    "move it aside as project.sqlite.damaged-<time> (nothing is deleted), copy "
                    "every row that can still be read into a new project file, and say what "
                    "was kept and what could not be read (compute that again). A healthy file "
                    "is left as it is.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.session.manifest import PROJECT_NAME, load_session
    from analysis.session.store import ProjectStore, repair_store

    try:
        session = load_session(args.session)
        path = session.project_path
        views = session.views
    except StoreError:
        raise
    if not path.exists():
        raise StoreError("project file not found: nothing to repair", path=path)
    try:
        ProjectStore(path, readonly=True).close()
    except DamagedStoreError:
        pass
    else:
        print(f"{path}: passes SQLite's integrity check: nothing to repair")
        return 0
    report = repair_store(path)
    print(f"{path}: rebuilt from the damaged {PROJECT_NAME}")
    for line in report.lines():
        print(f"  {line}")
    lost = [f"{kind}/{v}" for kind in ("calibration", "tracks") for v in views
            if not any(r == f"{kind}/{v}" or r.startswith(f"{kind}/{v}") for r in report.results)]
    if lost:
        print(f"  not found for the views: {', '.join(lost)} (`visemes calibrate`, "
              "`visemes track` compute them again; a person's corrections and labels kept "
              "above are applied again)")
    return 0
