"""The paper's corpus of nonsense words (Section 3), from ``resources/corpus.json``."""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from analysis.errors import WorkbenchError

CORPUS_PATH = Path(__file__).resolve().parents[2] / "resources" / "corpus.json"


@dataclass(frozen=True)
class Word:
    """One stimulus of the corpus.

    Attributes
    ----------
    word : str
        Spelling, as read by the speaker and given to eSpeak NG.
    phones : tuple of str
        Intended IPA realisation, e.g. ``("p", "a", "p", "ɐ")``.
    kind : str
        ``"CVCV"`` or ``"VV"`` (diphthong).
    v1, v2 : str
        Tonic and post-tonic vowel categories of the paper (V2 in [i e u]).
    c : str
        The consonant of a CVCV word (``"ɣ"`` for the [ɣ]V[ɾ]V words), else ``""``.
    """

    word: str
    phones: tuple[str, ...]
    kind: str
    v1: str
    v2: str
    c: str = ""


@lru_cache(maxsize=None)
def _load(path: str) -> tuple[tuple[Word, ...], tuple[str, ...]]:
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
        words = tuple(Word(word=w["word"], phones=tuple(w["phones"]), kind=w["type"],
                           v1=w["v1"], v2=w["v2"], c=w.get("c", "")) for w in data["words"])
        demo = tuple(data["demo"])
    except (OSError, KeyError, ValueError, TypeError) as exc:
        raise WorkbenchError(f"cannot read the corpus: {exc}", path=p) from None
    return words, demo


def corpus_words(path: str | Path = CORPUS_PATH) -> tuple[Word, ...]:
    """All 102 stimuli, in the file's order."""
    return _load(str(path))[0]


def select_words(corpus: str | list[str] | tuple[str, ...], *, rng: np.random.Generator,
                 path: str | Path = CORPUS_PATH) -> list[Word]:
    """The words a session speaks, in spoken order.

    Parameters
    ----------
    corpus : str or list of str
        ``"demo"`` (about a dozen words, in the file's order), ``"full"`` (all 102
        stimuli in random order, each once, which gives the paper's realisation
        counts), or words by spelling (a list, or one comma-separated string),
        spoken in the order given.
    rng : numpy.random.Generator
        Shuffles the full corpus.

    Raises
    ------
    WorkbenchError
        For a word that is not in the corpus, or an empty selection.
    """
    words, demo = _load(str(path))
    by_name = {w.word: w for w in words}
    by_name.update({"".join(w.phones): w for w in words if "".join(w.phones) not in by_name})
    if isinstance(corpus, str):
        if corpus == "full":
            order = rng.permutation(len(words))
            return [words[i] for i in order]
        names = list(demo) if corpus == "demo" else [s.strip() for s in corpus.split(",") if s.strip()]
    else:
        names = [str(s).strip() for s in corpus]
    if not names:
        raise WorkbenchError("the corpus selection names no word")
    unknown = [n for n in names if n not in by_name]
    if unknown:
        raise WorkbenchError(f"word {unknown[0]!r} is not in the corpus (use 'demo', 'full', or "
                             f"words such as papa, tite, lhalhe, áe)")
    return [by_name[n] for n in names]
