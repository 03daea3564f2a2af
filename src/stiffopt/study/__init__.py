"""Workcell studies (thesis 4.2, appendix E): reach-style sweeps of a process over many targets and
workpiece placements, resumable (SQLite store), on a local process pool or Dask.

Entry points: :func:`load_study` (YAML -> :class:`Study`), :func:`run_study` (compute into a results
folder), :func:`load_results` (read a results folder -> :class:`StudyResults`), :func:`write_csv`,
:func:`write_report`.
"""

from __future__ import annotations

from .config import Study, StudySpec, load_study, study_from_dict
from .export import summary_rows, summary_table, write_csv
from .report import write_report
from .results import MetricResults, PlacementSummary, StudyResults, load_results
from .runner import RunInfo, recommend_results, run_study
from .store import ResultsStore, read_meta
from .targets import TargetSet, generate_targets

__all__ = [
    "Study",
    "StudySpec",
    "load_study",
    "study_from_dict",
    "run_study",
    "RunInfo",
    "recommend_results",
    "load_results",
    "StudyResults",
    "MetricResults",
    "PlacementSummary",
    "write_csv",
    "write_report",
    "summary_rows",
    "summary_table",
    "ResultsStore",
    "read_meta",
    "TargetSet",
    "generate_targets",
]
