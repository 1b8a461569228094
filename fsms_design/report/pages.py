"""Checks of the rendered PDF pages (pypdfium2): ink outside the page's text area, table headers lost in print.

Every page of ``report.pdf`` is rasterised at :data:`DPI` (grey levels) and

- no ink may fall in the page's margins except the running header (the study title, top left) and footer
  (the page number, bottom right) that the ``@page`` rules of :mod:`.templates` put there: the margins are
  those of :data:`~fsms_design.report.templates.PAGE_MARGINS_MM` for the page's orientation;
- every column header (``<th>``) of every table of the HTML page must be in the text the PDF shows on its
  pages: a column pushed past the page edge is still in the PDF's content, but outside the page box, where
  no reader sees it (so only the text within each page's box counts).

The layout check of :func:`~fsms_design.report.pdf.page_overflows` looks at WeasyPrint's boxes; this one at the
pixels, so it also sees what a box does not bound (a long unbreakable cell, a list marker, an SVG drawn past
its viewport).  pypdfium2 (PDFium, Apache-2.0/BSD) is an optional (``dev``) dependency: without it
:func:`pages_note` says the checks were skipped.
"""

from __future__ import annotations

import math
import re
import unicodedata
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .templates import MARGIN_TEXT_PT, PAGE_MARGINS_MM

#: Resolution [dots per inch] of the rendered pages: 1 px = 0.56 mm, fine enough to see ink a millimetre into a
#: 13 mm margin, coarse enough to render a page in a few tens of milliseconds.
DPI = 45.0
#: A pixel is ink when its grey level (0 black .. 255 white) is below this: the palest fills the reports use
#: (``#f7f7f7`` = 247, the executive block) are ink; the faintest anti-aliasing fringes (a few % coverage) not.
INK_LEVEL = 250
#: Ink tolerated beyond an edge of the text area [mm]: a collapsed table border's outer half (0.5 CSS px,
#: 0.13 mm) lies outside the table's box, which may touch the edge; one pixel more is added at the pixel size
#: (:func:`frame_pixels`) because anti-aliasing greys the pixel next to the one an edge falls in (seen at the
#: right edge of a full-width table: 247 one pixel out).
BORDER_MM = 0.13
_MM_PER_PT = 25.4 / 72.0
#: Removed before comparing texts: whitespace, hyphens, soft hyphens, zero-width spaces and the marks PDFium
#: extracts for a hyphen that ends a line (U+0002 from bounded text, U+FFFE from a text range).
_SOFT = re.compile(r"[\s\u00ad\u200b\-\u2010\u2011\u0002\ufffe]+")


@dataclass(frozen=True)
class PageFrame:
    """Where ink may be on one page [mm from the page's top-left corner].

    Attributes
    ----------
    width, height
        The page size.
    text
        The text area ``(left, top, right, bottom)``: the page less its ``@page`` margins.
    header, footer
        The bands ``(top, bottom)`` of the running header (in the top margin) and footer (in the bottom margin),
        within the text area's width: centred in their margin (CSS margin boxes align their content in the
        middle), one font size either side of the centre line, which holds a line of text (1.17 em for DejaVu
        Sans) with 0.4 em to spare for pixel rounding.
    orientation
        ``"portrait"`` or ``"landscape"``.
    """

    width: float
    height: float
    text: tuple[float, float, float, float]
    header: tuple[float, float]
    footer: tuple[float, float]
    orientation: str


def page_frame(width_mm: float, height_mm: float) -> PageFrame:
    """The :class:`PageFrame` of a page of the given size: its margins those of its orientation."""
    orientation = "landscape" if width_mm > height_mm else "portrait"
    top, right, bottom, left = PAGE_MARGINS_MM[orientation]
    half = MARGIN_TEXT_PT * _MM_PER_PT
    head, foot = top / 2, height_mm - bottom / 2
    return PageFrame(width_mm, height_mm, (left, top, width_mm - right, height_mm - bottom),
                     (head - half, head + half), (foot - half, foot + half), orientation)


def _span(lo_mm: float, hi_mm: float, px_per_mm: float, slack_mm: float, n: int) -> tuple[int, int]:
    """Pixel indices ``[i0, i1)`` not entirely outside ``[lo - slack, hi + slack]`` (clipped to ``0..n``)."""
    i0 = math.floor((lo_mm - slack_mm) * px_per_mm)
    i1 = math.ceil((hi_mm + slack_mm) * px_per_mm)
    return max(i0, 0), min(max(i1, 0), n)


def frame_pixels(frame: PageFrame, shape: tuple[int, int], dpi: float = DPI) -> dict[str, tuple[int, int]]:
    """The frame in pixel indices ``[i0, i1)`` of a page rendered at ``dpi`` (rows, columns ``shape``), each
    widened by :data:`BORDER_MM` and one pixel: ``cols`` the text area's columns, ``rows`` its rows,
    ``header``/``footer`` the bands' rows."""
    px = dpi / 25.4
    slack = BORDER_MM + 1.0 / px
    left, top, right, bottom = frame.text
    return {"cols": _span(left, right, px, slack, shape[1]), "rows": _span(top, bottom, px, slack, shape[0]),
            "header": _span(*frame.header, px, slack, shape[0]), "footer": _span(*frame.footer, px, slack, shape[0])}


