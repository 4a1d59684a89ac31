"""Settings records: declared ranges and choices checked by one validator; the CLI built from them."""

from __future__ import annotations

import argparse

import pytest

from analysis.capture.detect import DetectionSettings
from analysis.errors import WorkbenchError
from analysis.settings import choices, describe, validate
from analysis.simulate.options import SimulationOptions


@pytest.mark.parametrize("cls,kind,changes,message", [
    (DetectionSettings, "detection setting", {"enhance": "sharpen"},
     "'enhance' must be one of none, stretch, clahe, got 'sharpen'"),
    (DetectionSettings, "detection setting", {"dilate": -1},
     "'dilate' must be a non-negative integer, got -1"),
    (DetectionSettings, "detection setting", {"dilate": 1.5},
     "'dilate' must be a non-negative integer, got 1.5"),
    (DetectionSettings, "detection setting", {"max_eccentricity": 1.2},
     "'max_eccentricity' must be between 0 and 1, got 1.2"),
    (DetectionSettings, "detection setting", {"stretch_high": float("nan")},
     "'stretch_high' must be between 0 and 100 %, got nan"),
    (SimulationOptions, "simulation option", {"fps": 0},
     "'fps' must be between 1 and 240 frames/s, got 0"),
    (SimulationOptions, "simulation option", {"focal_px": 50},
     "'focal_px' must be more than 50 px, got 50"),
    (SimulationOptions, "simulation option", {"crf": 52},
     "'crf' must be between 0 and 51, got 52"),
])
def test_the_validator_quotes_field_and_value(cls, kind, changes, message):
    with pytest.raises(WorkbenchError) as info:
        record = cls(**changes)
        validate(record, kind)       # SimulationOptions is checked on request
    assert str(info.value) == f"{kind} {message}"


def test_bounds_are_inclusive_and_defaults_valid():
    assert validate(DetectionSettings(max_eccentricity=1.0, stretch_low=0.0), "s")
    assert SimulationOptions(fps=240, crf=0).validate().fps == 240
    with pytest.raises(WorkbenchError, match="'image_size'"):
        SimulationOptions(image_size=(100, 50)).validate()   # not multiples of 4


def test_choices_and_labels_come_from_the_declarations():
    assert choices(DetectionSettings, "threshold_mode") == ("fixed", "otsu", "triangle", "local")
    assert choices(DetectionSettings, "threshold") == ()
    assert describe(DetectionSettings, "min_area") == "min area (px)"
    assert describe(SimulationOptions, "camera_distance_mm") == "camera distance (mm)"


def _simulate_parser():
    from analysis.commands import simulate

    p = argparse.ArgumentParser()
    simulate.register(p.add_subparsers())
    return p, simulate


def test_simulate_command_options_are_the_fields():
    p, simulate = _simulate_parser()
    assert simulate.options_from_args(p.parse_args(["simulate", "out"])) == SimulationOptions()
    args = p.parse_args(["simulate", "out", "--size", "640x480", "--distance", "900",
                         "--offset", "7", "--no-highlights", "--no-labels", "--interlaced",
                         "--voice", "en", "--crf", "23"])
    assert simulate.options_from_args(args) == SimulationOptions(
        image_size=(640, 480), camera_distance_mm=900.0, right_start_frame=7, highlights=False,
        labels=False, interlaced=True, voice="en", crf=23)
    text = p._subparsers._group_actions[0].choices["simulate"].format_help()
    assert "--distance DISTANCE" in text and "camera distance, mm (default 1000)" in text
