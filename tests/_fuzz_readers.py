"""Mutating valid files for every reader of a file a person hands in (issue 15).

Each :class:`Reader` makes a valid file in a folder and reads a file of that name; a
mutation (:func:`mutate`) turns the valid bytes into malformed ones: byte flips,
truncation, inserted bytes, another encoding, and for JSON deleted keys, wrong types,
numbers as strings, NaN, huge values; for text formats words for numbers and lost or
doubled lines. A reader passes a case when it returns or raises a
:class:`~analysis.errors.WorkbenchError` (the command line's one line and exit code 2);
anything else is a failure. Used by ``tests/test_fuzz_readers.py`` (a few hundred cases
a reader, through hypothesis) and ``benchmarks/fuzz_readers.py`` (10^4 and more).
"""

from __future__ import annotations

import copy
import json
import math
import random
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared" / "data"


@dataclass
class Reader:
    """A reader under test: `make(folder)` writes the valid file and returns its path;
    `read(path)` reads it as the command line would."""

    name: str
    kind: str                        # "json", "text" or "binary": which mutations apply
    make: Callable[[Path], Path]
    read: Callable[[Path], Any]


# -- valid files ----------------------------------------------------------------------------

def _helmet() -> dict:
    rng = np.random.default_rng(0)
    return {"units": "mm", "points": {f"R{i}": [round(float(x), 3) for x in rng.normal(0, 80, 3)]
                                      for i in range(1, 16)}}


