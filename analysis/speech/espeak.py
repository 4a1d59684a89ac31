"""Text-to-speech with phoneme timing: eSpeak NG through its C library (ctypes).

The library is initialised once in synchronous mode with ``espeakINITIALIZE_PHONEME_EVENTS``;
a synth callback collects the samples and the ``espeakEVENT_WORD`` / ``espeakEVENT_PHONEME``
events. Each event carries the sample index at which it happens, so phone boundaries are exact
to the sample (the ``audio_position`` field is the same instant rounded to ms).

The library is one global state: every call takes a module lock, so :func:`synthesize` is safe
to call from several threads (calls run one after another). eSpeak NG 1.51 also keeps state
from one synthesis to the next that no call of its API resets (static variables inside its
wave generator: the pitch flutter's position, the automatic gain, the harmonic switch), so the
same request would come out a few samples different after other requests (phone boundaries
moved by up to a few ms, and an alignment by a frame). Before each synthesis the library is
therefore unloaded (``espeak_Terminate`` and ``dlclose``) and loaded afresh when it has
synthesized since it was loaded: the same request gives the same samples and events every
time, whatever was synthesized before. That costs a reload (~10-30 ms, the voice's data read
again) per synthesis; the last results are kept (:data:`CACHE_SAMPLES`), so a request repeated
(the probe at the normal rate, a prompt's expected duration) costs nothing.
"""

from __future__ import annotations

import _ctypes
import ctypes
import ctypes.util
import threading
from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np

from analysis.errors import WorkbenchError
from analysis.speech import inventory
from analysis.speech.inventory import SILENCE

__all__ = ["Phone", "Word", "Synthesis", "synthesize", "list_voices", "clear_cache",
           "DIPHTHONG_SPLIT", "EspeakError"]

DIPHTHONG_SPLIT = 0.5
"""Where a two-phone eSpeak event (a diphthong ``aI``) is cut: this fraction of its duration
goes to the first phone."""

_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INITIALIZE_PHONEME_EVENTS = 0x0001
_INITIALIZE_DONT_EXIT = 0x8000
_EVENT_LIST_TERMINATED = 0
_EVENT_WORD = 1
_EVENT_PHONEME = 7
_CHARS_UTF8 = 1
_POS_CHARACTER = 1
_RATE, _PITCH, _WORDGAP = 1, 3, 7


class EspeakError(WorkbenchError):
    """eSpeak NG is missing, refused a voice, or failed to synthesize."""


@dataclass(frozen=True)
class Phone:
    """A timed phone of synthetic speech.

    Attributes
    ----------
    start_s, end_s : float
        Interval in seconds from the start of the synthesized audio.
    ipa : str
        IPA label (``""`` for a pause; the eSpeak symbol itself if the inventory lacks it).
    espeak : str
        The eSpeak NG symbol(s) it came from (space-separated when several, ``"l j"``).
    word : int
        Index into :attr:`Synthesis.words`, -1 for pauses.
    """

    start_s: float
    end_s: float
    ipa: str
    espeak: str
    word: int = -1


@dataclass(frozen=True)
class Word:
    """A timed word: ``text`` is its spelling in the input."""

    start_s: float
    end_s: float
    text: str


@dataclass
class Synthesis:
    """Result of :func:`synthesize`.

    Attributes
    ----------
    samples : (n_samples,) float32 ndarray
        Mono audio in -1..1.
    sample_rate : int
        Hz (22050 for eSpeak NG's own voices).
    phones : list of Phone
        Consecutive intervals tiling ``[0, duration]``: speech phones and pauses (``ipa ""``).
    words : list of Word
        Each word spans its phones (pauses excluded).
    voice, text : str
    unknown : list of str
        eSpeak symbols the voice's inventory does not know (kept in `phones` as they are).
    """

    samples: np.ndarray
    sample_rate: int
    phones: list[Phone]
    words: list[Word]
    voice: str
    text: str
    unknown: list[str] = field(default_factory=list)

    @property
    def duration(self) -> float:
        """Length of the audio in seconds."""
        return len(self.samples) / self.sample_rate

    def segmentation(self) -> dict:
        """The store / truth.json form ``{"words": [[s, e, label], ...], "phones": [[s, e,
        ipa], ...]}``; both tiers tile ``[0, duration]``, gaps between words labelled ``""``."""
        phones = [[p.start_s, p.end_s, p.ipa] for p in self.phones]
        words = []
        t = 0.0
        for w in self.words:
            if w.start_s > t:
                words.append([t, w.start_s, SILENCE])
            words.append([w.start_s, w.end_s, w.text])
            t = w.end_s
        if self.duration > t:
            words.append([t, self.duration, SILENCE])
        return {"words": words, "phones": phones}


class _Event(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint),
                ("text_position", ctypes.c_int), ("length", ctypes.c_int),
                ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", ctypes.c_char * 8)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int,
                             ctypes.POINTER(_Event))
_LOCK = threading.Lock()
_state: dict = {"lib": None, "rate": 0, "chunks": None, "events": None, "callback": None,
                "used": False}

