"""Project-wide error base classes."""

from __future__ import annotations


class UserError(ValueError):
    """An error caused by the user's input: the CLI prints it as one line and exits with status 2."""
