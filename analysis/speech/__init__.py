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
- :mod:`~analysis.speech.evaluation`: boundary errors against a reference.
"""