CACHE_SAMPLES = 4_000_000
"""Most samples (about 3 minutes at 22050 Hz, 16 MB) of recent results :func:`synthesize`
keeps to answer a repeated request without synthesizing again."""
_cache: OrderedDict = OrderedDict()


def _collect(wav, n, events):
    if n > 0 and wav:
        _state["chunks"].append(np.ctypeslib.as_array(wav, (n,)).copy())
    i = 0
    while events[i].type != _EVENT_LIST_TERMINATED:
        e = events[i]
        if e.type == _EVENT_PHONEME:
            _state["events"].append((_EVENT_PHONEME, e.sample, e.id.decode("ascii", "replace"),
                                     0, 0))
        elif e.type == _EVENT_WORD:
            _state["events"].append((_EVENT_WORD, e.sample, "", e.text_position, e.length))
        i += 1
    return 0


def _unload() -> None:
    """Terminate and unload the library, so that the next load starts from its initial
    static state (caller holds the lock)."""
    lib = _state["lib"]
    if lib is None:
        return
    lib.espeak_Terminate()
    close = getattr(_ctypes, "dlclose", None) or getattr(_ctypes, "FreeLibrary", None)
    if close is not None:
        close(lib._handle)
    _state.update(lib=None, used=False)


def _library(fresh: bool = False):
    """Load and initialise libespeak-ng (caller holds the lock); with `fresh`, reload it
    first if it has synthesized since it was loaded."""
    if fresh and _state["used"]:
        _unload()
    if _state["lib"] is not None:
        return _state["lib"]
    name = "libespeak-ng.so.1"
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        found = ctypes.util.find_library("espeak-ng")
        if found is None:
            raise EspeakError("eSpeak NG library (libespeak-ng.so.1) not found; "
                              "install it with: apt-get install libespeak-ng1") from None
        lib = ctypes.CDLL(found)
    lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
    lib.espeak_Initialize.restype = ctypes.c_int
    lib.espeak_SetSynthCallback.argtypes = [_CALLBACK]
    lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
    lib.espeak_SetVoiceByName.restype = ctypes.c_int
    lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
    lib.espeak_SetParameter.restype = ctypes.c_int
    lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int,
                                 ctypes.c_uint, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
    lib.espeak_Synth.restype = ctypes.c_int
    lib.espeak_Synchronize.restype = ctypes.c_int
    lib.espeak_Terminate.restype = ctypes.c_int
    rate = lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None,
                                 _INITIALIZE_PHONEME_EVENTS | _INITIALIZE_DONT_EXIT)
    if rate <= 0:
        raise EspeakError("eSpeak NG failed to initialise (is espeak-ng-data installed?)")
    callback = _CALLBACK(_collect)
    lib.espeak_SetSynthCallback(callback)
    _state.update(lib=lib, rate=rate, callback=callback, used=False)
    return lib


def clear_cache() -> None:
    """Forget the kept results: the next requests are synthesized (a benchmark's cold run)."""
    with _LOCK:
        _cache.clear()


def list_voices() -> list[str]:
    """Names of the installed eSpeak NG voices (language codes such as ``pt-br``, ``en-us``),
    read from the espeak-ng-data folder."""
    from pathlib import Path

    for root in (Path("/usr/lib/x86_64-linux-gnu/espeak-ng-data"),
                 Path("/usr/lib/espeak-ng-data"), Path("/usr/share/espeak-ng-data")):
        voices = root / "lang"
        if voices.is_dir():
            return sorted({p.name.lower() for p in voices.rglob("*") if p.is_file()})
    return []


def synthesize(text: str, *, voice: str = "pt-br", rate: int = 175, pitch: int = 50,
               word_gap_ms: int = 0) -> Synthesis:
    """Speak `text` with eSpeak NG and time its phones and words.

    Parameters
    ----------
    text : str
        A word or a sentence (UTF-8 text, not SSML).
    voice : str
        Any installed eSpeak NG voice (``"pt-br"``, ``"en"``, ``"en-us"``...). Phones get IPA
        from the inventory of the voice's language (:func:`inventory.language_of`); for other
        languages the eSpeak symbols are kept and listed in ``unknown``.
    rate : int
        Speaking rate in words per minute (eSpeak accepts 80-450).
    pitch : int
        Base pitch, 0-100.
    word_gap_ms : int
        Extra pause between words, in ms (eSpeak rounds to 10 ms at the default rate).

    Returns
    -------
    Synthesis
        Samples (float32, -1..1), sample rate, phones tiling the audio, words.

    Raises
    ------
    EspeakError
        If the library is missing, the voice is unknown, or synthesis fails.

    Examples
    --------
    >>> s = synthesize("papa")
    >>> [p.ipa for p in s.phones if p.ipa]
    ['p', 'a', 'p', 'ɐ']
    """
    if not text or not text.strip():
        raise EspeakError("nothing to synthesize: the text is empty")
    if not 80 <= rate <= 450:
        raise EspeakError(f"speaking rate {rate} is outside eSpeak's 80-450 words per minute")
    if not 0 <= pitch <= 100:
        raise EspeakError(f"pitch {pitch} is outside 0-100")
    if word_gap_ms < 0:
        raise EspeakError(f"word gap {word_gap_ms} ms is negative")
    key = (text, voice, int(rate), int(pitch), int(round(word_gap_ms / 10)))
    with _LOCK:
        if key in _cache:
            _cache.move_to_end(key)
            return _copy(_cache[key])
        result = _synthesize(*key)
        _cache[key] = result
        while sum(len(r.samples) for r in _cache.values()) > CACHE_SAMPLES and len(_cache) > 1:
            _cache.popitem(last=False)
        if len(result.samples) > CACHE_SAMPLES:
            _cache.pop(key)
    return _copy(result)


