"""A corpus of sessions processed together: the manifest, the state of each step, the
tasks, the engines that run them (a local process pool, or a Dask cluster) and the report.

- :mod:`analysis.batch.corpus` reads the corpus (a folder of session folders, or a
  ``corpus.json`` / ``corpus.csv`` listing them with speaker ids).
- :mod:`analysis.batch.state` says, per session and step, ``'done'``, ``'out of date'`` or
  ``'to do'`` from what the session's project holds.
- :mod:`analysis.batch.tasks` holds the two tasks: one session's steps in order
  (:func:`~analysis.batch.tasks.run_session`) and one speaker's database
  (:func:`~analysis.batch.tasks.build_speaker`); each returns a small summary.
- :mod:`analysis.batch.engines` runs them on a process pool or a Dask cluster.
- :mod:`analysis.batch.report` turns the summaries into tables and CSV files.
"""
