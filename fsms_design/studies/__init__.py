"""Studies declared as data (``studies/*.toml``), run in parallel with a result cache.

- :mod:`.spec`: study files -> :class:`Study`;
- :mod:`.core`: :class:`Case`, :class:`Plan`, :class:`StudyResult`, the kind registry
  (:func:`study_kind`);
- :mod:`.runner`: executors (local processes, Dask), progress, :func:`run_study`;
- :mod:`.cache`: the sources a case depends on, hashing, the case cache;
- :mod:`.kinds`: the built-in kinds (one module each).

The report package (:mod:`fsms_design.report`) turns a :class:`StudyRun` into files.
"""

from __future__ import annotations

from .cache import CaseCache, case_seed, code_version, package_digest
from .core import (
    KINDS,
    Case,
    CaseOutcome,
    FigureOut,
    Outcomes,
    Plan,
    StudyKind,
    StudyResult,
    Table,
    kind_of,
    study_kind,
)
from .runner import (
    Computed,
    Executors,
    StudyRun,
    assemble_study,
    compute_study,
    plan_study,
    planned_key,
    run_study,
)
from .spec import Study, find_study, list_studies, load_study, study_dir, study_files

__all__ = [
    "KINDS", "Case", "CaseCache", "CaseOutcome", "Computed", "Executors", "FigureOut", "Outcomes", "Plan",
    "Study", "StudyKind", "StudyResult", "StudyRun", "Table", "assemble_study", "case_seed", "code_version",
    "compute_study", "find_study", "kind_of", "list_studies", "load_study", "package_digest", "plan_study",
    "planned_key", "run_study", "study_dir", "study_files", "study_kind",
]
