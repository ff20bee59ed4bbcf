"""Errors that say what was wrong, what was expected and what is available."""

from __future__ import annotations

import difflib
import re
from typing import Iterable

__all__ = ["TexmorphError", "UnknownIdError", "InvalidIdError", "WorkerError", "check_id", "ID_PATTERN"]

ID_PATTERN = re.compile(r"^[a-z0-9][a-z0-9_-]*\Z")  # \Z, not $: "x\n" is not an id


class TexmorphError(Exception):
    """Base class of every error texmorph raises on bad user input."""


class UnknownIdError(TexmorphError, KeyError):
    """An id that is not registered; the message names close matches and all available ids."""

    def __init__(self, kind: str, name: str, available: Iterable[str]):
        self.kind, self.name, self.available = kind, name, sorted(available)
        close = difflib.get_close_matches(name, self.available, n=3, cutoff=0.5)
        msg = f"Unknown {kind} {name!r}."
        if close:
            msg += " Did you mean: " + ", ".join(close) + "?"
        msg += " Available: " + (", ".join(self.available) if self.available else "(none)")
        super().__init__(msg)

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]


class InvalidIdError(TexmorphError, ValueError):
    """An id that would not be a safe path component."""


class WorkerError(RuntimeError):
    """A worker process of texmorph died or failed for a reason that is not the user's input
    (a crash, a broken protocol, no worker left). Deliberately not a :class:`TexmorphError`:
    the command line reports it as an internal error (exit 3, the traceback in a crash log),
    never as bad input (exit 2)."""


def check_id(kind: str, value: object) -> str:
    """Return ``value`` if it is a valid id (``[a-z0-9][a-z0-9_-]*``), else raise InvalidIdError.

    >>> check_id("pair", "plate-bowl_01")
    'plate-bowl_01'
    """
    if not isinstance(value, str) or not ID_PATTERN.match(value):
        raise InvalidIdError(
            f"Invalid {kind} id {value!r}: ids must match [a-z0-9][a-z0-9_-]* "
            "(lower-case letters, digits, '_' and '-', starting with a letter or digit)."
        )
    return value
