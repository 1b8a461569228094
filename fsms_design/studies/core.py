"""What a study is made of: cases, their outcomes, the kind registry and the result a kind assembles.

A *study kind* is one function registered with :func:`study_kind`.  It receives the
loaded :class:`~fsms_design.studies.spec.Study` and returns a :class:`Plan`: the
independent :class:`Case` objects to compute (in parallel, cached) and an ``assemble``
callable that turns their :class:`Outcomes` into a :class:`StudyResult` (tables, figures,
findings, a one-line summary) in the main process.  The report module writes that result
to ``reports/<study>/``.

A case is a small picklable description: a module-level function and its parameters
(plain data and :class:`~fsms_design.config.Rig` objects).  The runner calls
``func(params, rng)`` with a ``numpy.random.Generator`` seeded from the study seed and the
case key, so every case is reproducible on its own, in any process or on any cluster.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ConfigError
from ..frozen import FrozenMap
from ..status import Status, Verdict, worst

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from .spec import Study

CaseFunc = Callable[[Mapping[str, Any], np.random.Generator], Any]


# --------------------------------------------------------------------------- cases
@dataclass(frozen=True)
class Case:
    """One independent computation of a study.

    Attributes
    ----------
    key
        Unique within the study, human-readable (``"unitau/locked/n=3"``); it names the
        case in the report and seeds its random generator.
    func
        A module-level function ``func(params, rng) -> value`` (picklable by reference).
        It must be pure: its value depends only on ``params`` and ``rng``.
    params
        Plain data (numbers, strings, lists, dicts) and rigs.  Together with the code
        version it is the case's cache key.
    """

    key: str
    func: CaseFunc
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not self.key or not isinstance(self.key, str):
            raise ValueError(f"case key = {self.key!r}: expected a non-empty string")
        if getattr(self.func, "__qualname__", "").count("<locals>"):
            raise ValueError(f"case {self.key}: func must be a module-level function (picklable)")


@dataclass(frozen=True)
class CaseOutcome:
    """What became of one case: its value, or the error that stopped it.

    Attributes
    ----------
    key
        The case key.
    ok
        Whether the case returned a value.
    value
        The returned value (``None`` when it failed).
    error
        ``"ExceptionType: message"`` when it failed, else ``""``.
    traceback
        The formatted traceback of a failure (for the report), else ``""``.
    runtime_s
        Wall time of the computation [s] (of the original run for a cached outcome).
    seed
        The seed of the case's generator.
    cached
        Whether the outcome came from the cache.
    """

    key: str
    ok: bool
    value: Any = None
    error: str = ""
    traceback: str = ""
    runtime_s: float = 0.0
    seed: int = 0
    cached: bool = False


class Outcomes(Mapping[str, CaseOutcome]):
    """The outcomes of a study's cases, in case order, keyed by case key."""

    def __init__(self, outcomes: Sequence[CaseOutcome]) -> None:
        self._d = {o.key: o for o in outcomes}

    def __getitem__(self, key: str) -> CaseOutcome:
        return self._d[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def value(self, key: str, default: Any = None) -> Any:
        """The value of case ``key``, or ``default`` if it failed or does not exist."""
        o = self._d.get(key)
        return o.value if o is not None and o.ok else default

    @property
    def failed(self) -> tuple[CaseOutcome, ...]:
        """The failed outcomes."""
        return tuple(o for o in self._d.values() if not o.ok)

    @property
    def cached(self) -> int:
        """How many outcomes came from the cache."""
        return sum(o.cached for o in self._d.values())


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Table:
    """A report table: column names, their units and rows of numbers or strings.

    ``units`` has one entry per column (``""`` for text columns, ``"1"`` for
    dimensionless numbers).  Cells are ``float``, ``int``, ``str`` or ``None`` (missing,
    e.g. a failed case; NaN and infinities become ``None``).
    """

    name: str
    title: str
    columns: tuple[str, ...]
    units: tuple[str, ...]
    rows: tuple[tuple[Any, ...], ...]
    note: str = ""

    def __post_init__(self) -> None:
        if len(self.units) != len(self.columns):
            raise ValueError(f"table {self.name}: {len(self.columns)} columns but {len(self.units)} units")
        rows = tuple(tuple(_cell(v) for v in r) for r in self.rows)
        for r in rows:
            if len(r) != len(self.columns):
                raise ValueError(f"table {self.name}: row {r!r} does not have {len(self.columns)} cells")
        object.__setattr__(self, "rows", rows)

    @property
    def headers(self) -> tuple[str, ...]:
        """Column headers as shown and written to CSV: ``name [unit]`` (text columns: ``name``)."""
        return tuple(f"{c} [{u}]" if u else c for c, u in zip(self.columns, self.units, strict=True))


def _cell(v: Any) -> Any:
    """Normalise a cell: numpy scalars to Python, NaN to ``None``."""
    if isinstance(v, np.generic):
        v = v.item()
    if isinstance(v, bool) or v is None or isinstance(v, str | int):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    raise ValueError(f"table cell {v!r}: expected a number, a string or None")


@dataclass(frozen=True, eq=False)
class FigureOut:
    """A figure of a report.

    Attributes
    ----------
    family
        The figure name a study file selects (``figures = ["convergence"]``); several
        figures (e.g. one per rig) may share a family.
    name
        Unique file stem (``mode_shapes_unitau_locked``).
    caption
        One or two sentences saying what is shown.
    figure
        The matplotlib figure (closed by the report writer).
    """

    family: str
    name: str
    caption: str
    figure: Figure


@dataclass(frozen=True)
class Finding:
    """A key result in plain words, with its status when it is a claim.

    Attributes
    ----------
    text
        The result, with its numbers (computed, never typed in).
    status
        How the claim stands (:class:`~fsms_design.status.Status`); ``None`` for a plain
        observation that claims nothing (e.g. "the first mode is at 15.3 rad/s").
    reason
        One line saying why, when the status is not ``ok``.
    """

    text: str
    status: Status | None = None
    reason: str = ""

    def __post_init__(self) -> None:
        if self.status is not None:
            object.__setattr__(self, "status", Status(self.status))


@dataclass(frozen=True)
class Executive:
    """The executive block at the top of a report, written from the data.

    Attributes
    ----------
    question
        What the study asks, in one sentence.
    answer
        The answer with its numbers.
    confidence
        How far the answer can be trusted and why (what was checked, the tolerances, sizes).
    caveats
        What the answer does not cover or where it could mislead.
    """

    question: str
    answer: str
    confidence: str
    caveats: tuple[str, ...] = ()


@dataclass(frozen=True)
class Override:
    """A value in force in the study that differs from its rig's file (listed first in the report's appendix).

    Attributes
    ----------
    rig
        The rig label (``""``: every rig of the study).
    key
        The rig key (``"mpc.joint_limit"``) or the quantity (``"servo bandwidth in force"``).
    value
        The value the study uses (a number in the key's unit, or text).
    unit
        Its unit (``""`` for text).
    reason
        Why it differs (the study parameter that sets it, the rule that caps it).
    """

    rig: str
    key: str
    value: Any
    unit: str
    reason: str


#: Significant figures of the numbers a report shows (tables and text); CSV and JSON keep full precision.
SIG_FIGS = 3


def fmt_num(v: Any, unit: str = "", sig: int = SIG_FIGS) -> str:
    """A number as a report shows it: ``sig`` significant figures, ``None``/NaN as "–", then the unit.

    Integers print in full; floats of magnitude in [1e-3, 1e5) in fixed notation (``0.00994``,
    ``36.4``, ``1235``: no more decimals than ``sig`` significant figures need, trailing zeros
    dropped: ``0.05``), others in scientific notation (``2.98e-10``).  Text and booleans print as
    they are.
    """
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        text = "–"
    elif isinstance(v, bool):
        text = "yes" if v else "no"
    elif isinstance(v, int | np.integer):
        text = str(int(v))
    elif isinstance(v, float | np.floating):
        text = _sig(float(v), sig)
    elif isinstance(v, list | tuple):
        text = ", ".join(fmt_num(x, sig=sig) for x in v)
    else:
        text = str(v)
    return f"{text} {unit}" if unit and text != "–" else text


def _sig(v: float, sig: int) -> str:
    if v == 0.0:
        return "0"
    a = abs(v)
    if 1e-3 <= a < 1e5:
        decimals = max(0, sig - 1 - math.floor(math.log10(a)))
        text = f"{v:.{decimals}f}"
        r = abs(float(text))
        if r and math.floor(math.log10(r)) > math.floor(math.log10(a)) and decimals:  # 9.996 -> 10.0, not 10.00
            text = f"{v:.{decimals - 1}f}"
        if "." in text:  # at most sig figures: 0.05 stays 0.05, not 0.0500
            text = text.rstrip("0").rstrip(".")
        return "0" if float(text) == 0.0 else text
    mant, exp = f"{v:.{sig - 1}e}".split("e")
    if "." in mant:
        mant = mant.rstrip("0").rstrip(".")
    return f"{mant}e{int(exp)}"


@dataclass(frozen=True)
class StudyResult:
    """What a kind's ``assemble`` returns: the content of the report.

    Attributes
    ----------
    summary
        One line with the main result (shown in ``reports/index.html``).
    findings
        Key results in plain words, with numbers: :class:`Finding` (a plain string is a
        finding without a status).
    tables, figures
        Report tables and figures.
    data
        Further JSON-able data written to ``data.json`` (arrays allowed).
    executive
        The question / answer / confidence / caveats block (``None``: the report writes one from
        the summary, the findings and the cases).
    overrides
        Values in force that differ from the rigs' files (:class:`Override`).
    """

    summary: str
    findings: tuple[Finding | str, ...] = ()
    tables: tuple[Table, ...] = ()
    figures: tuple[FigureOut, ...] = ()
    data: Mapping[str, Any] = field(default_factory=dict)
    executive: Executive | None = None
    overrides: tuple[Override, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "findings", tuple(f if isinstance(f, Finding) else Finding(str(f))
                                                   for f in self.findings))
        object.__setattr__(self, "overrides", tuple(self.overrides))

    @property
    def verdict(self) -> Verdict:
        """The study's status: the worst of its findings' (``ok`` when no finding claims anything); with more
        than two claims of that status the reason counts them and gives the first."""
        claims = [Verdict(f.status, f.reason or f.text) for f in self.findings if f.status is not None]
        top = worst(claims)
        same = [v for v in claims if v.status is top.status]
        if top.ok or len(same) <= 2:
            return top
        return Verdict(top.status, f"{len(same)} of {len(claims)} claims {top.status.value}: {same[0].reason} "
                                   f"(and {len(same) - 1} more: see the findings)", top.numbers)


@dataclass(frozen=True)
class Plan:
    """A kind's plan: the cases to compute and how to assemble their outcomes."""

    cases: tuple[Case, ...]
    assemble: Callable[[Study, Outcomes], StudyResult]

    def __post_init__(self) -> None:
        object.__setattr__(self, "cases", tuple(self.cases))
        keys = [c.key for c in self.cases]
        dup = sorted({k for k in keys if keys.count(k) > 1})
        if dup:
            raise ValueError(f"duplicate case keys {dup}")


# --------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class StudyKind:
    """A registered study kind.

    Attributes
    ----------
    name
        The ``kind`` a study file names.
    plan
        ``plan(study) -> Plan``.
    params
        The kind's own study keys and their defaults (their types are enforced).
    figures, tables
        The figure families and table names the kind can produce (a study selects among them).
    """

    name: str
    plan: Callable[[Study], Plan]
    params: Mapping[str, Any]
    figures: tuple[str, ...]
    tables: tuple[str, ...]

    @property
    def doc(self) -> str:
        """First line of the plan function's docstring."""
        return (self.plan.__doc__ or "").strip().splitlines()[0] if self.plan.__doc__ else ""


KINDS: dict[str, StudyKind] = {}


def study_kind(
    name: str, *, params: Mapping[str, Any], figures: Sequence[str], tables: Sequence[str]
) -> Callable[[Callable[[Study], Plan]], Callable[[Study], Plan]]:
    """Register a study kind (decorator).

    Examples
    --------
    >>> @study_kind("my-sweep", params={"targets": [0.02, 0.05]}, figures=["poles"],
    ...             tables=["sweep"])  # doctest: +SKIP
    ... def my_sweep(study):
    ...     cases = [Case(f"zeta={z}", solve_one, {"rig": study.rigs[0][1], "zeta": z})
    ...              for z in study.params["targets"]]
    ...     return Plan(tuple(cases), assemble_sweep)
    """

    def register(fn: Callable[[Study], Plan]) -> Callable[[Study], Plan]:
        if name in KINDS and KINDS[name].plan is not fn:
            raise ValueError(f"study kind {name!r} registered twice")
        KINDS[name] = StudyKind(name, fn, FrozenMap(params), tuple(figures), tuple(tables))
        return fn

    return register


def kind_of(name: str) -> StudyKind:
    """The registered kind ``name`` (the built-in kinds are loaded on first use)."""
    from . import kinds  # noqa: F401 - importing registers the built-in kinds

    if name not in KINDS:
        raise ConfigError("study.kind", name, f"one of {sorted(KINDS)}")
    return KINDS[name]
