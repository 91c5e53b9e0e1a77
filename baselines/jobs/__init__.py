"""What ``nbt-bench`` runs: the comparison (:mod:`~baselines.jobs.compare`; its tables and
plots :mod:`~baselines.jobs.report`, the shipped models :mod:`~baselines.jobs.shipped`, its
plan :mod:`~baselines.jobs.plan`), one agent's episodes (:mod:`~baselines.jobs.run`), scoring one's
own agent (:mod:`~baselines.jobs.evaluate`), training the learned comparators
(:mod:`~baselines.jobs.train`), sweeps and the Ray cluster (:mod:`~baselines.jobs.sweep`,
:mod:`~baselines.jobs.cluster`), rliable's aggregates (:mod:`~baselines.jobs.aggregate`),
the diagnostics and the calibration (:mod:`~baselines.jobs.diagnose`,
:mod:`~baselines.jobs.calibration`), the benchmarks (:mod:`~baselines.jobs.bench`) and the
papers' figures (:mod:`~baselines.jobs.figures`).
"""
