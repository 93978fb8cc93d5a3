"""Errors that name the bad input: raised by the core, reported by the ``gamma-loc`` command as one
line with exit code 2 (bad usage or input) or 1 (a failure)."""

from __future__ import annotations


class CliError(Exception):
    """Bad usage or input (code 2) or a failure (code 1), reported as one line."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


class InputError(CliError):
    """A bad file, bag, scenario or argument: exit code 2, message names the input."""

    def __init__(self, path: object, reason: str) -> None:
        super().__init__(f"{path}: {reason}", code=2)
