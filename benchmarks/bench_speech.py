"""Speech benchmarks: alignment accuracy (simulated and real speech, against Praat) and
spectrogram speed.

Run: ``.venv/bin/python benchmarks/bench_speech.py [--quick]``

1. Simulated sessions: the simulator's voice (analysis.simulate.speech.speak_session: eSpeak NG
   pt-br, rate 165 wpm +-10 %, pitch 45 +-8, room noise, pauses) speaks the 102-word corpus;
   ``segment_audio`` finds the words and aligns their phones with its own (different) rates,
   pitches and voice variants. Share of phone boundaries within 10/20/25 ms of the truth.
2. Real recordings (shared/data/speech-textgrid, English, hand-made labels): our aligner (voice
   en-us) and Praat's own aligner (SpeechSynthesizer + Sound + TextGrid: "To TextGrid
   (align)", what the editor's "Align interval" runs) on the same files; each reference
   boundary is scored by its distance to the nearest boundary of each aligner (the aligners
   phonetise the text themselves, so their phones are not the hand-labelled ones); and,
   stricter, each hand-labelled phone start is compared with the start of the phone an
   edit-distance alignment of the label sequences matches it to.
3. Spectrogram of a 10-minute recording, time relative to one FFT of the same samples.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import scipy.fft
import soundfile as sf

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.speech.align import AlignSettings, align_utterance, segment_audio  # noqa: E402
from analysis.speech.evaluation import (boundaries, matched_boundary_errors,  # noqa: E402
                                        nearest_boundary_errors, sequence_boundary_errors,
                                        shares)
from analysis.speech.inventory import arpabet_to_ipa, sampa_to_ipa  # noqa: E402
from analysis.speech.spectrogram import NARROW_BAND, WIDE_BAND, spectrogram  # noqa: E402
from analysis.speech.textgrid import read_textgrid  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "speech-textgrid"
REAL = {  # wav, phone TextGrid + tier, word TextGrid + tier
    "bobby": ("praatio_bobby.wav", "praatio_bobby_phones.TextGrid", "phone",
              "praatio_bobby_words.TextGrid", "word"),
    "mary": ("praatio_mary.wav", "praatio_mary.TextGrid", "phone",
             "praatio_mary.TextGrid", "word"),
    "damon": ("praatio_damon_set_test.wav", "praatio_damon_set_test.TextGrid", "phons",
              "praatio_damon_set_test.TextGrid", "words"),
}
PRAAT_SCRIPT = """form Align
    sentence wav x.wav
    sentence text hello
    sentence language English (America)
    sentence out out.TextGrid
