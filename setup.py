"""Build step of the wheel: the study definitions go into the package.

The top-level ``studies/*.toml`` stay the source (``make studies`` and a checkout read them
there); a wheel carries copies in ``fsms_design/studies/definitions/``, which the study runner
reads when there is no ``./studies`` (:func:`fsms_design.studies.spec.study_dir`).  An editable
install reads them from the source tree, so nothing is copied for it.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

STUDIES = Path(__file__).resolve().parent / "studies"
PACKAGED = ("fsms_design", "studies", "definitions")


class BuildPy(build_py):
    """``build_py`` that also copies ``studies/*.toml`` into the built package."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        target = Path(self.build_lib, *PACKAGED)
        target.mkdir(parents=True, exist_ok=True)
        files = sorted(STUDIES.glob("*.toml"))
        if not files:
            raise SystemExit(f"no study definitions in {STUDIES}: the wheel must carry them")
        for path in files:
            shutil.copy2(path, target / path.name)


setup(cmdclass={"build_py": BuildPy})
