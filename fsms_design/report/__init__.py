"""Study reports: HTML page, PDF, figures, tables and data under ``reports/<study>/``, and their checks.

- :func:`write_report` / :func:`write_index` (:mod:`.writer`);
- :func:`write_pdf` (:mod:`.pdf`, WeasyPrint);
- :func:`check_reports` (:mod:`.check`): the checks CI runs on the generated reports.
"""

from __future__ import annotations

from .check import check_reports, check_study_report
from .pdf import write_pdf
from .writer import ReportJob, finish_study, fmt, report_is_current, write_index, write_report

__all__ = [
    "ReportJob", "check_reports", "check_study_report", "finish_study", "fmt", "report_is_current", "write_index",
    "write_pdf", "write_report",
]