def _regions(shape: tuple[int, int], spans: Mapping[str, tuple[int, int]]) -> Iterator[tuple[str, np.ndarray]]:
    """The margin regions where ink is a problem, as boolean masks: the left and right strips (whole height),
    the top and bottom strips between them less the header and footer bands."""
    rows, cols = np.arange(shape[0])[:, None], np.arange(shape[1])[None, :]
    (c0, c1), (r0, r1) = spans["cols"], spans["rows"]
    inside = (cols >= c0) & (cols < c1)
    band = np.zeros((shape[0], 1), bool)
    for key in ("header", "footer"):
        band[spans[key][0]:spans[key][1]] = True
    yield "left", np.broadcast_to(cols < c0, shape)
    yield "right", np.broadcast_to(cols >= c1, shape)
    yield "top", inside & (rows < r0) & ~band
    yield "bottom", inside & (rows >= r1) & ~band


def ink_problems(gray: np.ndarray, frame: PageFrame, dpi: float = DPI) -> list[str]:
    """Where a page rendered at ``dpi`` (grey levels, rows from the top) has ink in its margins, one line per
    margin: how far it reaches beyond the text area and where it is [mm from the page's top-left corner]."""
    ink = gray < INK_LEVEL
    spans = frame_pixels(frame, gray.shape, dpi)
    mm = 25.4 / dpi
    left, top, right, bottom = frame.text
    out = []
    for where, mask in _regions(gray.shape, spans):
        r, c = np.nonzero(ink & mask)
        if r.size == 0:
            continue
        x0, x1, y0, y1 = c.min() * mm, (c.max() + 1) * mm, r.min() * mm, (r.max() + 1) * mm
        beyond = {"left": left - x0, "right": x1 - right, "top": top - y0, "bottom": y1 - bottom}[where]
        what = "" if where in ("left", "right") else f" outside the running {'header' if where == 'top' else 'footer'}"
        out.append(f"ink in the {where} margin{what}, up to {beyond:.1f} mm beyond the text area "
                   f"(x {x0:.1f}–{x1:.1f} mm, y {y0:.1f}–{y1:.1f} mm from the top left of the "
                   f"{frame.orientation} page)")
    return out


def squeeze(text: str) -> str:
    """``text`` as compared with the PDF's text: compatibility-normalised (NFKC: ``µ`` and ``μ``, ligatures),
    without whitespace and hyphens (:data:`_SOFT`), so that a header wrapped or hyphenated in a narrow column
    still matches."""
    return _SOFT.sub("", unicodedata.normalize("NFKC", text))


def lost_headers(pdf_text: str, headers: Mapping[str, Sequence[str]]) -> list[str]:
    """The column headers (``{table: [header, ...]}``) not in ``pdf_text``, one line each."""
    every = squeeze(pdf_text)
    return [f"column {h!r} of table {table!r} is not in the PDF" for table, hs in headers.items()
            for h in dict.fromkeys(hs) if squeeze(h) and squeeze(h) not in every]


def _pdfium() -> Any:
    try:
        import pypdfium2
    except ImportError:
        return None
    return pypdfium2


def pages_note() -> str | None:
    """One line for the check's output when the rendered-page checks cannot run (``None`` when they can)."""
    if _pdfium() is None:
        return ("note: pypdfium2 is not installed: the rendered-page checks of report.pdf (ink outside the text "
                "area, table headers in the PDF text) were skipped (pip install pypdfium2)")
    return None


def rendered_page_problems(path: str | Path, headers: Mapping[str, Sequence[str]], dpi: float = DPI) -> list[str]:
    """Problems of the rendered pages of the PDF at ``path`` (see the module docstring); ``headers``: the
    ``<th>`` texts of each table of the HTML page.  Empty when pypdfium2 is missing (:func:`pages_note`)."""
    pdfium = _pdfium()
    if pdfium is None:
        return []
    try:
        doc = pdfium.PdfDocument(str(path))
        try:
            out, text = _scan(doc, dpi)
        finally:
            doc.close()
    except (pdfium.PdfiumError, OSError) as exc:
        return [f"report.pdf does not render in PDFium: {exc}"]
    return out + [f"report.pdf: {p}" for p in lost_headers(text, headers)]


def _scan(doc: Any, dpi: float) -> tuple[list[str], str]:
    """The ink problems of every page of an open PDFium document and the text its pages show (within each
    page's box: what lies beyond is not on the page)."""
    out, texts = [], []
    for number in range(1, len(doc) + 1):
        page = doc[number - 1]
        w, h = page.get_size()
        gray = page.render(scale=dpi / 72.0, grayscale=True).to_numpy()
        frame = page_frame(w * _MM_PER_PT, h * _MM_PER_PT)
        out += [f"report.pdf page {number}: {p}" for p in ink_problems(gray.reshape(gray.shape[:2]), frame, dpi)]
        texts.append(page.get_textpage().get_text_bounded(left=0, bottom=0, right=w, top=h))
    return out, "\n".join(texts)
