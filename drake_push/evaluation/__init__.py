"""The paper's evaluation at its scale (issue 12): a library of parts and
tasks, sweeps of episodes over it on Dask, the action parameters chosen by
measurement, and the report.

* :mod:`drake_push.evaluation.suite`: the suite generator (``scenarios/suite/``).
* :mod:`drake_push.evaluation.sweep`: ``drake-push bench``, resumable, on Dask.
* :mod:`drake_push.evaluation.tune`: ``drake-push tune``, the action grid.
* :mod:`drake_push.evaluation.report`: ``report.md``, figures and CSV.

This is a face of the package: it may use every layer below it.
"""
