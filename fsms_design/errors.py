"""Exceptions that the command line turns into one clear line and exit status 2."""

from __future__ import annotations


class FsmsError(Exception):
    """Base class for user-facing errors (bad input, infeasible requests)."""


class InputError(FsmsError, ValueError):
    """A request (not a configuration key) cannot be honoured, e.g. an angle where M_rf vanishes."""


class ConfigError(InputError):
    """A configuration value (or any checked setting) is missing, malformed or out of range.

    A kind of :class:`InputError`: the one format ``<key> = <value>: expected <what>``.

    Parameters
    ----------
    key
        Dotted key, e.g. ``beam.length``.
    value
        The offending value (as read).
    expected
        What would have been valid, in words.
    """

    def __init__(self, key: str, value: object, expected: str) -> None:
        self.key = key
        self.value = value
        self.expected = expected
        super().__init__(f"{key} = {value!r}: expected {expected}")


class DesignError(FsmsError, RuntimeError):
    """A design specification is infeasible or the plant cannot be controlled as asked."""


class OutputError(FsmsError, OSError):
    """An output cannot be written: the path, and the reason in one line (no file is left half-written)."""
