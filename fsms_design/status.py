"""The one vocabulary of outcomes shared by designs, simulations, MPC runs, studies and reports.

Every result of the workbench states how it ended, and every claim it makes, with a
:class:`Status` from this list (the strings are the JSON values):

========================  =====================================================================
``ok``                    achieved and measured well
``warning``               achieved, with a caveat worth reading (the reason says which)
``target-missed``         a design or loop that works but does not reach its damping target
``spillover-unstable``    the modes the design knows are fine, an unmodelled one is unstable
``unstable``              a closed loop with an eigenvalue on or outside the stability boundary
``saturated``             an actuator limit held on more than a small share of the samples
``no-decay``              nothing to measure: no decay above the noise floor, or one too fast to fit
                          (the reason then bounds it: ``ζ ≳ X``); a number would lie
``fit-poor``              a decay was there, but the damped-sinusoid fit does not describe it
``diverged``              a simulation left the model's range (non-finite, beyond the limits)
``singular_M_rf``         the literal Eq. 28 law met ``cos q_r ≈ 0`` (``M_rf`` vanishes)
``failed``                a computation did not complete (solver failure, exception)
========================  =====================================================================

:class:`Verdict` pairs a status with a one-line reason and the numbers behind it;
:func:`worst` combines several (the most severe wins, by the order of :data:`SEVERITY`).
A derived number whose inputs were not measured well is never printed as a number: it is
``None`` in JSON and "–" with the reason in reports.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Any

from .frozen import FrozenMap


class Status(StrEnum):
    """How a run ended or how a claim stands (see the module docstring for the meanings)."""

    OK = "ok"
    WARNING = "warning"
    TARGET_MISSED = "target-missed"
    SPILLOVER_UNSTABLE = "spillover-unstable"
    UNSTABLE = "unstable"
    SATURATED = "saturated"
    NO_DECAY = "no-decay"
    FIT_POOR = "fit-poor"
    DIVERGED = "diverged"
    SINGULAR = "singular_M_rf"
    FAILED = "failed"


#: Severity order, least severe first: :func:`worst` returns the last one present.
SEVERITY: tuple[Status, ...] = (
    Status.OK, Status.WARNING, Status.NO_DECAY, Status.FIT_POOR, Status.SATURATED, Status.TARGET_MISSED,
    Status.SPILLOVER_UNSTABLE, Status.UNSTABLE, Status.SINGULAR, Status.DIVERGED, Status.FAILED,
)
_RANK = {s: i for i, s in enumerate(SEVERITY)}


@dataclass(frozen=True)
class Verdict:
    """A status with its one-line reason and the measured numbers behind it.

    Parameters
    ----------
    status
        One of :class:`Status` (a string value is converted).
    reason
        One line saying why, with the numbers (empty for a plain ``ok``).
    numbers
        The measured values the reason refers to (JSON-able).
    """

    status: Status
    reason: str = ""
    numbers: Mapping[str, Any] = field(default_factory=FrozenMap)

    def __post_init__(self) -> None:
        object.__setattr__(self, "status", Status(self.status))
        object.__setattr__(self, "numbers", FrozenMap(self.numbers))

    @property
    def ok(self) -> bool:
        """Whether the status is ``ok``."""
        return self.status is Status.OK

    def to_json(self) -> dict[str, Any]:
        """``{"status", "reason", "numbers"}`` as plain values."""
        return {"status": self.status.value, "reason": self.reason, "numbers": dict(self.numbers)}


def worst(verdicts: Iterable[Verdict | Status]) -> Verdict:
    """The most severe of several verdicts (``ok`` for none); reasons of equal severity are joined."""
    items = [v if isinstance(v, Verdict) else Verdict(v) for v in verdicts]
    if not items:
        return Verdict(Status.OK)
    top = max(_RANK[v.status] for v in items)
    same = [v for v in items if _RANK[v.status] == top]
    reason = "; ".join(dict.fromkeys(v.reason for v in same if v.reason))
    numbers: dict[str, Any] = {}
    for v in same:
        numbers.update(v.numbers)
    return Verdict(SEVERITY[top], reason, numbers)


def severity(status: Status | str) -> int:
    """Rank of a status in :data:`SEVERITY` (0 for ``ok``)."""
    return _RANK[Status(status)]
