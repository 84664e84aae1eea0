"""The errors a person can cause: typed, each carrying the one line `leaps-mj` prints for it."""

from __future__ import annotations


class UserError(Exception):
    """Bad input (program text, a value, a path, a checkpoint, a dataset).

    The message names what was wrong and where (``FILE:LINE:COL``, the option, the field); the
    command line prints it as one line and exits with status 2. Anything that is not a
    ``UserError`` is a bug and keeps its traceback.
    """


class CheckpointError(UserError, ValueError):
    """A file that is not a usable checkpoint: not one at all, truncated, a missing key, or made
    for another vocabulary or config (the message names the field)."""


class DatasetError(UserError, ValueError):
    """A dataset directory or split that cannot be read (the message names FILE:LINE:COL)."""


def clip_text(text: str, limit: int = 40) -> str:
    """``text`` cut to ``limit`` characters for an error message (a 1 MB word is not echoed)."""
    return text if len(text) <= limit else text[: limit - 3] + "..."