def _copy(s: Synthesis) -> Synthesis:
    """A result callers may change without changing the cached one."""
    return replace(s, samples=s.samples.copy(), phones=list(s.phones), words=list(s.words),
                   unknown=list(s.unknown))


def _synthesize(text: str, voice: str, rate: int, pitch: int, word_gap: int) -> Synthesis:
    """One synthesis by a freshly loaded library (caller holds the lock)."""
    data = text.encode("utf-8")
    lib = _library(fresh=True)
    if lib.espeak_SetVoiceByName(voice.encode("utf-8")) != 0:
        raise EspeakError(f"eSpeak NG has no voice {voice!r} (try pt-br, en, en-us)")
    lib.espeak_SetParameter(_RATE, rate, 0)
    lib.espeak_SetParameter(_PITCH, pitch, 0)
    lib.espeak_SetParameter(_WORDGAP, word_gap, 0)
    _state["chunks"], _state["events"] = [], []
    _state["used"] = True
    try:
        status = lib.espeak_Synth(data, len(data) + 1, 0, _POS_CHARACTER, 0, _CHARS_UTF8,
                                  None, None)
        lib.espeak_Synchronize()
        chunks, events = _state["chunks"], _state["events"]
    finally:
        _state["chunks"], _state["events"] = None, None
    sample_rate = _state["rate"]
    if status != 0:
        raise EspeakError(f"eSpeak NG failed to synthesize {text!r} (status {status})")
    samples = (np.concatenate(chunks) if chunks else np.zeros(0, np.int16)).astype(np.float32)
    samples /= 32768.0
    try:
        language = inventory.language_of(voice)
    except WorkbenchError:
        language = None
    phones, words, unknown = _timed(events, len(samples), sample_rate, text, language)
    return Synthesis(samples, sample_rate, phones, words, voice, text, unknown)


def _timed(events, n_samples, sample_rate, text, language):
    """Phones tiling the audio and words from the raw event list."""
    symbols, starts, word_of = [], [], []
    word_spans: list[tuple[int, int]] = []
    for kind, sample, symbol, position, length in events:
        if kind == _EVENT_WORD:
            word_spans.append((position, length))
        else:
            symbols.append(symbol)
            starts.append(min(max(sample, 0), n_samples))
            word_of.append(len(word_spans) - 1)
    ends = starts[1:] + [n_samples]
    if language is None:
        spans = [(i, i + 1, ((s if not s.startswith("_") else SILENCE),))
                 for i, s in enumerate(symbols)]
        unknown = [s for s in symbols if not s.startswith("_")]
    else:
        spans, unknown = inventory.parse_espeak(symbols, language=language)
    raw: list[list] = []  # [start_sample, end_sample, ipa, espeak, word]
    if starts and starts[0] > 0:
        raw.append([0, starts[0], SILENCE, "_", -1])
    for a, b, ipa in spans:
        s0, s1 = starts[a], ends[b - 1]
        espeak = " ".join(symbols[a:b])
        word = word_of[a] if ipa != (SILENCE,) else -1
        if len(ipa) == 2:
            cut = s0 + int(round(DIPHTHONG_SPLIT * (s1 - s0)))
            raw.append([s0, cut, ipa[0], espeak, word])
            raw.append([cut, s1, ipa[1], espeak, word])
        else:
            raw.append([s0, s1, ipa[0], espeak, word])
    merged: list[list] = []
    for r in raw:
        if r[1] <= r[0] and r[2] == SILENCE:
            continue
        if merged and r[2] == SILENCE and merged[-1][2] == SILENCE:
            merged[-1][1] = r[1]
            merged[-1][3] += " " + r[3]
            continue
        merged.append(r)
    if not merged and n_samples:
        merged.append([0, n_samples, SILENCE, "_", -1])
    if merged:
        merged[-1][1] = n_samples
    phones = [Phone(r[0] / sample_rate, r[1] / sample_rate, r[2], r[3], r[4]) for r in merged]
    words = []
    renumber = {}
    for w, (position, length) in enumerate(word_spans):
        own = [p for p in phones if p.word == w]
        if not own:
            continue
        renumber[w] = len(words)
        spelled = text[position - 1:position - 1 + length] if position > 0 else ""
        words.append(Word(own[0].start_s, own[-1].end_s, spelled))
    phones = [p if p.word < 0 else Phone(p.start_s, p.end_s, p.ipa, p.espeak,
                                         renumber.get(p.word, -1)) for p in phones]
    return phones, words, list(dict.fromkeys(unknown))
