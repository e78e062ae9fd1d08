"""Studies: many closed-loop runs on the study runner, one small protocol for all.

A study is a frozen dataclass of its parameters that can

- list its ``cases(options)`` (plain dicts: ``case_id``, config ``overrides``, ``meta``
  columns, optionally the ``maneuver`` the lander carries),
- fly one case, ``run_case(case, config) -> row`` (picklable: it runs on worker processes
  or a Dask cluster),
- ``summarise(table, out)`` into tables and the text a user reads, and
- ``plot(table, out)`` its figures.

:func:`run` does the rest the same way for every study: workers or Dask, rows written as
they finish, resume, crash isolation, progress bar (:mod:`sim.studies.runner`). The CLI
(``python -m sim study NAME``) is built from :func:`registry`; ``python -m sim compare`` is
the :class:`~sim.studies.compare.CompareStudy`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import pandas as pd

from sim.studies.runner import StudyError, run_study

__all__ = ["ExecutionOptions", "Study", "StudyError", "StudyResult", "registry", "run"]


@dataclass(frozen=True)
class ExecutionOptions:
    """How a study runs, whichever study it is.

    Attributes
    ----------
    out_dir : path
        Gets ``rows.jsonl`` (as cases finish), ``study.json`` and the tables and plots.
    workers : int or None
        Local worker processes (None: all cores). Ignored with ``dask_address``.
    dask_address : str or None
        Scheduler address of a running Dask cluster.
    resume : bool
        Keep the rows already in ``out_dir`` and run only the missing cases.
    retry_errors : bool
        With ``resume``, also re-run cases recorded with an error.
    plots : bool
    progress : bool
        Progress bars (cases, failures, ETA).
    """

    out_dir: Path
    workers: int | None = None
    dask_address: str | None = None
    resume: bool = False
    retry_errors: bool = False
    plots: bool = True
    progress: bool = True

    def __post_init__(self):
        object.__setattr__(self, "out_dir", Path(self.out_dir))

    @classmethod
    def from_args(cls, args) -> ExecutionOptions:
        """From the CLI's common study flags."""
        return cls(Path(args.out), args.workers, args.dask, args.resume, args.retry_errors,
                   not args.no_plots, True)


@dataclass
class StudyResult:
    """A finished study: its table (one row per case, in case order), the files written
    (name -> path) and the summary text the CLI prints."""

    table: pd.DataFrame
    paths: dict = field(default_factory=dict)
    text: str = ""


class Study(Protocol):
    """The contract of a study (see the module docstring)."""

    name: str
    config: str | None

    def params(self) -> dict:
        """The parameters a resume must match (``study.json``)."""

    def cases(self, options: ExecutionOptions) -> list[dict]:
        """The cases, validated before any is flown."""

    def run_case(self, case: dict, config: str | None) -> dict:
        """Fly one case; returns its row (never raises for the case's own error)."""

    def summarise(self, table: pd.DataFrame, out: Path) -> StudyResult:
        """Tables (written under ``out``) and the summary text."""

    def plot(self, table: pd.DataFrame, out: Path) -> dict:
        """Figures written under ``out``, name -> path."""


def run(study: Study, options: ExecutionOptions) -> StudyResult:
    """Run every case of ``study`` as ``options`` say, then summarise and plot."""
    cases = study.cases(options)
    table = run_study(study.name, cases, options.out_dir, study.params(), config=study.config,
                      workers=options.workers, dask_address=options.dask_address,
                      resume=options.resume, retry_errors=options.retry_errors,
                      case_fn=study.run_case, progress=options.progress)
    result = study.summarise(table, options.out_dir)
    if options.plots:
        result.paths.update(study.plot(result.table, options.out_dir))
    return result


def registry() -> dict:
    """The studies the CLI offers, name -> study class (each with ``add_arguments(parser)``
    and ``from_args(args)``). Imported on first use: the study modules import the
    simulation, which imports this package's runner."""
    from sim.studies.compare import CompareStudy
    from sim.studies.detection import DetectionStudy
    from sim.studies.failure_pairs import FailurePairsStudy
    from sim.studies.failure_time import FailureTimeStudy
    from sim.studies.imu import ImuStudy
    from sim.studies.maneuver import ManeuverStudy

    return {s.name: s for s in (ManeuverStudy, ImuStudy, DetectionStudy, FailureTimeStudy,
                                FailurePairsStudy, CompareStudy)}
