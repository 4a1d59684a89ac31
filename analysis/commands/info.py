"""``visemes info SESSION``: what a session holds and what has been computed."""

from __future__ import annotations

import argparse
import json

from analysis.session.manifest import load_session
from analysis.session.store import KNOWN_KINDS, ProjectStore


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("info", help="show what a session holds and what has been computed",
                       description="Show the session's media, markers and prompts, and which "
                                   "pipeline steps have results in its project file.")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("--json", action="store_true", help="print a JSON object instead of text")
    p.set_defaults(func=run)


def session_info(folder: str) -> dict:
    """A summary of the session folder as a JSON-ready dict."""
    session = load_session(folder)
    info = {
        "folder": str(session.folder),
        "fps": session.fps,
        "cameras": {n: {"video": c.video.name, "start_frame": c.start_frame}
                    for n, c in session.cameras.items()},
        "audio": session.audio.name if session.audio else None,
        "helmet": session.helmet_path.name,
        "markers": list(session.markers),
        "prompts": list(session.prompts),
        "labels_file": session.labels_path.is_file(),
        "truth_file": session.truth_path.is_file(),
        "project": None,
    }
    if session.project_path.exists():
        store = ProjectStore(session.project_path, readonly=True)
        try:
            summary = store.summary()
            info["project"] = {"schema_version": store.schema_version, "results": summary}
        finally:
            store.close()
    return info


def run(args: argparse.Namespace) -> int:
    info = session_info(args.session)
    if args.json:
        print(json.dumps(info, indent=1, ensure_ascii=False))
        return 0
    print(f"session  {info['folder']}")
    print(f"fps      {info['fps']:g}")
    for name, cam in info["cameras"].items():
        print(f"camera   {name}: {cam['video']} (starts at session frame {cam['start_frame']})")
    print(f"audio    {info['audio'] or '(none: audio inside the videos)'}")
    print(f"helmet   {info['helmet']}")
    print(f"markers  {' '.join(info['markers'])}")
    print(f"prompts  {len(info['prompts'])}: {' '.join(info['prompts'][:12])}"
          + (" ..." if len(info["prompts"]) > 12 else ""))
    print(f"labels   {'labels.json' if info['labels_file'] else 'none'}")
    if info["truth_file"]:
        print("truth    truth.json (simulated session)")
    project = info["project"]
    if project is None:
        print("project  none yet (nothing computed)")
        return 0
    print(f"project  project.sqlite, schema {project['schema_version']}")
    results = project["results"]
    kinds = sorted(set(k.split("/")[0] for k in results), key=lambda k: (
        KNOWN_KINDS.index(k) if k in KNOWN_KINDS else len(KNOWN_KINDS), k))
    if not kinds:
        print("         nothing computed yet")
    for kind in kinds:
        parts = []
        for k, v in results.items():
            if k.split("/")[0] != kind:
                continue
            prefix = k.split("/", 1)[1] + " " if "/" in k else ""
            parts.append(prefix + ",".join(v))
        print(f"  {kind:<13}{'; '.join(parts)}")
    return 0
