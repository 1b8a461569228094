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
from typing import IO, Any

from ..errors import FsmsError
from ..io import write_atomic


def write_pdf(html: str, path: str | Path, *, base_url: str | Path | None = None) -> int:
    """Render ``html`` to ``path`` (atomically); return the number of pages.

    Raises
    ------
    FsmsError
        If WeasyPrint (or the Pango library it needs) is not available.
    """
    writer, pages, _overflows = render_pdf(html, base_url=base_url)
    write_atomic(path, writer)
    return pages


def render_pdf(html: str, *, base_url: str | Path | None = None) -> tuple[Callable[[IO[bytes]], None], int,
                                                                         list[str]]:
    """Lay out ``html`` as PDF pages: a writer of the PDF (for :class:`~fsms_design.io.OutputSet`), the page
    count and what reaches beyond a page's text area (:func:`page_overflows`).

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
    return (lambda fh: doc.write_pdf(fh)), len(doc.pages), page_overflows(doc)


#: Elements whose right edge must stay within the page's content area (a table cut at the page edge loses
#: its right-hand columns in print); 0.5 CSS px of rounding allowed (0.13 mm).  Inline SVG boxes carry the
#: namespaced tag ``{http://www.w3.org/2000/svg}svg``.
CHECKED_TAGS = ("table", "figure", "svg", "img", "pre")
_SLACK_PX = 0.5
_MM_PER_PX = 25.4 / 96.0


def _tag(box: Any) -> str | None:
    tag = getattr(box, "element_tag", None)
    return tag.rpartition("}")[2] if tag else None


def page_overflows(doc: Any) -> list[str]:
    """Layout problems of a laid-out WeasyPrint document, one line each (empty when everything fits): boxes
    that reach beyond their page's content area (page, element, id, how far in mm) and figures whose drawing
    and caption are on different pages."""
    out = []
    pages_of: dict[str, dict[str, set[int]]] = {}
    for number, page in enumerate(doc.pages, start=1):
        box = page._page_box
        right = box.content_box_x() + box.width
        stack = [(c, "") for c in box.children]
        while stack:
            b, fig = stack.pop()
            tag = _tag(b)
            if tag == "figure":
                fig = b.element.get("id", "") if getattr(b, "element", None) is not None else ""
            if fig and tag in ("svg", "img", "figcaption"):
                pages_of.setdefault(fig, {}).setdefault("caption" if tag == "figcaption" else "drawing",
                                                        set()).add(number)
            stack.extend((c, fig) for c in (getattr(b, "children", ()) or ()))
            if tag not in CHECKED_TAGS or type(b).__name__ == "TableBox":  # the table's wrapper box is enough
                continue
            edge = b.border_box_x() + b.border_width()
            if edge > right + _SLACK_PX:
                ident = b.element.get("id", "") if getattr(b, "element", None) is not None else ""
                out.append(f"page {number}: <{tag}{f' id={ident}' if ident else ''}> reaches "
                           f"{(edge - right) * _MM_PER_PX:.1f} mm beyond the page's text area")
    for fig, where in pages_of.items():
        if where.get("caption") and where.get("drawing") and where["caption"] != where["drawing"]:
            out.append(f"figure {fig}: drawing on page(s) {sorted(where['drawing'])}, caption on page(s) "
                       f"{sorted(where['caption'])}")
    return out
