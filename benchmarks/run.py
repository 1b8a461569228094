"""Run the benchmarks from a source checkout: ``python benchmarks/run.py [--quick] [--json] [--only ...]``.

The benchmark code lives in :mod:`fsms_design.bench` (so that ``fsms-design bench`` works
from an installed package); this script is the same command line.
"""

from __future__ import annotations

import os
import sys

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

from fsms_design.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
