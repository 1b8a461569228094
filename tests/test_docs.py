"""The generated documentation pages and the docstring examples, without building the site.

``make docs`` builds the Sphinx site (slow, and it needs the ``docs`` extra); these tests call
the generator of ``docs/_ext/fsms_docgen.py`` directly, so a config key, a command option or
a study that the pages leave out fails ``make test``.  The ``Examples`` sections of the main
entry modules run here as doctests.
"""

from __future__ import annotations

import argparse
import dataclasses
import doctest
import importlib
import importlib.util
import inspect
import re
from pathlib import Path
from types import ModuleType

import pytest

from fsms_design import config
from fsms_design.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def docgen() -> ModuleType:
    """The generator module (not a package module: it lives with the docs)."""
    spec = importlib.util.spec_from_file_location("fsms_docgen", ROOT / "docs" / "_ext" / "fsms_docgen.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def section_text(page: str, section: str) -> str:
    """The part of the schema page under the ``[section]`` title, up to the next section label."""
    start = page.index(f".. _config-{section}:")
    end = page.find(".. _config-", start + 1)
    return page[start:end if end >= 0 else len(page)]


def test_config_schema_lists_every_field_with_unit_and_range(docgen: ModuleType) -> None:
    page = docgen.config_schema()
    keys = docgen.schema_keys()
    # Every field of every section, counted independently of the generator.
    expected = [f"{sec}.{f.name}" for sec, cls in config.SECTIONS.items() for f in dataclasses.fields(cls)]
    assert sorted(keys) == sorted(expected)
    assert len(expected) > 80  # the rig has ~90 keys: a schema walk that found none would pass vacuously
    for sec, cls in config.SECTIONS.items():
        text = section_text(page, sec)
        for f in dataclasses.fields(cls):
            assert f"* - ``{f.name}``" in text, f"{sec}.{f.name} missing from the schema page"
            assert docgen.escape(f.metadata["check"].describe()) in text, f"{sec}.{f.name}: range missing"


def test_config_schema_shows_preset_values_and_assumptions(docgen: ModuleType) -> None:
    page = docgen.config_schema()
    rig = config.load_rig("paper-table1")
    assert "``2.97e-09``" in section_text(page, "beam")  # Table 1's literal I (docs/model.rst item 2)
    for key, reason in rig.assumptions.items():
        assert f"``{key}``" in page and docgen.escape(reason) in page


def test_one_cli_page_per_command_with_every_option(docgen: ModuleType) -> None:
    parser = build_parser()
    pages = docgen.cli_pages(parser)
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert list(pages) == list(subs.choices) and len(pages) >= 7
    for name, sub in subs.choices.items():
        page = pages[name]
        assert f"fsms-design {name}\n" in page
        for action in sub._actions:
            if action.option_strings and not isinstance(action, argparse._HelpAction):
                assert f"``{', '.join(action.option_strings)}" in page, f"{name}: {action.option_strings} missing"
    assert "``--method {imsc,place,lqr,lmi,optimize}``" in pages["tune"]


def test_study_catalogue_lists_every_study_file(docgen: ModuleType) -> None:
    page = docgen.study_catalogue(ROOT / "studies")
    files = sorted((ROOT / "studies").glob("*.toml"))
    assert len(files) >= 8
    for path in files:
        assert f".. _study-{path.stem}:" in page
        assert f"``studies/{path.name}``" in page


def test_model_references_become_links(docgen: ModuleType) -> None:
    text = docgen.link_model_refs("drifts (docs/model.rst item 4); see docs/model.rst")
    assert text == ("drifts (:ref:`docs/model.rst item 4 <model-item-4>`); see :ref:`docs/model.rst <model>`")
    labels = set(re.findall(r"^\.\. _(model-item-\d+):", (ROOT / "docs" / "model.rst").read_text("utf-8"), re.M))
    cited = set()
    for path in [*(ROOT / "fsms_design").rglob("*.py"), *(ROOT / "studies").glob("*.toml")]:
        cited |= {f"model-item-{n}" for n in re.findall(r"docs/model\.rst,? item (\d+)", path.read_text("utf-8"))}
    assert cited and cited <= labels, f"items cited but not in docs/model.rst: {sorted(cited - labels)}"


#: Modules whose docstring Examples are run (the main entry points).
DOCTEST_MODULES = (
    "fsms_design.config.schema",
    "fsms_design.config.loading",
    "fsms_design.model",
    "fsms_design.linearize",
    "fsms_design.modal",
    "fsms_design.design.core",
    "fsms_design.prediction",
    "fsms_design.decay",
    "fsms_design.analysis",
    "fsms_design.frequency",
    "fsms_design.sim.spec",
)


@pytest.mark.parametrize("name", DOCTEST_MODULES)
def test_docstring_examples_run(name: str) -> None:
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.attempted > 0, f"{name} has no docstring example"
    assert result.failed == 0


#: The main entry modules: every public function and method documents its parameters and result.
NUMPYDOC_MODULES = (
    "fsms_design.api.models",
    "fsms_design.api.simulation",
    "fsms_design.api.studies",
    "fsms_design.gains",
    "fsms_design.config.schema",
    "fsms_design.config.loading",
    "fsms_design.model",
    "fsms_design.design.core",
    "fsms_design.prediction",
    "fsms_design.sim.run",
    "fsms_design.sim.spec",
    "fsms_design.modal",
    "fsms_design.linearize",
    "fsms_design.decay",
    "fsms_design.analysis",
    "fsms_design.frequency",
)


def undocumented(module: ModuleType) -> list[str]:
    """``name: section`` for each public function or method of ``module`` whose numpydoc section is missing.

    A callable with arguments (besides ``self``/``cls``) needs a ``Parameters`` section; one
    whose return annotation is not ``None`` needs ``Returns``.
    """
    found = []
    for name, obj in vars(module).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != module.__name__:
            continue
        members = [(name, obj)] if inspect.isfunction(obj) else []
        if inspect.isclass(obj):
            members = [(f"{name}.{k}", v) for k, v in vars(obj).items()
                       if not k.startswith("_") and inspect.isfunction(v)]
        for label, fn in members:
            doc = inspect.getdoc(fn) or ""
            sig = inspect.signature(fn)
            if [p for p in sig.parameters if p not in ("self", "cls")] and "Parameters\n----------" not in doc:
                found.append(f"{label}: Parameters")
            if sig.return_annotation not in (None, "None", inspect.Signature.empty) and "Returns\n-------" not in doc:
                found.append(f"{label}: Returns")
    return found


@pytest.mark.parametrize("name", NUMPYDOC_MODULES)
def test_entry_modules_have_numpydoc_sections(name: str) -> None:
    missing = undocumented(importlib.import_module(name))
    assert not missing, f"{name}: " + ", ".join(missing)


def test_the_section_check_finds_a_missing_section() -> None:
    fake = ModuleType("fake_module")

    def documented(x: int) -> int:
        """Double.

        Parameters
        ----------
        x : int
            A number.

        Returns
        -------
        int
            ``2 x``.
        """
        return 2 * x

    def bare(x: int) -> int:
        """Double."""
        return 2 * x

    for fn in (documented, bare):
        fn.__module__ = fake.__name__
        setattr(fake, fn.__name__, fn)
    assert undocumented(fake) == ["bare: Parameters", "bare: Returns"]
