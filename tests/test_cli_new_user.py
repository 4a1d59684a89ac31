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
