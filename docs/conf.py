"""Sphinx configuration of the fsms-design documentation (``make docs``)."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))  # fsms_docgen: the pages generated from the code
sys.path.insert(0, str(HERE.parent))  # the package of this checkout, even when not installed

import fsms_design  # noqa: E402

project = "fsms-design"
author = "fsms-design developers"
copyright = "fsms-design developers"
release = version = fsms_design.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "sphinx.ext.doctest",
    "numpydoc",
    "fsms_docgen",
]

exclude_patterns = ["_build"]
templates_path = ["_templates"]
root_doc = "index"

# numpydoc renders the docstrings' sections; fsms_docgen writes one autodoc page per module.
autodoc_default_options = {"members": True, "show-inheritance": False}
autodoc_typehints = "none"  # numpydoc's Parameters sections carry the types in words
autodoc_member_order = "bysource"
numpydoc_show_class_members = False  # autodoc lists the members; numpydoc's table would repeat them
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False

html_theme = "alabaster"
html_title = f"fsms-design {release}"
html_static_path: list[str] = []
