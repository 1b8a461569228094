"""The one validation mechanism: field metadata (:func:`setting`), checks and :func:`check_value`.

A frozen description declares each user-set number with :func:`setting` (unit, check,
description) and calls :func:`check_fields` when built; a command-line flag or a function
argument that sets the same quantity goes through :func:`check_value` (or
:func:`check_setting`) with the same check object, so every range is stated once.  A check is
one of

- :class:`Check`: a finite number (or an integer) in a range;
- :class:`Choice`: one of a fixed set (strings, ``true``/``false``);
- :class:`Pair`: ``(low, high)`` with ``low <= high``, each passing an item check;
- :class:`Items`: a list of values, each passing an item check.

Every failure is one line, ``<key> = <value>: expected <what> [<unit>]``, raised as
:class:`~fsms_design.errors.ConfigError` (a key of a file or a description) or
:class:`~fsms_design.errors.InputError` (an argument or a flag).  The ranges shared by
descriptions and flags (sample time, duration, work caps) are stated here once;
:mod:`fsms_design.config` uses the mechanism for the rig and re-exports ``setting``,
``check_fields``, ``check_value``, ``check_modes`` and ``Check``.
"""

from __future__ import annotations

import math
import numbers
import re
import tomllib
from dataclasses import dataclass, field, fields
from typing import Any, Protocol

import numpy as np

from .errors import ConfigError, InputError

MAX_MODES = 12
#: Deepest nesting of arrays and inline tables in a TOML file: a rig or study file needs 3, and
#: Python's recursive TOML parser overflows its stack at a few hundred.
MAX_TOML_DEPTH = 32
_WHOLE = object()


class BadValueError(Exception):
    """Raised by a check's ``convert``: what was expected, and which part of the value failed.

    ``suffix`` extends the key (``"[2]"`` for the third item of a list) and ``value`` is then
    that part; otherwise the whole value is reported.
    """

    def __init__(self, expected: str, suffix: str = "", value: Any = _WHOLE) -> None:
        super().__init__(expected)
        self.expected, self.suffix, self.value = expected, suffix, value


class AnyCheck(Protocol):
    """What :func:`check_value` needs of a check."""

    def describe(self) -> str:
        """Say in words what is valid."""

    def convert(self, raw: Any) -> Any:
        """The checked value (``float``, ``int``, a choice or a tuple), else :class:`BadValueError`."""


def _fmt(x: float) -> str:
    return f"{x:g}"


def _is_number(raw: Any) -> bool:
    return isinstance(raw, numbers.Real) and not isinstance(raw, bool | np.bool_)


@dataclass(frozen=True)
class Check:
    """A range check for one numeric key.

    Parameters
    ----------
    low, high
        Bounds; ``None`` means unbounded.
    low_open, high_open
        Whether the bound itself is excluded.
    integer
        Whether the value must be a whole number (a whole float such as ``2.0`` is accepted).
    """

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def describe(self) -> str:
        """Say in words what is valid, e.g. ``a finite number > 0``."""
        kind = "an integer" if self.integer else "a finite number"
        lo = None if self.low is None else ("> " if self.low_open else ">= ") + _fmt(self.low)
        hi = None if self.high is None else ("< " if self.high_open else "<= ") + _fmt(self.high)
        if lo and hi:
            lb = "(" if self.low_open else "["
            hb = ")" if self.high_open else "]"
            return f"{kind} in {lb}{_fmt(self.low)}, {_fmt(self.high)}{hb}"
        return " ".join(p for p in (kind, lo or hi) if p)

    def ok(self, v: float) -> bool:
        """Whether ``v`` lies in the range."""
        if self.low is not None and (v <= self.low if self.low_open else v < self.low):
            return False
        if self.high is not None and (v >= self.high if self.high_open else v > self.high):
            return False
        return True

    def convert(self, raw: Any) -> float | int:
        """``raw`` as ``int`` (integer checks) or ``float``, if it is a number in range."""
        if not _is_number(raw):
            raise BadValueError(self.describe())
        try:
            if isinstance(raw, numbers.Integral):
                v: float | int = int(raw) if self.integer else float(raw)
            else:
                f = float(raw)
                if not math.isfinite(f) or (self.integer and not f.is_integer()):
                    raise BadValueError(self.describe())
                v = int(f) if self.integer else f
        except OverflowError:  # an integer beyond the float range
            raise BadValueError(self.describe()) from None
        if not self.ok(v):
            raise BadValueError(self.describe())
        return v


