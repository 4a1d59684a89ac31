"""eSpeak NG through its C library: real synthesis, phoneme events, timing."""

import threading

import numpy as np
import pytest

from analysis.speech.espeak import EspeakError, synthesize


def _labels(synth):
    return [p.ipa for p in synth.phones if p.ipa]


@pytest.mark.parametrize("word, expected", [
    ("papa", ["p", "a", "p", "ɐ"]),
    ("tite", ["t", "i", "t", "ɪ"]),
    ("kiki", ["k", "i", "k", "i"]),
    ("lalu", ["l", "a", "l", "u"]),
    ("palha", ["p", "a", "ʎ", "ɐ"]),
    ("lhalhu", ["ʎ", "a", "ʎ", "u"]),
    ("rari", ["ɣ", "a", "ɾ", "i"]),
    ("fafe", ["f", "a", "f", "ɪ"]),
    ("xaxu", ["ʃ", "a", "ʃ", "u"]),
    ("pai", ["p", "a", "ɪ"]),
    ("péu", ["p", "ɛ", "ʊ"]),
])
def test_pt_br_phoneme_events(word, expected):
    s = synthesize(word)
    assert s.sample_rate == 22050
    assert _labels(s) == expected
    assert s.unknown == []
    assert [w.text for w in s.words] == [word]


def test_phones_tile_the_audio_and_words_span_their_phones():
    s = synthesize("papa palha tite", voice="pt-br", word_gap_ms=200)
    assert s.samples.dtype == np.float32 and s.samples.ndim == 1
    assert 0 < np.abs(s.samples).max() <= 1.0
    starts = np.array([p.start_s for p in s.phones])
    ends = np.array([p.end_s for p in s.phones])
    assert starts[0] == 0.0 and ends[-1] == pytest.approx(s.duration)
    np.testing.assert_array_equal(starts[1:], ends[:-1])
    assert np.all(ends > starts)
    assert [w.text for w in s.words] == ["papa", "palha", "tite"]
    for i, w in enumerate(s.words):
        own = [p for p in s.phones if p.word == i]
        assert own[0].start_s == w.start_s and own[-1].end_s == w.end_s
    # the 200 ms word gap is a pause between words
    gaps = [s.words[i + 1].start_s - s.words[i].end_s for i in range(2)]
    assert min(gaps) > 0.15
    seg = s.segmentation()
    assert [w[2] for w in seg["words"] if w[2]] == ["papa", "palha", "tite"]
    assert seg["words"][-1][1] == pytest.approx(s.duration)


def test_events_match_the_audio():
    """The [a] of 'papa' is loud, the closure of the second [p] is near silent."""
    s = synthesize("papa", rate=140)
    sr = s.sample_rate
    a = next(p for p in s.phones if p.ipa == "a")
    p2 = [p for p in s.phones if p.ipa == "p"][1]
    rms = lambda p: np.sqrt(np.mean(s.samples[int(p.start_s * sr):int(p.end_s * sr)] ** 2))
    assert rms(a) > 5 * rms(p2)


def test_rate_changes_duration():
    slow, fast = synthesize("papa", rate=100), synthesize("papa", rate=300)
    assert slow.words[0].end_s - slow.words[0].start_s > \
        1.8 * (fast.words[0].end_s - fast.words[0].start_s)


def test_english_voices():
    for voice in ("en", "en-us"):
        s = synthesize("Bobby ripped the ledger", voice=voice)
        assert [w.text for w in s.words] == ["Bobby", "ripped", "the", "ledger"]
        assert _labels(s)[:2] == ["b", "ɑ"]
        assert s.unknown == []


def test_other_voice_keeps_espeak_symbols_as_unknown():
    s = synthesize("guten Tag", voice="de")
    assert s.unknown and all(p.ipa in s.unknown or p.ipa == "" for p in s.phones)


def test_thread_safe():
    results = {}

    def run(word):
        results[word] = _labels(synthesize(word))

    threads = [threading.Thread(target=run, args=(w,)) for w in ("papa", "xaxu", "palha") * 2]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert results["papa"] == ["p", "a", "p", "ɐ"]
    assert results["xaxu"] == ["ʃ", "a", "ʃ", "u"]
    assert results["palha"] == ["p", "a", "ʎ", "ɐ"]


def test_bad_requests():
    with pytest.raises(EspeakError, match="voice"):
        synthesize("papa", voice="no-such-voice")
    with pytest.raises(EspeakError, match="empty"):
        synthesize("  ")
    with pytest.raises(EspeakError, match="rate"):
        synthesize("papa", rate=10)


def test_the_same_request_gives_the_same_speech_whatever_came_before():
    """eSpeak NG keeps its wave generator's state between syntheses (pitch flutter, gain);
    the library is reloaded, so the result depends on the request alone."""
    from analysis.speech import espeak

    def fresh(text, **kw):
        espeak.clear_cache()                           # synthesize, not the kept result
        return synthesize(text, **kw)

    first = fresh("papa tite", rate=170)
    fresh("lhalhe chucho rira quico", rate=150, pitch=30)
    fresh("Bobby ripped the ledger", voice="en-us")
    again = fresh("papa tite", rate=170)
    np.testing.assert_array_equal(again.samples, first.samples)
    assert again.phones == first.phones and again.words == first.words
    # a repeated request is answered from the kept results, as a copy callers may change
    kept = synthesize("papa tite", rate=170)
    kept.samples[:] = 0
    np.testing.assert_array_equal(synthesize("papa tite", rate=170).samples, first.samples)
