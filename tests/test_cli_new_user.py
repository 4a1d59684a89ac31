"""Defects a new user met on a recording the tests had not seen (issue 14's trial): each
command's answer on a session simulated with a new seed, another frame rate and no labels."""

from __future__ import annotations

import argparse

from analysis.simulate.options import SimulationOptions
from analysis.simulate.scenes import draw_scene


def _simulate_args(*argv: str) -> SimulationOptions:
    from analysis.commands import simulate

    p = argparse.ArgumentParser()
    simulate.register(p.add_subparsers())
    return simulate.options_from_args(p.parse_args(["simulate", "out", *argv]))


def test_options_given_beside_a_scene_win_over_its_draw():
    """`--scene 4242 --fps 30` wrote a 50 fields/s session (the scene's draw), saying nothing."""
    drawn = draw_scene(4242)
    assert drawn["fps"] == 50.0 and drawn["interlaced"]        # what the scene alone gives
    opts = _simulate_args("--scene", "4242", "--fps", "30", "--no-labels")
    assert opts.fps == 30.0 and not opts.interlaced and not opts.labels
    assert opts.scene is None and opts.camera_angle_deg == drawn["camera_angle_deg"]
    assert opts.focal_px == drawn["focal_px"]
    # the scene alone is the scene's draw, as SimulationOptions(scene=N) makes it
    alone = _simulate_args("--scene", "4242")
    assert (alone.fps, alone.interlaced, alone.camera_angle_deg) == (
        50.0, True, drawn["camera_angle_deg"])
    assert _simulate_args("--scene", "4242", "--fps", "60").interlaced   # fields kept at 60


def test_info_does_not_call_identified_labels_hand_placed(minimal_session, capsys):
    """`visemes info` said "35 hand-placed points" of the labels tracking identified."""
    from analysis.cli import main
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    with open_store(load_session(minimal_session)) as store:
        store.put_labels("left", 0, {"R1": (1.0, 2.0), "R2": (3.0, 4.0)}, source="automatic")
        store.put_labels("right", 0, {"R1": (1.0, 2.0)})
    assert main(["info", str(minimal_session)]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("labels")
                and "identified" in x)
    assert line.split(None, 1)[1] == "1 hand-placed points, 2 identified automatically"