@dataclass(frozen=True)
class Choice:
    """One of a fixed set of values, compared with their type (``1`` is not ``True``)."""

    options: tuple[Any, ...]

    def describe(self) -> str:
        """``true or false`` for booleans, else e.g. ``one of 'a', 'b'``."""
        if set(self.options) == {True, False} and all(isinstance(o, bool) for o in self.options):
            return "true or false"
        return "one of " + ", ".join(repr(o) for o in self.options)

    def ok(self, v: Any) -> bool:
        """Whether ``v`` is one of the options."""
        return any(type(v) is type(o) and v == o for o in self.options)

    def convert(self, raw: Any) -> Any:
        """The matching option."""
        if not self.ok(raw):
            raise BadValueError(self.describe())
        return raw


@dataclass(frozen=True)
class Pair:
    """``(low, high)``, each passing ``item``, with ``low <= high``; converted to a tuple."""

    item: Check

    def describe(self) -> str:
        """E.g. ``a pair (low, high) with low <= high, each a finite number > 0``."""
        return f"a pair (low, high) with low <= high, each {self.item.describe()}"

    def convert(self, raw: Any) -> tuple[float, float]:
        """The checked pair."""
        if not isinstance(raw, list | tuple) or len(raw) != 2:
            raise BadValueError(self.describe())
        try:
            lo, hi = (self.item.convert(x) for x in raw)
        except BadValueError:
            raise BadValueError(self.describe()) from None
        if lo > hi:
            raise BadValueError(self.describe())
        return (lo, hi)


@dataclass(frozen=True)
class Items:
    """A list of ``low..high`` values, each passing ``item``; converted to a tuple.

    With ``scalar`` one bare value stands for a list of one; with ``distinct`` no value may
    repeat.  A bad item is reported with its index, ``key[i] = value``.
    """

    item: Check | Choice
    low: int = 1
    high: int | None = None
    scalar: bool = False
    distinct: bool = False

    def describe(self) -> str:
        """E.g. ``a list of 1..12 values, each a finite number > 0``."""
        count = f"{self.low}..{self.high}" if self.high is not None else f"at least {self.low}"
        text = f"a list of {count} {'distinct ' if self.distinct else ''}values, each {self.item.describe()}"
        return f"{self.item.describe()}, or {text}" if self.scalar else text

    def convert(self, raw: Any) -> tuple[Any, ...]:
        """The checked items."""
        if not isinstance(raw, list | tuple):
            if self.scalar and _is_number(raw):
                return (self.item.convert(raw),)  # a bare number: the item's own message
            raise BadValueError(self.describe())
        if len(raw) < self.low or (self.high is not None and len(raw) > self.high):
            raise BadValueError(self.describe())
        out = []
        for i, x in enumerate(raw):
            try:
                out.append(self.item.convert(x))
            except BadValueError as r:
                raise BadValueError(r.expected, f"[{i}]", x) from None
        if self.distinct and len(set(out)) != len(out):
            raise BadValueError(self.describe())
        return tuple(out)


# --------------------------------------------------------------------------- common ranges
POSITIVE = Check(low=0.0, low_open=True)
NONNEGATIVE = Check(low=0.0)
FINITE = Check()
RATIO = Check(low=0.0, high=1.0, high_open=True)
#: A damping-ratio target: underdamped and decaying.
ZETA = Check(low=0.0, high=1.0, low_open=True, high_open=True)
MODE_COUNT = Check(low=1, high=MAX_MODES, integer=True)
BOOL = Choice((True, False))


#: Shortest sample time [s] of the controller and the servo: 100 kHz, faster than the digital
#: controllers of such rigs (the paper samples at 31 Hz, the default at 1 kHz).  Far below it the
#: sampled loop stops being computable: the Kalman filter's Riccati pencil has its eigenvalues
#: e^(lambda Ts) within ~lambda Ts of the unit circle and the solver gives up (observed at 1e-7 s
#: on unitau with six modes); 1e-5 s keeps two decades of margin.
MIN_SAMPLE_TIME = 1.0e-5
SAMPLE_TIME = Check(low=MIN_SAMPLE_TIME, high=1.0)
#: Longest simulated time [s] (one hour of rig time).
MAX_DURATION = 3600.0
DURATION = Check(low=0.0, high=MAX_DURATION, low_open=True)
#: Most samples of one simulation (duration / Ts + 1): the hour at the default 1 ms.  It bounds the
#: work and the result (536 bytes per sample with 12 modes, about 2 GB at the cap).
MAX_SAMPLES = 4_000_000
#: Most plant integration substeps of one simulation (samples times substeps per sample, see
#: :func:`fsms_design.numerics.substep_count`): the hour with 12 modes of paper-table1 needs 3.7e8;
#: at the ~3 us per compiled substep measured with 12 modes the cap is about an hour of work.
MAX_STEPS = 1_000_000_000
#: Most plant integration substeps within one sample: with more, one sample alone is seconds of
#: work (about 3 s at 3 us per substep), and a run reports progress and answers Ctrl-C only
#: between samples.  A 1 s sample of the default rig needs 2 700; the cap is reached only by a
#: very stiff beam sampled slowly (a 0.3 m, 10 mm thick beam with 12 modes needs 6e5 per second).
MAX_SUBSTEPS = 1_000_000
#: A seed of a random generator.
SEED = Check(low=0, integer=True)


