"""Studies of the top-level API (:mod:`fsms_design.api`): :func:`list_studies`, :func:`run_study`."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from ..config import load_rig as _load_rig
from ..errors import InputError

if TYPE_CHECKING:  # types only: the study runner loads the simulator
    from ..studies import StudyRun


# --------------------------------------------------------------------------- studies
@dataclass(frozen=True, repr=False, eq=False)
class StudyOutcome:
    """A study that has run (:func:`run_study`): its result, findings and report.

    Attributes
    ----------
    run
        The :class:`~fsms_design.studies.StudyRun` (result, every case's outcome, errors).
    report
        The report page written (``OUT/<study>/index.html``), or ``None`` without ``out``.

    Examples
    --------
    See :func:`run_study`.
    """

    run: StudyRun
    report: Path | None = None

    @property
    def name(self) -> str:
        """The study's name."""
        return self.run.study.name

    @property
    def ok(self) -> bool:
        """Whether every case ran and the study assembled."""
        return self.run.ok

    @property
    def summary(self) -> str:
        """The one-line result (as in the reports' index), or the error."""
        return self.run.result.summary if self.run.result is not None else self.run.error

    @property
    def findings(self) -> list[str]:
        """The key results in words, with their status."""
        if self.run.result is None:
            return []
        return [f"[{f.status.value}] {f.text}" if getattr(f, "status", None) is not None else f.text
                for f in self.run.result.findings]

    def __repr__(self) -> str:
        where = f", report {self.report}" if self.report is not None else ""
        return f"StudyOutcome({self.name!r}, {self.run.status}, {len(self.run.outcomes)} cases{where})"


def list_studies() -> dict[str, str]:
    """Every study the runner finds: ``./studies``, else the definitions shipped with the package.

    Returns
    -------
    dict
        Study name -> title.

    Examples
    --------
    >>> import fsms_design as fd
    >>> "paper-reproduction" in fd.list_studies()
    True
    """
    from ..studies import list_studies as _list

    return _list()


def run_study(name: str | Path, *, quick: bool = False, out: str | Path | None = None, config: str | Path | None = None,
              jobs: int = 1, cache: str | Path | None = None, force: bool = False, pdf: bool = True,
              progress: bool | None = None) -> StudyOutcome:
    """Run one study (a name of :func:`list_studies` or a study TOML file) and optionally write its report.

    Parameters
    ----------
    name
        Study name or file.
    quick
        Apply the study's ``[quick]`` overrides (reduced size, as ``--quick``).
    out
        Reports folder: writes ``out/<study>/index.html`` (and ``report.pdf``) and ``out/index.html``.
    config
        A rig (preset or TOML file) replacing the study's own rigs.
    jobs
        Local worker processes (1: in this process).
    cache
        Case-cache folder (``None``: no cache).
    force
        Recompute every case (the cache is refreshed).
    pdf
        Render the PDF report too (needs WeasyPrint's Pango).
    progress
        ``None``: a bar of the cases on an interactive terminal only; ``True``/``False``.

    Returns
    -------
    StudyOutcome
        The run, its summary and findings, the report's path.

    Raises
    ------
    ConfigError
        An unknown study or a bad study file (before anything runs).

    Examples
    --------
    A study file of one's own (here two assumed modes against the exact cantilever; the
    shipped studies are larger: ``fd.run_study("modal-convergence", quick=True, out="reports")``):

    >>> import pathlib, tempfile
    >>> import fsms_design as fd
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "tiny.toml"
    >>> _ = path.write_text('''
    ... [study]
    ... name = "tiny"
    ... kind = "modal-convergence"
    ... rigs = ["unitau"]
    ... max_modes = 2
    ... joints = ["locked"]
    ... track_modes = 1
    ... ''')
    >>> res = fd.run_study(path)
    >>> res
    StudyOutcome('tiny', ok, 3 cases)
    >>> res.summary
    'n = 2: frequency errors ≤ 0.4 % (modes 1..1); min MAC 0.999974'
    """
    from ..checks import Check, check_value
    from ..studies import CaseCache, Executors, assemble_study, compute_study, find_study, load_study

    jobs = int(check_value("jobs", jobs, Check(low=1, integer=True), error=InputError))
    rig = _load_rig(config) if config is not None else None
    study = load_study(find_study(str(name)), quick=quick, rig=rig)
    with Executors(jobs) as executors:
        computed = compute_study(study, executors, CaseCache(None if cache is None else str(cache)), force=force,
                                 show_progress=progress)
    run = assemble_study(computed)
    report = None
    if out is not None:
        from ..io import writable_folder
        from ..report import write_index, write_report

        folder = writable_folder(str(out))
        report = write_report(run, folder, command=f"fsms_design.run_study({study.name!r}, quick={quick})", pdf=pdf)
        write_index(folder)
    return StudyOutcome(run, report)
