"""Regenerate the goldens in ``tests/goldens/`` and print what changed (``make goldens``).

Run as ``python -m tests.make_goldens`` (threads pinned by the Makefile).  For each golden
file the new values are computed, compared with the stored ones and the file is rewritten
atomically; the table lists every compared number that moved beyond its tolerance (those
the golden tests would fail on) and a count of those that moved within it.
"""

from __future__ import annotations

import sys

from tests import design_goldens


def regenerate_design() -> int:
    """Design-method goldens; returns the number of out-of-tolerance changes."""
    total = 0
    for preset in design_goldens.PRESETS:
        new = design_goldens.compute(preset)
        target = design_goldens.path(preset)
        if target.exists():
            old = design_goldens.load(preset)
            beyond = design_goldens.compare(old, new)
            within = [r for r in design_goldens.compare(old, new, everything=True) if r.rel <= r.tol]
            print(design_goldens.table(beyond, f"{target.name}: changes beyond tolerance"))
            print(f"{target.name}: {len(within)} value(s) moved within their tolerance")
            total += len(beyond)
        else:
            print(f"{target.name}: new file ({len(new['cases'])} cases)")
        design_goldens.write(preset, new)
    return total


def main() -> int:
    changed = regenerate_design()
    print(f"goldens regenerated; {changed} value(s) changed beyond tolerance")
    return 0


if __name__ == "__main__":
    sys.exit(main())