# --------------------------------------------------------------------------- the mechanism
def setting(unit: str, check: AnyCheck, doc: str, *, default: Any = None, optional: bool = False) -> Any:
    """A dataclass field with its unit, check and description (the metadata every check reads).

    Used by the rig sections and by any other frozen description whose values a user sets
    (design options, simulation specs, MPC settings); :func:`check_fields` validates them.
    """
    meta = {"unit": unit, "check": check, "doc": doc, "optional": optional}
    if optional or default is not None:
        return field(default=default, metadata=meta)
    return field(metadata=meta)


def check_value(key: str, raw: Any, check: AnyCheck, unit: str = "", error: type[ConfigError | InputError] = ConfigError
                ) -> Any:
    """Type- and range-check one value against a check; the one check every entry point uses.

    Returns the converted value (``int`` for integer checks, ``float`` for numbers, a tuple
    for pairs and lists).

    Raises
    ------
    ConfigError or InputError (``error``)
        ``<key> = <value>: expected <what> [<unit>]``.
    """
    try:
        return check.convert(raw)
    except BadValueError as r:
        expected = f"{r.expected} [{unit}]" if unit else r.expected
        raise error(key + r.suffix, raw if r.value is _WHOLE else r.value, expected) from None


def check_fields(obj: Any, prefix: str = "", error: type[ConfigError | InputError] = ConfigError) -> None:
    """Check every field of a dataclass instance that carries :func:`setting` metadata.

    ``None`` passes for optional fields; everything else goes through :func:`check_value`, so
    the error names ``<prefix><field>``, the value and what is valid, with the unit.  The
    converted values are stored back (the instance may be frozen).
    """
    for f in fields(obj):
        meta = f.metadata
        if "check" not in meta:
            continue
        v = getattr(obj, f.name)
        if v is None and meta["optional"]:
            continue
        object.__setattr__(obj, f.name, check_value(f"{prefix}{f.name}", v, meta["check"], meta["unit"], error))


def check_setting(cls: type, name: str, raw: Any, key: str, error: type[ConfigError | InputError] = InputError
                  ) -> Any:
    """Check ``raw`` as the :func:`setting` field ``name`` of ``cls`` would be, naming ``key``.

    For a flag or argument that sets a described quantity (``--joint-limit`` sets
    ``mpc.joint_limit``): the range is the field's, stated once.
    """
    meta = next(f.metadata for f in fields(cls) if f.name == name)
    return check_value(key, raw, meta["check"], meta["unit"], error)


def check_modes(n: object, key: str = "modes", high: int = MAX_MODES,
                error: type[ConfigError | InputError] = ConfigError) -> int:
    """A mode count in ``[1, high]`` (default 1..12) given in a file, on the command line or in code."""
    check = MODE_COUNT if high == MAX_MODES else Check(low=1, high=high, integer=True)
    return int(check_value(key, n, check, "1", error))


def check_zeta(zeta: object, key: str = "zeta", error: type[ConfigError | InputError] = InputError) -> float:
    """A damping-ratio target in (0, 1)."""
    return float(check_value(key, zeta, ZETA, "1", error))


def check_angle(q_r0: object, min_cos: float = 0.0, key: str = "angle",
                error: type[ConfigError | InputError] = InputError) -> float:
    """A finite joint angle [rad]; with ``min_cos > 0`` also ``|cos q_r0| >= min_cos``.

    The coupling row ``M_rf`` is proportional to ``cos q_r0`` (Eq. 16): near +-90 deg the joint
    cannot damp the beam (see :attr:`fsms_design.design.DesignOptions.min_cos_angle`).
    """
    q = float(check_value(key, q_r0, FINITE, "rad", error))
    c = abs(math.cos(q))
    if c < min_cos:
        lim = math.degrees(math.acos(min_cos))
        raise error(key, q_r0, f"a joint angle with |cos q_r0| >= {min_cos:g}, i.e. |q_r0| within {lim:.1f} deg "
                               f"of 0 or 180 deg (here {math.degrees(q):.1f} deg, |cos q_r0| = {c:.3g}: M_rf ~ "
                               "cos q_r0 vanishes near +-90 deg, so the joint cannot damp the beam there)")
    return q


