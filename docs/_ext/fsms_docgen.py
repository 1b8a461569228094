"""Generate the pages of the documentation that the code already states.

Three families of pages are written from the code before Sphinx reads the sources, so
they cannot drift from it:

- ``generated/cli/<command>.rst``: one page per subcommand, walked from the argparse parser
  :func:`fsms_design.cli.build_parser` (usage, description, every option with its default
  and choices);
- ``generated/config.rst``: the rig's TOML schema, walked from the dataclass fields of
  :data:`fsms_design.config.SECTIONS` and their :func:`fsms_design.checks.setting` metadata
  (unit, valid range from the check object, default, description) with the values and
  assumptions of the presets;
- ``generated/studies.rst``: the study catalogue, from ``studies/*.toml`` and the docstrings
  and parameters of the registered study kinds;
- ``generated/api/<module>.rst``: one autodoc page per module of the API reference.

The functions return the text (``cli_pages``, ``config_schema``, ``study_catalogue``) so a
test can check them without Sphinx; :func:`setup` registers :func:`write_pages` to run at
``builder-inited``.  The module imports nothing of Sphinx.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import importlib.util
import math
import re
import textwrap
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parents[1]
ROOT = DOCS.parent
GENERATED = DOCS / "generated"


# --------------------------------------------------------------------------- RST helpers
def literal(text: Any) -> str:
    """``text`` as an inline literal (backquotes cannot occur inside one, so they are dropped)."""
    s = str(text).replace("`", "'").strip()
    return f"``{s}``" if s else ""


def escape(text: Any) -> str:
    """Plain ``text`` safe as RST inline text: markup characters escaped."""
    out = str(text)
    for ch in "\\*`|_[]<>":
        out = out.replace(ch, "\\" + ch)
    return " ".join(out.split())


def heading(text: str, char: str) -> str:
    """An RST section title underlined with ``char``."""
    return f"{text}\n{char * len(text)}\n"


def list_table(header: Iterable[str], rows: Iterable[Iterable[str]], widths: Iterable[int] | None = None) -> str:
    """A ``list-table`` directive; every cell is already RST inline text."""
    head = list(header)
    lines = [".. list-table::", "   :header-rows: 1"]
    if widths is not None:
        lines.append("   :widths: " + " ".join(str(w) for w in widths))
    lines.append("")
    for row in [head, *rows]:
        cells = list(row)
        lines.append(f"   * - {cells[0] or ' '}")
        lines.extend(f"     - {c or ' '}" for c in cells[1:])
    return "\n".join(lines) + "\n"


#: A reference to the model notes in a docstring or a study description: ``docs/model.rst``,
#: optionally with ``item N`` (the numbered corrections of ``docs/model.rst``).
MODEL_REF = re.compile(r"docs/model\.rst(,? item (\d+))?")


def link_model_refs(text: str) -> str:
    """``text`` with each plain reference to ``docs/model.rst [item N]`` made a cross-reference."""

    def link(m: re.Match[str]) -> str:
        target = f"model-item-{m.group(2)}" if m.group(2) else "model"
        return f":ref:`{m.group(0)} <{target}>`"

    return MODEL_REF.sub(link, text)


# --------------------------------------------------------------------------- CLI pages
def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """Subcommand name -> parser, in ``--help`` order."""
    for action in parser._actions:  # argparse has no public accessor for its subparsers
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _help_of(parser: argparse.ArgumentParser, name: str) -> str:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                if choice.dest == name:
                    return choice.help or ""
    return ""


def _option_row(action: argparse.Action) -> list[str] | None:
    if isinstance(action, argparse._HelpAction) or action.help == argparse.SUPPRESS:
        return None
    if action.option_strings:
        flags = ", ".join(action.option_strings)
        if action.nargs != 0:
            metavar = action.metavar or (action.dest.upper() if action.choices is None else None)
            if metavar is None:
                metavar = "{" + ",".join(str(c) for c in action.choices) + "}"
            flags += f" {metavar}"
    else:
        flags = str(action.metavar or action.dest)
    text = escape(action.help or "")
    parts = [text + "." if text and not text.endswith((".", "!", "?", ")")) else text]
    if action.choices is not None:
        parts.append("Choices: " + ", ".join(literal(c) for c in action.choices) + ".")
    if action.required:
        parts.append("Required.")
    elif action.option_strings and action.nargs != 0 and action.default not in (None, argparse.SUPPRESS):
        parts.append(f"Default: {literal(action.default)}.")
    return [literal(flags), " ".join(p for p in parts if p)]


def cli_page(prog: str, name: str, sub: argparse.ArgumentParser, summary: str) -> str:
    """The RST page of one subcommand: usage, description and the table of its arguments."""
    usage = sub.format_usage().removeprefix("usage: ").strip()
    out = [f".. _cli-{name}:\n", heading(f"{prog} {name}", "="), escape(summary[:1].upper() + summary[1:]) + ".\n"
           if summary else ""]
    out.append(".. code-block:: text\n\n" + textwrap.indent(usage, "   ") + "\n")
    if sub.description and sub.description.strip() != summary.strip():
        out.append(escape(sub.description) + "\n")
    rows = [r for r in (_option_row(a) for a in sub._actions) if r is not None]
    if rows:
        out.append(heading("Arguments", "-"))
        out.append(list_table(["argument", "meaning"], rows, widths=[35, 65]))
    out.append("Bad input prints one line on stderr naming the option, the value and what was expected, and exits "
               "with status 2.\n")
    return "\n".join(o for o in out if o)


def cli_pages(parser: argparse.ArgumentParser | None = None) -> dict[str, str]:
    """Subcommand name -> its RST page, for every subcommand of ``parser`` (default the real one)."""
    if parser is None:
        from fsms_design.cli import build_parser

        parser = build_parser()
    return {name: cli_page(parser.prog, name, sub, _help_of(parser, name))
            for name, sub in _subparsers(parser).items()}


def cli_index(names: Iterable[str]) -> str:
    """The toctree of the command pages, included by ``docs/cli.rst`` (so paths are relative to ``docs/``)."""
    entries = "\n".join(f"   generated/cli/{n}" for n in names)
    return f".. toctree::\n   :maxdepth: 1\n\n{entries}\n"


# --------------------------------------------------------------------------- config schema
def _default_text(f: dataclasses.Field[Any]) -> str:
    if f.default is not dataclasses.MISSING:
        return "absent" if f.default is None else literal(_value(f.default))
    if f.default_factory is not dataclasses.MISSING:
        return literal(_value(f.default_factory()))
    return "–"


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:.10g}" if math.isfinite(v) else str(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, str):
        return f'"{v}"'
    return str(v)


def schema_rows(cls: type) -> list[dict[str, Any]]:
    """One row per :func:`~fsms_design.checks.setting` field of ``cls``: name, unit, check, default, doc."""
    rows = []
    for f in dataclasses.fields(cls):
        meta = f.metadata
        if "check" not in meta:
            continue
        rows.append({"name": f.name, "unit": meta["unit"], "valid": meta["check"].describe(),
                     "default": _default_text(f), "doc": meta["doc"], "optional": meta["optional"]})
    return rows


def config_schema() -> str:
    """The config-schema page: every section of :data:`fsms_design.config.SECTIONS` and every key."""
    from fsms_design import config

    presets = {}
    for name in config.PRESETS:
        rig = config.load_rig(name)
        presets[name] = ({r["key"]: r["value"] for r in rig.describe()}, dict(rig.assumptions))
    out = [
        ".. _config-schema:\n",
        heading("Configuration schema", "="),
        "A rig is a TOML file whose tables are the sections below; every key is optional where the base "
        "preset supplies it.  A file starts from the ``unitau`` preset unless it says "
        "``base = \"paper-table1\"`` at the top level, and overrides any subset of it.  Unknown sections or "
        "keys, wrong types, NaN or infinity and values outside the range listed here are errors that name "
        "the key, the value and the range (exit status 2 on the command line).  This page is generated "
        "from the field metadata of :mod:`fsms_design.config` (each field is declared with "
        ":func:`fsms_design.checks.setting`: unit, check, description), so it cannot disagree with the "
        "checks.\n",
        "Besides the per-key ranges, the whole rig must have a first locked beam mode in "
        f"[{config.FIRST_MODE.low:g}, {config.FIRST_MODE.high:g}] rad/s and a tip-mass ratio "
        f"``(m_r + m_m) / (rho L_f)`` of at most {config.MAX_TIP_MASS_RATIO:g}; a list of damping ratios "
        "must cover the model's modes.  A simulation is further bounded by its sample and substep counts "
        "(:data:`fsms_design.checks.MAX_SAMPLES`, :data:`fsms_design.checks.MAX_STEPS`).\n",
        "A key a file omits keeps its base preset's value (the *unitau* and *paper-table1* columns; a value "
        "marked † is an assumption: the paper does not give it, and the preset's ``[assumptions]`` table, "
        "listed at the end of this page, says why it was chosen).  *Code default* is the dataclass's own "
        "default, which applies only when a rig is built from plain data "
        "(:func:`fsms_design.config.build_rig`); \"–\" marks a key only a preset or the data can supply.\n",
        ".. code-block:: toml\n\n   base = \"unitau\"\n   [link]\n   mass = 0.6          # kg\n   [beam]\n"
        "   damping_ratio = [0.006, 0.004, 0.004]\n",
    ]
    for sec, cls in config.SECTIONS.items():
        doc = (cls.__doc__ or "").strip().splitlines()[0]
        out.append(f".. _config-{sec}:\n")
        out.append(heading(f"[{sec}]", "-"))
        out.append(escape(doc) + "\n")
        rows = []
        for r in schema_rows(cls):
            key = f"{sec}.{r['name']}"
            cells = [literal(r["name"]), escape(r["unit"]) if r["unit"] not in ("", "1") else "–",
                     escape(r["valid"]), r["default"]]
            for name in config.PRESETS:
                values, assumed = presets[name]
                v = values.get(key)
                cell = "absent" if v is None else literal(_value(v))
                cells.append(cell + (" †" if key in assumed else ""))
            cells.append(escape(r["doc"]))
            rows.append(cells)
        out.append(list_table(["key", "unit", "valid values", "code default", *config.PRESETS, "description"], rows,
                              widths=[14, 8, 22, 10, 10, 10, 26]))
    out.append(heading("Assumptions of the presets", "-"))
    out.append("Every value the paper does not give, and the reason it was chosen, as listed in the preset "
               "files (``fsms_design/presets/``) and in every report.\n")
    for name in config.PRESETS:
        out.append(heading(name, "~"))
        assumed = presets[name][1]
        out.append(list_table(["key", "reason"], [[literal(k), escape(v)] for k, v in sorted(assumed.items())],
                              widths=[30, 70]))
    return "\n".join(out)


def schema_keys() -> list[str]:
    """Every ``section.key`` of the rig schema (what :func:`config_schema` must list)."""
    from fsms_design import config

    return [f"{sec}.{f.name}" for sec, cls in config.SECTIONS.items() for f in dataclasses.fields(cls)
            if "check" in f.metadata]


# --------------------------------------------------------------------------- study catalogue
def _kind_doc(kind: Any) -> str:
    import inspect

    module = inspect.getmodule(kind.plan)
    text = inspect.cleandoc(module.__doc__ or "") if module is not None else ""
    first, _, rest = text.partition("\n")
    return rest.strip() or first


def study_catalogue(studies_dir: str | Path | None = None) -> str:
    """The study-catalogue page: every ``studies/*.toml`` with its kind's docstring and parameters."""
    from fsms_design.checks import read_toml
    from fsms_design.studies.core import kind_of

    folder = Path(studies_dir) if studies_dir is not None else ROOT / "studies"
    files = sorted(folder.glob("*.toml"))
    out = [
        ".. _studies:\n",
        heading("Study catalogue", "="),
        "A study is a TOML file in ``studies/`` naming a *kind* (a registered function in "
        ":mod:`fsms_design.studies.kinds`) and its parameters; ``fsms-design study NAME`` runs its cases in "
        "parallel (cached) and writes ``reports/NAME/index.html`` and ``report.pdf``, ``--quick`` applies the "
        "file's ``[quick]`` overrides (the reduced size ``make test`` runs), ``--list`` lists them.  This page "
        "is generated from the study files and the kinds' docstrings.\n",
    ]
    index_rows = []
    sections = []
    for path in files:
        table = read_toml(path.read_text("utf-8"), str(path), "study")
        st = dict(table.get("study", {}))
        quick = dict(table.get("quick", {}))
        name = str(st.get("name", path.stem))
        kind = kind_of(str(st["kind"]))
        index_rows.append([f":ref:`{name} <study-{name}>`", escape(st.get("title", name))])
        sec = [f".. _study-{name}:\n", heading(name, "-"), f"*{escape(st.get('title', name))}*\n"]
        sec.append(f"File ``studies/{path.name}``, kind ``{kind.name}``; run it with "
                   f"``fsms-design study {name}`` (``--quick`` for the reduced size).\n")
        if st.get("question"):
            sec.append(f"**Question.** {escape(st['question'])}\n")
        if st.get("description"):
            sec.append(link_model_refs(escape(st["description"])) + "\n")
        sec.append(heading("What the kind computes", "~"))
        sec.append(link_model_refs(_kind_doc(kind)) + "\n")
        generic = {"name", "title", "kind", "description", "question", "figures", "tables"}
        rows = []
        for key in ["rigs", "seed", *kind.params]:
            default = {"rigs": ["unitau"], "seed": 0}.get(key, kind.params.get(key))
            value = st.get(key, default)
            rows.append([literal(key), literal(_value(value)), literal(_value(default)),
                         literal(_value(quick[key])) if key in quick else "–"])
        sec.append(heading("Parameters", "~"))
        sec.append(list_table(["key", "this study", "kind default", "--quick"], rows, widths=[25, 30, 30, 15]))
        figures = st.get("figures") or list(kind.figures)
        tables = st.get("tables") or list(kind.tables)
        sec.append(f"Figures: {', '.join(literal(f) for f in figures)}.  "
                   f"Tables: {', '.join(literal(t) for t in tables)}.\n")
        unknown = set(st) - generic - {"rigs", "seed"} - set(kind.params)
        if unknown:  # load_study refuses these too; the catalogue must not hide a broken file
            raise ValueError(f"{path}: keys {sorted(unknown)} are not parameters of kind {kind.name}")
        sections.append("\n".join(sec))
    out.append(list_table(["study", "title"], index_rows, widths=[30, 70]))
    out.extend(sections)
    return "\n".join(o for o in out if o)


# --------------------------------------------------------------------------- API reference
#: The modules of the API reference, in reading order (packages with their submodules).  A module
#: that does not exist in this checkout is left out (see :func:`api_modules`).
API_MODULES: tuple[str, ...] = (
    "fsms_design",
    "fsms_design.api",
    "fsms_design.config",
    "fsms_design.checks",
    "fsms_design.errors",
    "fsms_design.status",
    "fsms_design.modes",
    "fsms_design.model",
    "fsms_design.linearize",
    "fsms_design.modal",
    "fsms_design.audit",
    "fsms_design.design",
    "fsms_design.controller",
    "fsms_design.plant",
    "fsms_design.sensors",
    "fsms_design.estimator",
    "fsms_design.sim",
    "fsms_design.prediction",
    "fsms_design.gains",
    "fsms_design.decay",
    "fsms_design.analysis",
    "fsms_design.frequency",
    "fsms_design.robustness",
    "fsms_design.mpc",
    "fsms_design.studies",
    "fsms_design.plots",
    "fsms_design.numerics",
    "fsms_design.io",
)
#: Packages whose submodules get pages too.
API_PACKAGES = ("fsms_design.api", "fsms_design.config", "fsms_design.design", "fsms_design.sim", "fsms_design.mpc",
                "fsms_design.plots", "fsms_design.studies")


def api_modules() -> list[str]:
    """The modules of :data:`API_MODULES` that exist, followed by the submodules of :data:`API_PACKAGES`."""
    import pkgutil

    found = [m for m in API_MODULES if importlib.util.find_spec(m) is not None]
    subs = []
    for pkg in API_PACKAGES:
        if pkg not in found:
            continue
        path = importlib.import_module(pkg).__path__
        for info in pkgutil.walk_packages(path, prefix=pkg + "."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                subs.append(info.name)
    return found + sorted(subs)


def api_page(module: str) -> str:
    """The reference page of one module: its docstring and every public member (autodoc)."""
    return f"{heading(literal(module), '=')}\n.. automodule:: {module}\n   :members:\n"


def api_pages() -> dict[str, str]:
    """Module name -> its reference page, for every module of :func:`api_modules`."""
    return {m: api_page(m) for m in api_modules()}


def api_index(modules: Iterable[str]) -> str:
    """The toctree of the module pages, included by ``docs/api.rst``."""
    entries = "\n".join(f"   generated/api/{m}" for m in modules)
    return f".. toctree::\n   :maxdepth: 1\n\n{entries}\n"


# --------------------------------------------------------------------------- Sphinx hook
def _write(path: Path, text: str) -> None:
    """Write only when the text changed (Sphinx rebuilds what is newer)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not path.is_file() or path.read_text("utf-8") != text:
        path.write_text(text, "utf-8")


def _write_family(folder: Path, pages: Mapping[str, str]) -> list[Path]:
    """Write one page per entry into ``folder`` and remove the pages of entries that are gone."""
    written = []
    for name, text in pages.items():
        written.append(folder / f"{name}.rst")
        _write(written[-1], text)
    for stale in folder.glob("*.rst"):
        if stale.stem not in pages:
            stale.unlink()
    return written


def write_pages(out: Path = GENERATED) -> list[Path]:
    """Write every generated page under ``out``; returns the paths written or kept."""
    commands, modules = cli_pages(), api_pages()
    written = _write_family(out / "cli", commands) + _write_family(out / "api", modules)
    for rel, text in (("cli-toctree.inc", cli_index(commands)), ("api-toctree.inc", api_index(modules)),
                      ("config.rst", config_schema()), ("studies.rst", study_catalogue())):
        written.append(out / rel)
        _write(written[-1], text)
    return written


def _on_builder_inited(app: Any) -> None:
    write_pages()


def _on_docstring(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """Make the docstrings' references to the model notes links (outside literal text)."""
    for i, line in enumerate(lines):
        if "docs/model.rst" not in line or line.startswith("    "):  # indented: maybe a literal block
            continue
        following = lines[i + 1].strip() if i + 1 < len(lines) else ""
        if following and set(following) <= set("-=~^"):  # a section title: its underline fits the text
            continue
        parts = line.split("``")  # even parts are outside inline literals
        lines[i] = "``".join(link_model_refs(p) if k % 2 == 0 else p for k, p in enumerate(parts))


def setup(app: Any) -> Mapping[str, Any]:
    """Sphinx entry point: generate the pages before the sources are read."""
    app.connect("builder-inited", _on_builder_inited)
    app.connect("autodoc-process-docstring", _on_docstring)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
