"""PDF rendering of a report page with WeasyPrint.

WeasyPrint is a Python package (``pip install weasyprint``) that needs the Pango text
library (``libpango-1.0-0`` and ``libpangoft2-1.0-0`` on Debian/Ubuntu, ``pango`` on
Homebrew) and a few fonts (DejaVu is used when present); ``libharfbuzz-subset0`` is
optional and makes font subsetting faster.  Inline SVG figures are drawn as
vectors; ``h1``–``h3`` headings become the PDF outline (bookmarks).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import IO

from ..errors import FsmsError
from ..io import write_atomic


def write_pdf(html: str, path: str | Path, *, base_url: str | Path | None = None) -> int:
    """Render ``html`` to ``path`` (atomically); return the number of pages.

    Raises
    ------
    FsmsError
        If WeasyPrint (or the Pango library it needs) is not available.
    """
    writer, pages = render_pdf(html, base_url=base_url)
    write_atomic(path, writer)
    return pages


def render_pdf(html: str, *, base_url: str | Path | None = None) -> tuple[Callable[[IO[bytes]], None], int]:
    """Lay out ``html`` as PDF pages: a writer of the PDF (for :class:`~fsms_design.io.OutputSet`) and the page count.

    Raises
    ------
    FsmsError
        If WeasyPrint (or the Pango library it needs) is not available.
    """
    try:
        with warnings.catch_warnings():  # "HarfBuzz-Subset will be required": optional, faster subsetting
            warnings.simplefilter("ignore", DeprecationWarning)
            import weasyprint
    except (ImportError, OSError) as exc:  # OSError: Pango missing
        raise FsmsError(f"PDF reports need WeasyPrint and the Pango library ({exc})") from None
    logging.getLogger("weasyprint").setLevel(logging.ERROR)
    logging.getLogger("fontTools").setLevel(logging.ERROR)
    doc = weasyprint.HTML(string=html, base_url=str(base_url) if base_url else None).render()
    return (lambda fh: doc.write_pdf(fh)), len(doc.pages)