def _session_folder(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("left.avi", "right.avi", "audio.wav"):
        (folder / name).write_bytes(b"")        # the manifest only checks they exist
    (folder / "helmet.json").write_text(json.dumps(_helmet()))
    manifest = {"version": 1, "fps": 50.0,
                "cameras": {"left": {"video": "left.avi", "start_frame": 0},
                            "right": {"video": "right.avi", "start_frame": 2}},
                "audio": "audio.wav", "helmet": "helmet.json", "prompts": ["papa", "tite"],
                "markers": ["P1", "P2", "P3", "P4", "R1", "R2"], "interlaced": False,
                "field_order": "top", "language": "pt-br", "speaker": "A"}
    (folder / "session.json").write_text(json.dumps(manifest, indent=1))
    return folder / "session.json"


def _read_session(path: Path):
    from analysis.session.manifest import load_session
    return load_session(path.parent)


def _make_labels(folder: Path) -> Path:
    _session_folder(folder)
    labels = {"frame": 3, "source": "hand", "left": {"P1": [10.5, 20.25], "P2": [30, 40],
                                                     "R1": [1, 2], "P3": None},
              "right": {"P1": [11, 21.5]}}
    (folder / "labels.json").write_text(json.dumps(labels, indent=1))
    return folder / "labels.json"


def _read_labels(path: Path):
    from analysis.session.labels import read_labels_file
    from analysis.session.manifest import load_session
    (path.parent / "session.json").write_bytes(_VALID_SESSION[0])
    return read_labels_file(load_session(path.parent))


_VALID_SESSION: list[bytes] = []


def _make_labels_once(folder: Path) -> Path:
    path = _make_labels(folder)
    _VALID_SESSION[:] = [(folder / "session.json").read_bytes()]
    return path


def _make_helmet(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "helmet.json").write_text(json.dumps(_helmet(), indent=1))
    return folder / "helmet.json"


def _read_helmet(path: Path):
    from analysis.session.manifest import load_helmet
    return load_helmet(path)


def _segmentation():
    from analysis.speech.segmentation import Segmentation
    return Segmentation([[0.0, 0.3, "papa"], [0.3, 0.35, ""], [0.35, 0.7, "tite"]],
                        [[0.0, 0.08, "p"], [0.08, 0.15, "a"], [0.15, 0.22, "p"],
                         [0.22, 0.3, "ɐ"], [0.3, 0.35, ""], [0.35, 0.45, "t"],
                         [0.45, 0.55, "i"], [0.55, 0.62, "t"], [0.62, 0.7, "ʃi"]],
                        duration=0.8)


def _make_textgrid(folder: Path, form: str = "long") -> Path:
    from analysis.speech.textgrid import write_textgrid
    folder.mkdir(parents=True, exist_ok=True)
    return write_textgrid(folder / f"hand_{form}.TextGrid", _segmentation(), form=form)


def _read_textgrid(path: Path):
    from analysis.speech.textgrid import import_segmentation
    return import_segmentation(path)


def _make_audacity(folder: Path) -> Path:
    from analysis.speech.textgrid import write_audacity_labels
    folder.mkdir(parents=True, exist_ok=True)
    return write_audacity_labels(folder / "phones.txt", _segmentation().intervals("phones"))


def _read_audacity(path: Path):
    from analysis.speech.textgrid import import_segmentation
    return import_segmentation(path, duration=0.8)


def _make_calibration(folder: Path) -> Path:
    import sys
    sys.path.insert(0, str(REPO / "tests"))
    from _calibration_helpers import make_cameras

    from analysis.capture.calibration import CameraCalibration, write_calibration_json
    from analysis.capture.cameras import camera_to_dict
    folder.mkdir(parents=True, exist_ok=True)
    cals = {}
    for cam in make_cameras():
        data = camera_to_dict(cam.K, cam.dist, cam.R, cam.t, (720, 576))
        data.update({"frame": 3, "points": ["R1", "R2", "R3"],
                     "residuals": {"R1": 0.2, "R2": 0.3, "R3": None}})
        cals[cam.name] = CameraCalibration.from_dict(cam.name, data)
    return write_calibration_json(folder / "calibration.json", cals)


def _read_calibration(path: Path):
    from analysis.capture.calibration import read_calibration_json
    return read_calibration_json(path)


def _make_dlt(folder: Path) -> Path:
    from analysis.capture.calibration import write_dlt_file
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(1)
    return write_dlt_file(folder / "dlt.csv", {"left": rng.normal(0, 10, 11),
                                               "right": rng.normal(0, 10, 11)})


def _read_dlt(path: Path):
    from analysis.capture.calibration import read_dlt_file
    return read_dlt_file(path, ["left", "right"])


def _make_visemes(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    data = json.loads((REPO / "resources" / "default_visemes.json").read_text(encoding="utf-8"))
    # the shipped database cut to a few visemes (each with a few contexts): the schema check
    # of the whole one takes a tenth of a second a case
    keep = {a["viseme"] for a in data["assignments"][:2]} | {
        v["name"] for v in data["visemes"][:3] if "name" in v}
    data["visemes"] = [dict(v, contexts=v.get("contexts", [])[:3]) for v in data["visemes"]
                       if v.get("name") in keep or v.get("phoneme") in keep][:5]
    names = {v.get("name") for v in data["visemes"]}
    data["assignments"] = [a for a in data["assignments"] if a["viseme"] in names]
    path = folder / "visemes.json"
    path.write_text(json.dumps(data, indent=1, ensure_ascii=False), encoding="utf-8")
    from analysis.animation.visemedb import load_database
    load_database(path)                         # the cut database is still valid
    return path


def _read_visemes(path: Path):
    from analysis.animation.visemedb import load_database
    return load_database(path)


def _make_csv(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    lines = ["frame,time_s,marker,x,y,z,residual_mm"]
    for k in range(6):
        for j, m in enumerate(("P1", "P2", "R1")):
            lines.append(f"{k},{k / 50:.3f},{m},{10 * j + k * 0.5:.3f},{-2.5 + j:.3f},"
                         f"{80.25 - k:.3f},{0.1 * j:.2f}")
    path = folder / "trajectories.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def _make_c3d(folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    source = SHARED / "c3d" / "BTKData_others_MyCube.c3d"
    path = folder / "markers.c3d"
    path.write_bytes(source.read_bytes())
    return path


def _read_markers(path: Path):
    from analysis.capture.trajectory_import import read_marker_file
    return read_marker_file(path, rate=50.0 if path.suffix == ".csv" else None)


READERS: dict[str, Reader] = {r.name: r for r in [
    Reader("session.json", "json", _session_folder, _read_session),
    Reader("labels.json", "json", _make_labels_once, _read_labels),
    Reader("helmet.json", "json", _make_helmet, _read_helmet),
    Reader("TextGrid (long)", "text", _make_textgrid, _read_textgrid),
    Reader("TextGrid (short)", "text", lambda f: _make_textgrid(f, "short"), _read_textgrid),
    Reader("Audacity labels", "text", _make_audacity, _read_audacity),
    Reader("calibration.json", "json", _make_calibration, _read_calibration),
    Reader("DLT coefficients", "text", _make_dlt, _read_dlt),
    Reader("visemes.json", "json", _make_visemes, _read_visemes),
    Reader("trajectories CSV", "text", _make_csv, _read_markers),
    Reader("C3D", "binary", _make_c3d, _read_markers),
]}


def available(reader: Reader) -> bool:
    """Whether the reader's valid file can be made here (the C3D sample is shared data)."""
    return reader.name != "C3D" or (SHARED / "c3d" / "BTKData_others_MyCube.c3d").is_file()


# -- mutations ------------------------------------------------------------------------------

_ODD_VALUES: list[Any] = [None, True, False, 0, -1, 1.5, -1e308, 1e308, 10 ** 400, "", "x",
                          "banana", "1.5", "nan", [], {}, [1, 2], {"a": 1}, float("nan"),
                          float("inf"), -float("inf"), "é\u0000", [[[[]]]], 2 ** 63, -2 ** 63]
_ODD_WORDS = ["banana", "nan", "inf", "-inf", "1e999", "-1e999", "", "0x10", "1,5", "١٢",
              "9" * 400, "-0", "+", ".", "e5", "\"", "<exists>", "\t", "NaN", "1e-400"]


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            out += _paths(v, prefix + (k,))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            out += _paths(v, prefix + (i,))
    return out


def _json_mutation(data: bytes, rnd: random.Random) -> bytes:
    try:
        doc = json.loads(data.decode("utf-8"))
    except (ValueError, UnicodeDecodeError):
        return _byte_mutation(data, rnd)
    paths = _paths(doc)
    for _ in range(rnd.randint(1, 3)):
        path = rnd.choice(paths)
        parent = doc
        for step in path[:-1]:
            try:
                parent = parent[step]
            except (KeyError, IndexError, TypeError):
                break
        else:
            if not path:
                doc = copy.deepcopy(rnd.choice(_ODD_VALUES))
                break
            key = path[-1]
            try:
                old = parent[key]
            except (KeyError, IndexError, TypeError):
                continue
            action = rnd.randrange(7)
            if action == 0:                  # a key or an item deleted
                del parent[key]
            elif action == 1 and isinstance(old, (int, float)) and not isinstance(old, bool):
                parent[key] = str(old)       # a number as a string
            elif action == 2 and isinstance(parent, dict):
                parent[str(key) + rnd.choice(["_", "x", "s"])] = parent.pop(key)   # a typo
            elif action == 3 and isinstance(old, (int, float)):
                parent[key] = rnd.choice([float("nan"), float("inf"), 1e308, -1e308,
                                          10 ** 30, old * 10 ** 12, -old])
            elif action == 4 and isinstance(old, list) and old:
                parent[key] = old[: rnd.randrange(len(old))] + old[:1] * rnd.randint(0, 2)
            else:
                parent[key] = copy.deepcopy(rnd.choice(_ODD_VALUES))   # a wrong type
            paths = _paths(doc)
    text = json.dumps(doc, allow_nan=True, ensure_ascii=rnd.random() < 0.5,
                      indent=rnd.choice([None, 1]))
    return text.encode("utf-8")


def _text_mutation(data: bytes, rnd: random.Random) -> bytes:
    text = data.decode("utf-8", errors="replace")
    lines = text.split("\n")
    for _ in range(rnd.randint(1, 3)):
        action = rnd.randrange(4)
        i = rnd.randrange(len(lines))
        if action == 0:
            del lines[i]
            if not lines:
                lines = [""]
        elif action == 1:
            lines.insert(i, lines[rnd.randrange(len(lines))])
        else:                                 # a number (or a word) replaced
            tokens = lines[i].replace("\t", " \t ").replace(",", " , ").split(" ")
            spots = [k for k, t in enumerate(tokens) if t.strip() not in ("", ",", "\t")]
            if spots:
                k = rnd.choice(spots)
                tokens[k] = rnd.choice(_ODD_WORDS + [str(rnd.uniform(-1e6, 1e6)),
                                                     str(-abs(rnd.gauss(0, 5)))])
                lines[i] = " ".join(tokens).replace(" \t ", "\t").replace(" , ", ",")
    return "\n".join(lines).encode("utf-8")


def _byte_mutation(data: bytes, rnd: random.Random) -> bytes:
    b = bytearray(data)
    action = rnd.randrange(4)
    if action == 0 and b:                     # byte flips
        for _ in range(rnd.randint(1, 8)):
            b[rnd.randrange(len(b))] = rnd.randrange(256)
    elif action == 1:                         # truncated
        b = b[: rnd.randrange(len(b) + 1)]
    elif action == 2:                         # bytes inserted
        at = rnd.randrange(len(b) + 1)
        b[at:at] = bytes(rnd.randrange(256) for _ in range(rnd.randint(1, 64)))
    elif b:                                   # a block overwritten
        at = rnd.randrange(len(b))
        n = rnd.randint(1, max(1, len(b) // 4))
        b[at:at + n] = bytes(rnd.randrange(256) for _ in range(min(n, len(b) - at)))
    return bytes(b)


def _encoding_mutation(data: bytes, rnd: random.Random) -> bytes:
    text = data.decode("utf-8", errors="replace")
    action = rnd.randrange(4)
    if action == 0:
        return text.encode(rnd.choice(["utf-16", "utf-16-le", "utf-16-be", "utf-32"]))
    if action == 1:
        return text.encode("latin-1", errors="replace")
    if action == 2:
        return b"\xef\xbb\xbf" + data
    at = rnd.randrange(len(data) + 1)
    return data[:at] + rnd.choice([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x00", b"\xfe\xff"]) \
        + data[at:]


def mutate(data: bytes, kind: str, rnd: random.Random) -> bytes:
    """One malformed variant of the valid file `data` (`kind`: json, text or binary)."""
    choices = [_byte_mutation, _encoding_mutation]
    if kind == "json":
        choices += [_json_mutation] * 4
    elif kind == "text":
        choices += [_text_mutation] * 4
    else:
        choices += [_byte_mutation] * 2
    out = rnd.choice(choices)(data, rnd)
    if rnd.random() < 0.15:                   # and sometimes a second mutation on top
        out = rnd.choice(choices)(out, rnd)
    return out


# -- running a case -------------------------------------------------------------------------

@dataclass
class Outcome:
    ok: bool
    what: str          # "read", "refused: <message>", or the failure's traceback's last line
    detail: str = ""


def run_case(reader: Reader, path: Path, valid: bytes, mutated: bytes) -> Outcome:
    """Write `mutated` at `path` and read it; classify what happened."""
    from analysis.errors import WorkbenchError

    path.write_bytes(mutated)
    try:
        reader.read(path)
    except WorkbenchError as exc:
        text = str(exc)
        if "\n" in text.strip() or not text.strip():
            return Outcome(False, f"WorkbenchError not in one line: {text!r}")
        return Outcome(True, "refused")
    except RecursionError:
        return Outcome(False, "RecursionError", traceback.format_exc())
    except Exception as exc:             # a traceback for the person: a failure
        tb = traceback.extract_tb(exc.__traceback__)[-1]
        return Outcome(False, f"{type(exc).__name__} at {Path(tb.filename).name}:{tb.lineno}",
                       f"{str(exc)[:200]}\n{traceback.format_exc()}")
    return Outcome(True, "read")


def prepare(reader: Reader, folder: Path) -> tuple[Path, bytes]:
    """Make the reader's valid file in `folder`; check it reads; return (path, bytes)."""
    path = reader.make(folder)
    reader.read(path)
    return path, path.read_bytes()


__all__ = ["READERS", "Reader", "mutate", "run_case", "prepare", "available", "Outcome",
           "math"]
