"""The one exception the CLI turns into exit code 2 with its message."""

from __future__ import annotations

__all__ = ["UsageError"]


class UsageError(Exception):
    """A command-line or configuration value that cannot be used; the message names it."""
