"""Speech step of the pipeline (paper Section 3.2).

Modules:

- :mod:`~analysis.speech.inventory`: the IPA / SAMPA / eSpeak NG table, viseme groups, the
  corpus spelling rules for eSpeak's symbols;
- :mod:`~analysis.speech.espeak`: eSpeak NG through its C library, samples plus timed phones;
- :mod:`~analysis.speech.segmentation`: the words/phones model with undoable edits and checks;
- :mod:`~analysis.speech.textgrid`: Praat TextGrid and Audacity label files;
- :mod:`~analysis.speech.spectrogram`: wide- and narrow-band spectrograms;
- :mod:`~analysis.speech.features`, :mod:`~analysis.speech.dtw`: MFCC and dynamic time warping;
- :mod:`~analysis.speech.align`: automatic alignment of a recording or a whole session;
- :mod:`~analysis.speech.long_audio`: recordings of any length, cut at pauses and stitched;
- :mod:`~analysis.speech.hmm`: the aligner that learns the speaker (monophone HMMs);
- :mod:`~analysis.speech.confidence`: per-boundary confidence;
- :mod:`~analysis.speech.language`: whether the speech sounds like the voice used;
- :mod:`~analysis.speech.threads`: one BLAS thread for the small products of alignment;
- :mod:`~analysis.speech.evaluation`: boundary errors against a reference.
"""
