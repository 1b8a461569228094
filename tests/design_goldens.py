"""Gain-regression goldens of the design methods: cases, tolerances, comparison and tables.

Used by ``tests/test_design_goldens.py`` (compare) and ``tests/make_goldens.py`` (regenerate).
One JSON file per preset in ``tests/goldens/``; each case stores ``K`` where it is unique
(``imsc``, ``place``, ``lqr``) and the sorted closed-loop eigenvalues for every method, with
the relative tolerance it is compared at; the reason for each tolerance is in
:data:`TOLERANCES` and is written into the files beside the numbers.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fsms_design.config import load_rig
from fsms_design.design import METHODS, tune
from fsms_design.design.analysis import sort_eigs
from fsms_design.io import write_text_atomic
from fsms_design.model import FsmsModel

GOLDEN_DIR = Path(__file__).parent / "goldens"
PRESETS: tuple[str, ...] = ("unitau", "paper-table1")
MODES: tuple[int, ...] = (1, 2, 3)
ZETAS: tuple[float, ...] = (0.02, 0.1, 0.3)

#: Relative tolerances per method: (K, eigenvalues), each with its reason.
TOLERANCES: dict[str, dict[str, Any]] = {
    "imsc": {
        "K_rtol": 1e-8, "eig_rtol": 1e-8,
        "note": "closed form (eigh of K_ff, M_ff; 2x2 Ackermann; one Sylvester solve in energy coordinates): "
                "round-off ~1e-13; 1e-8 leaves room for other BLAS/LAPACK builds",
    },
    "place": {
        "K_rtol": 1e-8, "eig_rtol": 1e-8,
        "note": "unique single-input gain from one linear solve whose eigenvector condition is < 20 in the "
                "energy coordinates: round-off ~1e-13; 1e-8 for other BLAS/LAPACK builds",
    },
    "lqr": {
        "K_rtol": 1e-6, "eig_rtol": 1e-6,
        "note": "Riccati solution at a weight found by Brent's method to 1e-10 in log10 w; the damping is "
                "computed to ~1e-12 and changes by > 1e-2 per decade of w, so K is fixed to ~1e-9; 1e-6 for "
                "other LAPACK builds",
    },
    "lmi": {
        "K_rtol": None, "eig_rtol": 1e-2,
        "note": "interior-point SDP solution, not unique (minimum-gain face): K is not compared; a tenfold "
                "change of the Clarabel tolerances moves the eigenvalues by up to 1e-3 (measured), so 1e-2",
    },
}


@dataclass(frozen=True)
class Case:
    """One golden case."""

    method: str
    n: int
    zeta: float

    @property
    def key(self) -> str:
        return f"{self.method} n={self.n} zeta={self.zeta:g}"


def cases() -> list[Case]:
    """Every method, n = 1..3, each target."""
    return [Case(m, n, z) for n in MODES for m in METHODS for z in ZETAS]


def compute(preset: str) -> dict[str, Any]:
    """The golden object of one preset, computed now."""
    rig = load_rig(preset)
    out_cases = []
    for n in MODES:
        model = FsmsModel(rig, n)
        for case in (c for c in cases() if c.n == n):
            res = tune(model, case.method, case.zeta)
            tol = TOLERANCES[case.method]
            eig = sort_eigs(res.eigenvalues)
            out_cases.append({
                "method": case.method, "n": n, "zeta": case.zeta,
                "K": res.K.tolist() if tol["K_rtol"] is not None else None,
                "K_rtol": tol["K_rtol"],
                "eigenvalues": [[float(z.real), float(z.imag)] for z in eig],
                "eig_rtol": tol["eig_rtol"],
                "achieved_min_damping": res.achieved_min_damping,
            })
    return {
        "preset": preset,
        "generated_by": "make goldens (python -m tests.make_goldens)",
        "comparison": "K: |new - old| <= K_rtol * max|old| per entry; eigenvalues (sorted by modulus, then "
                      "imaginary part): |new - old| <= eig_rtol * |old| per eigenvalue",
        "tolerance_notes": {m: t["note"] for m, t in TOLERANCES.items()},
        "cases": out_cases,
    }


def path(preset: str) -> Path:
    return GOLDEN_DIR / f"design_{preset}.json"


def load(preset: str) -> dict[str, Any]:
    return json.loads(path(preset).read_text("utf-8"))


def dumps_golden(obj: dict[str, Any]) -> str:
    """JSON with one key per line and each array on one line (readable ``git diff``)."""
    lines = ["{"]
    top = [k for k in obj if k != "cases"]
    for k in top:
        lines.append(f"  {json.dumps(k)}: {json.dumps(obj[k], indent=None)},")
    lines.append('  "cases": [')
    for i, case in enumerate(obj["cases"]):
        lines.append("    {")
        items = list(case.items())
        for j, (k, v) in enumerate(items):
            sep = "," if j < len(items) - 1 else ""
            lines.append(f"      {json.dumps(k)}: {json.dumps(v, indent=None)}{sep}")
        lines.append("    }" + ("," if i < len(obj["cases"]) - 1 else ""))
    lines.append("  ]")
    lines.append("}")
    return "\n".join(lines) + "\n"


def write(preset: str, obj: dict[str, Any]) -> Path:
    return write_text_atomic(path(preset), dumps_golden(obj))


@dataclass(frozen=True)
class Row:
    """One compared number that moved beyond its tolerance (or a structural change)."""

    case: str
    quantity: str
    old: str
    new: str
    rel: float
    tol: float


def _fmt(x: Any) -> str:
    if isinstance(x, list | tuple) and len(x) == 2:
        return f"{x[0]:.9g}{x[1]:+.9g}j"
    return f"{x:.9g}" if isinstance(x, float) else str(x)


def compare(old: dict[str, Any], new: dict[str, Any], everything: bool = False) -> list[Row]:
    """Rows of every compared number outside its tolerance (``everything``: all that changed at all)."""
    rows: list[Row] = []
    old_cases = {(c["method"], c["n"], c["zeta"]): c for c in old.get("cases", [])}
    new_cases = {(c["method"], c["n"], c["zeta"]): c for c in new.get("cases", [])}
    for key in sorted(set(old_cases) | set(new_cases), key=str):
        name = f"{key[0]} n={key[1]} zeta={key[2]:g}"
        if key not in new_cases or key not in old_cases:
            rows.append(Row(name, "case", "present" if key in old_cases else "absent",
                            "present" if key in new_cases else "absent", np.inf, 0.0))
            continue
        o, c = old_cases[key], new_cases[key]
        if o.get("K") is not None and c.get("K") is not None:
            ko, kn = np.asarray(o["K"]), np.asarray(c["K"])
            tol = float(o["K_rtol"])
            if ko.shape != kn.shape:
                rows.append(Row(name, "K shape", str(ko.shape), str(kn.shape), np.inf, tol))
            else:
                scale = max(float(np.max(np.abs(ko))), 1e-300)
                for i, (a, b) in enumerate(zip(ko, kn, strict=True)):
                    rel = abs(b - a) / scale
                    if rel > tol or (everything and rel > 0):
                        rows.append(Row(name, f"K[{i}]", _fmt(float(a)), _fmt(float(b)), rel, tol))
        eo, en = np.asarray(o["eigenvalues"]), np.asarray(c["eigenvalues"])
        tol = float(o["eig_rtol"])
        if eo.shape != en.shape:
            rows.append(Row(name, "eigenvalues shape", str(eo.shape), str(en.shape), np.inf, tol))
            continue
        zo = eo[:, 0] + 1j * eo[:, 1]
        zn = en[:, 0] + 1j * en[:, 1]
        for i, (a, b) in enumerate(zip(zo, zn, strict=True)):
            rel = abs(b - a) / max(abs(a), 1e-300)
            if rel > tol or (everything and rel > 0):
                rows.append(Row(name, f"eig[{i}]", _fmt([a.real, a.imag]), _fmt([b.real, b.imag]), rel, tol))
    return rows


def table(rows: list[Row], title: str) -> str:
    """A readable old-vs-new table."""
    if not rows:
        return f"{title}: no change"
    head = f"{'case':28s} {'quantity':10s} {'old':>36s} {'new':>36s} {'rel diff':>10s} {'tol':>8s}"
    lines = [title, head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r.case:28s} {r.quantity:10s} {r.old:>36s} {r.new:>36s} {r.rel:10.3g} {r.tol:8.1g}")
    return "\n".join(lines)
