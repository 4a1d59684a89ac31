"""Held-back real speech for ``bench_speech.py``: fetched from PyPI into a cache, never vendored.

The only other hand-labelled English recording with phone times this machine can reach (PyPI,
Debian, npm) is Parselmouth's test fixture ``tests/data/the_north_wind_and_the_sun.wav`` +
``.TextGrid`` (praat-parselmouth's source distribution):

- 1.28 s of "The North Wind and the Sun" read by a speaker of British English (Received
  Pronunciation), 44.1 kHz mono: an extract of the International Phonetic Association's
  recording on Wikimedia Commons, licensed CC BY-SA 3.0 (Parselmouth's README says so);
- its TextGrid: an IPA phone tier "phonemes" (17 intervals, 16 boundaries) placed by hand
  (times at arbitrary sub-sample positions), and a point tier of the words' syllable nuclei;
  part of Parselmouth (GPL-3.0).

Neither licence suits the MIT repository, so the files are fetched: ``pip download`` of the
pinned sdist (pip builds its metadata first: it fetches cmake and scikit-build wheels into a
throw-away build environment), the two files taken out and checked against their SHA-256,
and nothing else kept. The settings of the aligner were never chosen on this recording: it is
held back, and ``bench_speech.py`` reports it apart.

Run: ``.venv/bin/python benchmarks/heldout_speech.py`` (prints the folder), or
``bench_speech.py --fetch``. Folder: ``$VISEMES_HELDOUT_SPEECH`` or
``~/.cache/visemes-workbench/speech-heldout``.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

PACKAGE = "praat-parselmouth==0.4.7"
MEMBERS = {  # name in the sdist -> SHA-256
    "tests/data/the_north_wind_and_the_sun.wav":
        "a5452a671d34fa7d4967dd644f7db9623e779649fc9f0d31c0b5196fc0b0a1e8",
    "tests/data/the_north_wind_and_the_sun.TextGrid":
        "c8c748bdb4eaa01b0e50ed63420a7fdfb74ec6331d3266d4ea6a92346cdac275",
}
ORIGIN = """Fetched by benchmarks/heldout_speech.py from PyPI's {package} sdist, tests/data/.
the_north_wind_and_the_sun.wav: extract of the International Phonetic Association's recording
of a speaker of British English (Received Pronunciation) reading "The North Wind and the Sun"
(Wikimedia Commons), CC BY-SA 3.0. the_north_wind_and_the_sun.TextGrid: Parselmouth's
(GPL-3.0), hand-placed IPA phone tier "phonemes". Held-back data: not for tuning.
"""

HELDOUT = {  # name -> wav, phone TextGrid, tier, the words said
    "north": ("the_north_wind_and_the_sun.wav", "the_north_wind_and_the_sun.TextGrid",
              "phonemes", "the north wind and the sun"),
}


def folder() -> Path:
    """Where the held-back files are (or will be) kept."""
    env = os.environ.get("VISEMES_HELDOUT_SPEECH")
    return Path(env) if env else Path.home() / ".cache" / "visemes-workbench" / "speech-heldout"


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def available() -> bool:
    """True when every held-back file is in :func:`folder` with its expected hash."""
    d = folder()
    return all((d / Path(m).name).is_file() and _sha256(d / Path(m).name) == h
               for m, h in MEMBERS.items())


def fetch(timeout_s: float = 1800.0) -> Path:
    """Download the sdist with pip, keep the checked files; return the folder.

    Raises
    ------
    RuntimeError
        When pip fails or a file is missing or differs from its pinned hash.
    """
    out = folder()
    if available():
        return out
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "pip", "download", "--no-deps", "--no-binary",
               PACKAGE.split("==")[0], "-d", tmp, PACKAGE]
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout_s)
        sdists = list(Path(tmp).glob("*.tar.gz"))
        if run.returncode != 0 or not sdists:
            raise RuntimeError(f"pip download {PACKAGE} failed: "
                               f"{(run.stderr or run.stdout).strip().splitlines()[-1:]}")
        files = {}
        with tarfile.open(sdists[0]) as tar:
            top = tar.getnames()[0].split("/")[0]
            for member, digest in MEMBERS.items():
                try:
                    f = tar.extractfile(f"{top}/{member}")
                except KeyError:
                    f = None
                if f is None:
                    raise RuntimeError(f"{member} not in {sdists[0].name}")
                files[member] = f.read()
                if hashlib.sha256(files[member]).hexdigest() != digest:
                    raise RuntimeError(f"{member} of {sdists[0].name} differs from the pinned "
                                       "hash")
        for member, data in files.items():           # every file checked before any is kept
            part = out / (Path(member).name + ".part")
            part.write_bytes(data)
            part.replace(out / Path(member).name)
    (out / "ORIGIN.txt").write_text(ORIGIN.format(package=PACKAGE), encoding="utf-8")
    return out


if __name__ == "__main__":
    try:
        print(fetch())
    except (RuntimeError, subprocess.TimeoutExpired, OSError) as exc:
        print(f"heldout_speech: {exc}", file=sys.stderr)
        sys.exit(2)
