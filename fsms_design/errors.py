"""Exceptions that the command line turns into one clear line and exit status 2.

Every bad value is reported in one format, ``<key> = <value>: expected <what>``: a
:class:`ConfigError` for a key of a rig or study file (or a description built like one), an
:class:`InputError` for an argument of a function or a command-line flag.  Both escape
control characters in the key and the value (:func:`one_line`), so a message is always one
printable line.
"""

from __future__ import annotations

_NO_VALUE = object()


def one_line(text: object) -> str:
    """``str(text)`` with every non-printable character escaped as ``repr`` would (``\\n``, ``\\x1b``).

    Error lines pass through it before they are printed, so a key or a file name read from a
    user's file can neither break the one-line format nor send terminal control sequences.
    """
    s = str(text)
    if s.isprintable():
        return s
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in s)


#: Longest shown value of an error line [characters]; a longer one (a whole table read from a file) is cut.
MAX_VALUE_CHARS = 120


def keyed_message(key: str, value: object, expected: str) -> str:
    """The one error format: ``<key> = <value!r>: expected <expected>``, on one printable line.

    A numpy scalar is shown as the Python number it holds (``1.5``, not ``np.float64(1.5)``);
    a value longer than :data:`MAX_VALUE_CHARS` is cut there and ends in ``…`` with its length.
    """
    if getattr(value, "shape", None) == () and hasattr(value, "item"):
        value = value.item()
    shown = repr(value)
    if len(shown) > MAX_VALUE_CHARS:
        shown = f"{shown[:MAX_VALUE_CHARS]}… ({len(shown)} characters)"
    return one_line(f"{key} = {shown}: expected {expected}")


class FsmsError(Exception):
    """Base class for user-facing errors (bad input, infeasible requests)."""


class InputError(FsmsError, ValueError):
    """A request cannot be honoured: a bad argument or flag, or e.g. an angle where M_rf vanishes.

    ``InputError(message)``, or ``InputError(key, value, expected)`` for a bad argument or
    flag, formatted like :class:`ConfigError` (``key``, ``value`` and ``expected`` are then set).
    """

    def __init__(self, message: str, value: object = _NO_VALUE, expected: str | None = None) -> None:
        if value is _NO_VALUE:
            super().__init__(one_line(message))
            return
        self.key = message
        self.value = value
        self.expected = expected
        super().__init__(keyed_message(message, value, str(expected)))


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
        super().__init__(key, value, expected)


class DesignError(FsmsError, RuntimeError):
    """A design specification is infeasible or the plant cannot be controlled as asked."""


class OutputError(FsmsError, OSError):
    """An output cannot be written: the path, and the reason in one line (no file is left half-written)."""
