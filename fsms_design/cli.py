"""The ``fsms-design`` command line: a thin layer over the library.

Each subcommand lives in a module of :mod:`fsms_design.commands` with a
``register(subparsers)`` function that adds its parser and sets ``func``.  Bad input
gives one line on stderr (control characters escaped) and exit status 2, never a traceback; ``--json`` prints one
JSON object on stdout and nothing else.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from typing import NoReturn

from .checks import AnyCheck, check_value
from .config import Rig, check_modes, load_rig
from .errors import FsmsError, InputError, one_line

#: Subcommand modules, in the order of ``fsms-design --help``.
COMMAND_MODULES: tuple[str, ...] = (
    "fsms_design.commands.params",
    "fsms_design.commands.modal",
    "fsms_design.commands.study",
    "fsms_design.commands.tune",
    "fsms_design.commands.regress",
    "fsms_design.commands.simulate",
    "fsms_design.commands.loop",
    "fsms_design.commands.bench",
)

EXIT_USAGE = 2


class ArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose errors are one line and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{one_line(f'{self.prog}: error: {message}')}\n")


#: ``--config``'s help where the rig defaults to the ``unitau`` preset.
CONFIG_HELP = "preset name (unitau, paper-table1) or TOML file; default unitau"


def add_common(p: argparse.ArgumentParser, config_help: str = CONFIG_HELP) -> None:
    """Add the options every subcommand takes: ``--config`` (``config_help``: what it defaults to) and ``--json``."""
    p.add_argument("--config", default=None, metavar="FILE_OR_PRESET", help=config_help)
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def add_modes(p: argparse.ArgumentParser) -> None:
    """Add ``--modes`` (the number of assumed modes; default: the rig's ``[model] modes``)."""
    p.add_argument("--modes", type=int, default=None, help="number of assumed modes (1..12)")


def rig_from_args(args: argparse.Namespace) -> Rig:
    """The rig of ``--config`` with ``--modes`` applied (checked, naming the option in errors)."""
    modes = None if args.modes is None else check_modes(args.modes, "--modes", error=InputError)
    return load_rig(args.config, modes=modes)


def check_flag(args: argparse.Namespace, dest: str, check: AnyCheck, unit: str = "") -> None:
    """Check ``args.<dest>`` (unless ``None``) with the check of the quantity it sets, naming ``--<dest>``."""
    value = getattr(args, dest)
    if value is not None:
        setattr(args, dest, check_value("--" + dest.replace("_", "-"), value, check, unit, InputError))


def build_parser() -> ArgumentParser:
    """The full parser with every registered subcommand."""
    parser = ArgumentParser(prog="fsms-design",
                            description="Optimisation-based vibration-control design for FSMS rigs.")
    from . import __version__

    parser.add_argument("--version", action="version", version=f"fsms-design {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=ArgumentParser)
    sub.required = True
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except FsmsError as exc:
        print(one_line(f"fsms-design {args.command}: error: {exc}"), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("fsms-design: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # stdout closed early (e.g. `| head`): nothing more to say
        sys.stdout = None  # type: ignore[assignment]  # no flush of the dead pipe at exit
        return 0


def run() -> NoReturn:
    """Console-script entry point."""
    sys.exit(main())