def check_sample_count(duration: float, sample_time: float, key: str = "duration",
                       error: type[ConfigError | InputError] = ConfigError) -> int:
    """The samples ``floor(duration / Ts) + 1`` of a simulation: at least two, at most :data:`MAX_SAMPLES`.

    ``duration`` and ``sample_time`` are already checked against :data:`DURATION` and
    :data:`SAMPLE_TIME`; the error names ``key`` (the duration) and the longest duration that fits.
    """
    if duration < sample_time:
        raise error(key, duration, f"at least one sample time, {sample_time:g} s")
    samples = math.floor(duration / sample_time + 1e-9) + 1
    if samples > MAX_SAMPLES:
        longest = (MAX_SAMPLES - 1) * sample_time
        raise error(key, duration, f"at most {MAX_SAMPLES} samples, i.e. <= {longest:.6g} s at a sample time of "
                                   f"{sample_time:g} s (this would be {samples} samples)")
    return samples


def check_step_count(duration: float, sample_time: float, substeps: int, why: str, *,
                     duration_key: str = "duration", sample_time_key: str = "sample_time",
                     error: type[ConfigError | InputError] = ConfigError) -> int:
    """The plant substeps of a run: at most :data:`MAX_SUBSTEPS` per sample, :data:`MAX_STEPS` in all.

    ``substeps`` is the loop's count per sample and ``why`` says what sets it (e.g. ``the
    highest modal frequency 2.1e+04 rad/s``).  Too many per sample blames the sample time,
    too many in all the duration, with the longest that fits.
    """
    samples = math.floor(duration / sample_time + 1e-9) + 1
    if substeps > MAX_SUBSTEPS:
        raise error(sample_time_key, sample_time, f"at most {MAX_SUBSTEPS} plant integration substeps per sample: "
                                                  f"{why} needs {substeps} per {sample_time:g} s sample "
                                                  "(a shorter sample time, fewer modes or a softer beam)")
    if samples * substeps > MAX_STEPS:
        longest = (MAX_STEPS // substeps - 1) * sample_time
        fits = f"<= {longest:.4g} s" if longest >= sample_time else "no duration (fewer modes or a softer beam)"
        raise error(duration_key, duration, f"at most {MAX_STEPS:g} plant integration substeps: {why} needs "
                                            f"{substeps} substeps per {sample_time:g} s sample, so {fits}")
    return samples * substeps


# --------------------------------------------------------------------------- TOML and JSON files
#: Brackets, strings and comments of TOML: only the brackets outside strings and comments nest.
#: The same scan serves JSON, whose strings are TOML's basic strings (and which has no
#: comments or literal strings: a ``#`` or ``'`` outside a string is invalid JSON anyway).
_TOML_TOKENS = re.compile(r'"""(?:[^\\]|\\.)*?"""|\'\'\'.*?\'\'\'|"(?:[^"\\\n]|\\.)*"|\'[^\'\n]*\'|#[^\n]*|[\[\]{}]',
                          re.DOTALL)
#: Deepest nesting of arrays and objects in a JSON file (a gains file needs 3): Python's JSON
#: parser recurses too and ends in a RecursionError a few hundred levels down.
MAX_JSON_DEPTH = MAX_TOML_DEPTH


def check_nesting(text: str, source: str, key: str, language: str = "TOML",
                  error: type[ConfigError | InputError] = ConfigError) -> None:
    """Refuse ``text`` whose arrays and tables/objects nest deeper than the cap, before any parser sees it.

    The one scan for TOML (:data:`MAX_TOML_DEPTH`) and JSON (:data:`MAX_JSON_DEPTH`) files:
    ``<key> = '<source>': expected <language> with arrays and ... nested at most N deep (line L
    nests deeper)``.
    """
    cap = MAX_TOML_DEPTH if language == "TOML" else MAX_JSON_DEPTH
    line = _deeper_than(text, cap)
    if line is not None:
        what = "arrays and inline tables" if language == "TOML" else "arrays and objects"
        raise error(key, source, f"{language} with {what} nested at most {cap} deep (line {line} nests deeper)")


def _deeper_than(text: str, cap: int) -> int | None:
    """The line where ``[ ]``/``{ }`` of TOML or JSON ``text`` first nest deeper than ``cap``, else ``None``."""
    depth = 0
    for m in _TOML_TOKENS.finditer(text):
        tok = m.group()
        if tok in "[{":
            depth += 1
            if depth > cap:
                return text.count("\n", 0, m.start()) + 1
        elif tok in "]}":
            depth = max(0, depth - 1)
    return None


def read_toml(text: str, source: str, key: str = "config") -> dict[str, Any]:
    """Parse TOML ``text`` read from ``source``, its nesting limited to :data:`MAX_TOML_DEPTH` before parsing.

    Raises
    ------
    ConfigError
        ``<key> = '<source>'``: nested too deeply (Python's parser would overflow its stack),
        or not valid TOML.
    """
    check_nesting(text, source, key, "TOML")
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(key, source, f"valid TOML ({exc})") from None
