"""Errors that the ``gamma-loc`` command turns into a one-line message and an exit code (defined
in :mod:`gamma_loc.errors` so that the core can raise them without importing the CLI)."""

from gamma_loc.errors import CliError, InputError

__all__ = ["CliError", "InputError"]
