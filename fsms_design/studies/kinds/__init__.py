"""Built-in study kinds: every module of this package registers its kind when imported.

Adding a kind is one module here with one function decorated with
:func:`~fsms_design.studies.core.study_kind` (plus its module-level case function) and
one ``studies/NAME.toml`` naming it; nothing else needs to change.
"""

from __future__ import annotations

import importlib
import pkgutil

for _mod in pkgutil.iter_modules(__path__):
    if not _mod.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_mod.name}")
