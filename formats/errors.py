"""Errors that name the file and what is wrong with it."""
from __future__ import annotations

import os


class FormatError(Exception):
    """A file could not be read or written; str() is one line: 'PATH: reason'."""

    def __init__(self, path: str | os.PathLike | None, reason: str):
        self.path = str(path) if path is not None else None
        self.reason = " ".join(str(reason).split())  # always one line
        super().__init__(f"{self.path}: {self.reason}" if self.path else self.reason)
