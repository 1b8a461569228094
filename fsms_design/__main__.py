"""``python -m fsms_design`` runs the command line."""

from .cli import run

run()
