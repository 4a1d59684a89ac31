"""Timed phones to animate: from a TextGrid, a session's segmentation, or typed text.

A :class:`Timeline` is the phone sequence on the audio clock (pauses included, labelled
``""``), each phone with the word it belongs to, and the audio it goes with: a recording's
file, or the speech eSpeak NG synthesized for typed text (its phoneme events time the
phones, :func:`analysis.speech.espeak.synthesize`).
"""

from __future__ import annotations

import unicodedata
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from analysis.errors import WorkbenchError
from analysis.speech.inventory import SILENCE
from analysis.speech.segmentation import EPS, Segmentation

__all__ = ["TimedPhone", "Timeline", "from_segmentation", "from_textgrid", "from_session",
           "from_text", "check_text", "write_audio"]


@dataclass(frozen=True)
class TimedPhone:
    """One phone on the output clock, with the viseme chosen for it.

    Attributes
    ----------
    phone : str
        IPA label as it came (TextGrid, segmentation, eSpeak NG); ``""`` for a pause.
    start_s, end_s : float
        Acoustic interval, s.
    word : int
        Index of the word it belongs to in the timeline (-1 for a pause or unknown).
    viseme : str
        Name of the database viseme that drives it (``"rest"`` for a pause); empty until
        chosen (:func:`analysis.animation.choice.choose_visemes`).
    target_s : float
        Instant of its articulatory target, ``start_s + timing * (end_s - start_s)``
        (Section 3.6); NaN for a pause or before the choice.
    how : str
        How the viseme was chosen: ``"exact"``, ``"nearest"``, ``"largest"`` (see
        :mod:`analysis.animation.choice`), ``"none"`` (no viseme stands for it), or
        ``"rest"`` for a pause.
    """

    phone: str
    start_s: float
    end_s: float
    word: int = -1
    viseme: str = ""
    target_s: float = float("nan")
    how: str = ""

    @property
    def duration(self) -> float:
        """Length of the acoustic interval, s."""
        return self.end_s - self.start_s

    @property
    def is_pause(self) -> bool:
        """True for silence."""
        return self.phone == SILENCE


@dataclass
class Timeline:
    """Phones to animate, with their audio.

    Attributes
    ----------
    phones : list of TimedPhone
        In time order, pauses included (label ``""``).
    words : list of str
        Word labels; ``TimedPhone.word`` indexes this list.
    duration : float
        Length of the audio (or of the segmentation), s.
    audio_path : Path or None
        A recording's audio file.
    samples : (n,) float32 ndarray or None
        Synthesized speech (typed text).
    sample_rate : int
    source : str
        Where the phones came from, in words.
    """

    phones: list[TimedPhone]
    words: list[str] = field(default_factory=list)
    duration: float = 0.0
    audio_path: Path | None = None
    samples: np.ndarray | None = None
    sample_rate: int = 0
    source: str = ""

    @property
    def speech(self) -> list[TimedPhone]:
        """The phones that are not pauses."""
        return [p for p in self.phones if not p.is_pause]

    def with_phones(self, phones: list[TimedPhone]) -> "Timeline":
        """A copy with other phones (the same audio)."""
        return replace(self, phones=list(phones))


def from_segmentation(segmentation: Segmentation | dict, *, source: str = "segmentation",
                      audio_path: Path | None = None, path: str | Path | None = None) -> Timeline:
    """The phones of a segmentation (words and phones tiers), with the word of each.

    Parameters
    ----------
    segmentation : Segmentation or dict
        The model, or its store form ``{"words": [[s, e, label]...], "phones": [...]}``.
    source : str
    audio_path : Path, optional
    path : str or Path, optional
        The file it came from, for messages.

    Raises
    ------
    WorkbenchError
        When the segmentation holds no phone (only silence).
    """
    seg = segmentation if isinstance(segmentation, Segmentation) else Segmentation.from_dict(segmentation)
    words = [w for w in seg.words if w.label]
    phones = []
    for p in seg.phones:
        if p.end - p.start <= EPS:
            continue
        mid = 0.5 * (p.start + p.end)
        w = next((k for k, wd in enumerate(words) if wd.start - EPS <= mid <= wd.end + EPS), -1)
        phones.append(TimedPhone(p.label, float(p.start), float(p.end), w if p.label else -1))
    if not any(p.phone for p in phones):
        raise WorkbenchError("no phones to animate: the phones tier is empty (only silence)",
                             path=path)
    return Timeline(phones=phones, words=[w.label for w in words], duration=float(seg.duration),
                    audio_path=audio_path, source=source)