endform
orig = Read from file: wav$
sound = Resample: 44100, 50
grid = To TextGrid: "utterance", ""
Set interval text: 1, 1, text$
synth = Create SpeechSynthesizer: language$, "Male1"
selectObject: synth, sound, grid
aligned = To TextGrid (align): 1, 1, 1, -35, 0.1, 0.1
Save as text file: out$
"""


def fmt(s: dict) -> str:
    return (f"n={s['n']:4d}  <=10ms {100 * s['within_10ms']:5.1f} %  <=20ms "
            f"{100 * s['within_20ms']:5.1f} %  <=25ms {100 * s['within_25ms']:5.1f} %  "
            f"mean {s['mean_ms']:5.1f} ms" + (f" ({s['missed']} unmatched)" if s["missed"] else ""))


def bench_simulated(seeds, settings: AlignSettings, label: str, voice: str = "pt-br") -> None:
    from analysis.simulate.corpus import corpus_words
    from analysis.simulate.speech import speak_session

    words = list(corpus_words())
    errors, flags = [], []
    t_total = 0.0
    audio_s = 0.0
    for seed in seeds:
        rng = np.random.default_rng(seed)
        order = rng.permutation(len(words))
        ws = [words[i] for i in order]
        sp = speak_session(ws, voice=voice, rate_wpm=165.0, rate_jitter=0.1, pitch=45.0,
                           pitch_jitter=8.0, pause_s=(0.4, 0.8), lead_s=0.5, rng=rng)
        t0 = time.perf_counter()
        seg = segment_audio(sp.samples, sp.sample_rate, [w.word for w in ws], settings=settings)
        t_total += time.perf_counter() - t0
        audio_s += sp.duration
        hyp_words = [w for w in seg.words if w.label]
        if len(hyp_words) != len(ws):
            print(f"  seed {seed}: {len(hyp_words)} words found of {len(ws)}")
        for (ws_, we_, _), truth in zip(sp.words, sp.phones):
            hyp = [p for p in seg.phones if p.label and p.start >= ws_ - 0.3
                   and p.end <= we_ + 0.3]
            err = matched_boundary_errors(truth, hyp)
            errors.append(err)
            ref_t = np.array([a for a, _, _ in truth] + [truth[-1][1]])
            flags.append(confidence_at(seg, ref_t + err))
    e = np.concatenate(errors)
    print(f"  {label:<28} {fmt(shares(e))}   {t_total:.1f} s for {audio_s:.0f} s of audio "
          f"(x {t_total / audio_s:.3f})")
    print(f"  {'':<28} {flag_line(e, np.concatenate(flags))}")


def bench_long_file(seed: int, settings: AlignSettings) -> None:
    """A whole simulated session (102 prompts, pauses between) aligned as one text by
    ``align`` (cut at its pauses, pieces aligned and stitched) and prompt by prompt by
    ``segment_audio``, on the same audio."""
    from analysis.simulate.corpus import corpus_words
    from analysis.simulate.speech import speak_session
    from analysis.speech.align import align

    words = list(corpus_words())
    rng = np.random.default_rng(seed)
    ws = [words[i] for i in rng.permutation(len(words))]
    sp = speak_session(ws, voice="pt-br", rate_wpm=165.0, rate_jitter=0.1, pitch=45.0,
                       pitch_jitter=8.0, pause_s=(0.4, 0.8), lead_s=0.5, rng=rng)
    truth = [p for ph in sp.phones for p in ph]
    for label, run in (("prompt by prompt", lambda: segment_audio(
            sp.samples, sp.sample_rate, [w.word for w in ws], settings=settings)),
                       ("one text, cut at pauses", lambda: align(
            sp.samples, sp.sample_rate, " ".join(w.word for w in ws), settings=settings))):
        t0 = time.perf_counter()
        seg = run()
        t = time.perf_counter() - t0
        found = [w.label for w in seg.words if w.label]
        ok = found == [w.word for w in ws]
        e = sequence_boundary_errors(truth, seg.phones)
        print(f"  {label:<28} {fmt(shares(e))}   x {t / sp.duration:.3f} of "
              f"{sp.duration:.0f} s" + ("" if ok else f"  ({len(found)} words found)"))


def confidence_at(seg, times: np.ndarray) -> np.ndarray:
    """Confidence of the phone boundary of `seg` nearest to each of `times` (NaN: none)."""
    t = seg.boundaries("phones")
    c = seg.confidence()
    return c[np.argmin(np.abs(np.asarray(times)[:, None] - t[None, :]), axis=1)]


def flag_line(errors_s: np.ndarray, confidence: np.ndarray, far_ms: float = 50.0) -> str:
    """How many boundaries more than `far_ms` off the confidence flags as doubtful, and how
    many it flags in all."""
    from analysis.speech.segmentation import DOUBTFUL

    far = np.abs(errors_s) * 1000 > far_ms
    flagged = np.nan_to_num(confidence, nan=1.0) < DOUBTFUL
    k = int(far.sum())
    caught = int((far & flagged).sum())
    return (f"confidence: {caught} of the {k} boundaries > {far_ms:g} ms off flagged"
            + (f" ({100 * caught / k:.0f} %)" if k else "")
            + f"; {100 * flagged.mean():.1f} % of all flagged")


def praat_align(wav: Path, text: str, workdir: Path) -> list:
    script = workdir / "align.praat"
    script.write_text(PRAAT_SCRIPT, encoding="utf-8")
    out = workdir / (wav.stem + "_praat.TextGrid")
    subprocess.run(["praat", "--run", str(script), str(wav), text, "English (America)",
                    str(out)], check=True, capture_output=True, timeout=120)
    return read_textgrid(out).tier("phoneme").entries


def reference_ipa(entries: list, name: str) -> list:
    """The hand labels as IPA (bobby: ARPAbet, damon: SAMPA, mary: IPA); labels without an
    IPA reading (bobby's merged "PT") are kept as they are."""
    def one(label):
        if not label.strip() or name == "mary":
            return label
        try:
            return (arpabet_to_ipa if name == "bobby" else
                    lambda x: sampa_to_ipa(x, language="en"))([label])[0]
        except ValueError:
            return label
    return [(a, b, one(lab)) for a, b, lab in entries]


def bench_real(settings: AlignSettings) -> None:
    if not DATA.is_dir():
        print("  (no shared/data/speech-textgrid: skipped)")
        return
    have_praat = shutil.which("praat") is not None
    ours, praat, ours_seq, praat_seq, conf = [], [], [], [], []
    t_ours = t_praat = audio_s = 0.0
    with tempfile.TemporaryDirectory() as tmp:
        for name, (wav, tgp, tier, tgw, wtier) in REAL.items():
            x, sr = sf.read(DATA / wav, dtype="float32")
            x = x if x.ndim == 1 else x.mean(axis=1)
            audio_s += len(x) / sr
            ref = read_textgrid(DATA / tgp).tier(tier).entries
            text = " ".join(e[2] for e in read_textgrid(DATA / tgw).tier(wtier).entries
                            if e[2].strip()).lower()
            t0 = time.perf_counter()
            seg = align_utterance(x, sr, text, voice="en-us", settings=settings).segmentation
            t_ours += time.perf_counter() - t0
            e_ours = nearest_boundary_errors(ref, seg.phones)
            ours.append(e_ours)
            ref_t = boundaries(ref)
            hyp_t = seg.boundaries("phones")
            nearest = hyp_t[np.argmin(np.abs(ref_t[:, None] - hyp_t[None, :]), axis=1)]
            conf.append(confidence_at(seg, nearest))
            ours_seq.append(sequence_boundary_errors(reference_ipa(ref, name), seg.phones))
            line = f"  {name:<6} ours  {fmt(shares(e_ours))}"
            if have_praat:
                t0 = time.perf_counter()
                praat_phones = praat_align(DATA / wav, text, Path(tmp))
                e_praat = nearest_boundary_errors(ref, praat_phones)
                praat_seq.append(sequence_boundary_errors(reference_ipa(ref, name),
                                                          praat_phones))
                t_praat += time.perf_counter() - t0
                praat.append(e_praat)
                line += f"\n  {'':<6} praat {fmt(shares(e_praat))}"
            print(line)
    print(f"  all    ours  {fmt(shares(np.concatenate(ours)))}   ({t_ours:.1f} s, "
          f"x {t_ours / audio_s:.3f} of the {audio_s:.1f} s of audio)")
    print(f"         ours  {flag_line(np.concatenate(ours), np.concatenate(conf))}")
    if praat:
        print(f"  all    praat {fmt(shares(np.concatenate(praat)))}   ({t_praat:.1f} s)")
    else:
        print("  (praat not installed: no comparison)")
    print(f"  phones matched by label alignment (a reference phone left unmatched counts as "
          f"a miss):\n  all    ours  {fmt(shares(np.concatenate(ours_seq)))}")
    if praat_seq:
        print(f"  all    praat {fmt(shares(np.concatenate(praat_seq)))}")


def _best(fn, repeats: int = 3) -> float:
    """Shortest of `repeats` timings (the machine is shared)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def bench_spectrogram(minutes: float = 10.0) -> None:
    for sr in (16000, 44100):
        x = (0.1 * np.random.default_rng(0).standard_normal(int(minutes * 60 * sr))
             ).astype(np.float32)
        base = _best(lambda: scipy.fft.rfft(x))
        for name, settings in (("wide-band", WIDE_BAND), ("narrow-band", NARROW_BAND)):
            t = _best(lambda: spectrogram(x, sr, settings))
            spec = spectrogram(x[: sr], sr, settings)
            n_frames = len(x) // round(settings.step_s * sr) + 1
            print(f"  {minutes:g} min at {sr} Hz, {name:<11} {t:6.2f} s = {t / base:5.1f} x one "
                  f"FFT of the samples ({base:.2f} s); {n_frames} frames x "
                  f"{spec.power_db.shape[1]} bins")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="one simulated seed, default only")
    args = ap.parse_args()
    default = AlignSettings()
    plain = AlignSettings(rate_factors=(1.0,))
    voices = AlignSettings(variants=("", "+m3", "+f2"))
    print("1. simulated sessions (102-word corpus, simulator's voice), phone boundaries:")
    seeds = [0] if args.quick else [0, 1]
    bench_simulated(seeds, plain, "DTW, one fitted rate")
    if not args.quick:
        bench_simulated(seeds, default, "3 rates (default)")
        bench_simulated(seeds, voices, "3 rates x 3 voice variants")
        print("   another synthetic speaker (eSpeak voice variant) for the recording, default "
              "aligner:")
        for variant in ("pt-br+f3", "pt-br+klatt"):
            bench_simulated(seeds[:1], default, f"recorded by {variant}", voice=variant)
    print("1b. one long file: the session's audio as one text vs prompt by prompt:")
    bench_long_file(0, plain)
    print("2. real English recordings vs hand labels (nearest boundary):")
    bench_real(default)
    if not args.quick:
        print("   the same, classic DTW (Euclidean distance, symmetric steps, one fitted rate):")
        bench_real(AlignSettings(rate_factors=(1.0,), metric="euclidean", diagonal_weight=2.0))
        print("   the same, plain DTW with one fitted rate:")
        bench_real(plain)
        print("   the same, 3 rates x 3 voice variants:")
        bench_real(voices)
    print("3. spectrogram speed:")
    bench_spectrogram()


if __name__ == "__main__":
    main()
