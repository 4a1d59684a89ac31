"""``visemes relocate SESSION VIEW FILE``: a camera's video has moved; say where it is now."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    """Add the subcommand to the `visemes` parser."""
    p = sub.add_parser(
        "relocate", help="give a camera's moved video its new place in session.json",
        description="Write the new place of VIEW's video into session.json (atomically, "
                    "relative to the session folder when it can be; nothing else changes).")
    p.add_argument("session", help="session folder (holding session.json)")
    p.add_argument("view", help="the camera, e.g. right")
    p.add_argument("video", help="the video file where it is now")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the subcommand; returns the exit code."""
    from analysis.session.manifest import relocate_video

    session = relocate_video(args.session, args.view, args.video)
    cam = session.cameras[args.view]
    print(f"{session.manifest_path}: camera {args.view}: {cam.video}")
    return 0