def from_textgrid(path: str | Path, *, audio_path: str | Path | None = None) -> Timeline:
    """The phones of a Praat TextGrid (tiers found by name, as ``visemes segment`` does).

    Raises
    ------
    WorkbenchError
        A file that is not a TextGrid, without a phones tier, or with no phone in it.
    """
    from analysis.speech.textgrid import import_segmentation

    path = Path(path)
    seg = import_segmentation(path)
    audio = Path(audio_path) if audio_path is not None else None
    if audio is not None and not audio.is_file():
        raise WorkbenchError("audio file not found", path=audio)
    return from_segmentation(seg, source=f"TextGrid {path.name}", audio_path=audio, path=path)


def from_session(folder: str | Path) -> Timeline:
    """The phones of a session's current segmentation, with the session's audio.

    Raises
    ------
    WorkbenchError
        When the session has no segmentation yet (run ``visemes segment``).
    """
    from analysis.session.manifest import load_session
    from analysis.session.store import open_store

    session = load_session(folder)
    data = None
    if session.project_path.exists():
        store = open_store(session, readonly=True)
        try:
            data = store.get_segmentation()
        finally:
            store.close()
    if data is None:
        raise WorkbenchError("the session has no segmentation yet (run 'visemes segment')",
                             path=session.folder)
    return from_segmentation(data, source=f"session {session.folder.name}",
                             audio_path=session.audio, path=session.folder)


def check_text(text: str) -> str:
    """Refuse text that eSpeak NG cannot speak as words; return it stripped.

    eSpeak reads letters (Latin script), digits, punctuation and spaces; other
    characters it either skips (control characters) or names ("☃" becomes
    "boneco de neve", a CJK letter "letra chinesa"), which no speaker would say.

    Raises
    ------
    WorkbenchError
        Naming the characters.
    """
    if not text or not text.strip():
        raise WorkbenchError("nothing to synthesize: the text is empty")
    bad = []
    for ch in text:
        cat = unicodedata.category(ch)
        if ch.isspace() or cat[0] in "PN" or cat == "Mn":
            continue
        if cat[0] == "L" and unicodedata.name(ch, "").startswith("LATIN"):
            continue
        bad.append(ch)
    if bad:
        shown = " ".join(f"{c!r} (U+{ord(c):04X})" for c in dict.fromkeys(bad))
        raise WorkbenchError(f"the text holds symbols eSpeak NG cannot speak as words: {shown}")
    return text.strip()


def from_text(text: str, *, voice: str = "pt-br", rate: int = 175) -> Timeline:
    """Speak typed text with eSpeak NG; its phoneme events time the phones.

    Parameters
    ----------
    text : str
    voice : str
        An eSpeak NG voice (default ``"pt-br"``).
    rate : int
        Words per minute.

    Raises
    ------
    WorkbenchError
        For text eSpeak cannot speak (:func:`check_text`) or that gives no phone, and for
        eSpeak's own errors (missing library, unknown voice).
    """
    from analysis.speech.espeak import synthesize

    text = check_text(text)
    syn = synthesize(text, voice=voice, rate=rate)
    phones = [TimedPhone(p.ipa, float(p.start_s), float(p.end_s), p.word if p.ipa else -1)
              for p in syn.phones if p.end_s > p.start_s]
    if not any(p.phone for p in phones):
        raise WorkbenchError(f"eSpeak NG spoke no phone for the text {text!r}")
    return Timeline(phones=phones, words=[w.text for w in syn.words], duration=syn.duration,
                    samples=syn.samples, sample_rate=syn.sample_rate,
                    source=f"eSpeak NG ({voice}): {text}")


def write_audio(timeline: Timeline, path: str | Path) -> Path:
    """Write the timeline's synthesized speech to a WAV file (atomically: all or nothing).

    Raises
    ------
    WorkbenchError
        When the timeline holds no samples (a recording: its audio is already a file).
    """
    import soundfile as sf

    from analysis.session.files import atomic_binary

    if timeline.samples is None:
        raise WorkbenchError("no synthesized audio to write (the animation follows a recording)")
    path = Path(path)
    with atomic_binary(path) as fh:
        sf.write(fh, timeline.samples, timeline.sample_rate, subtype="PCM_16", format="WAV")
    return path
