"""Errors that name the file and what is wrong with it."""
from __future__ import annotations

import os
import warnings
from collections import Counter


def printable(text: str) -> str:
    """`text` with control characters (a NUL of a binary file a reason quotes) written as escapes: a reason is
    printed on a terminal and stored as an HDF5 string, which holds no NUL."""
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


class FormatError(Exception):
    """A file could not be read or written; str() is one line: 'PATH: reason'."""

    def __init__(self, path: str | os.PathLike | None, reason: str):
        self.path = str(path) if path is not None else None
        self.reason = printable(" ".join(str(reason).split()))  # always one line
        super().__init__(f"{self.path}: {self.reason}" if self.path else self.reason)

    def __reduce__(self):  # pickled by its two fields (a worker process's error reaches the main process)
        return type(self), (self.path, self.reason)


class JointMismatch(FormatError):
    """A file lacks a joint asked for by name (the joint subset, the hips, the root): a clip of another rig, which
    preprocess --body auto reads onto the canonical body with the others rather than skip."""


def unreadable(exc: OSError | UnicodeDecodeError) -> str:
    """Why a text file (a pairs file, a joint map) could not be read, in words: 'no such file or directory', 'is a
    folder', 'not UTF-8 text (byte 0xb7 at offset 13)', not the exception's repr."""
    if isinstance(exc, IsADirectoryError):
        return "is a folder"
    if isinstance(exc, UnicodeDecodeError):
        return f"not UTF-8 text (byte 0x{exc.object[exc.start]:02x} at offset {exc.start})"
    return (exc.strerror or str(exc)).lower()


def refuse_unless_regular(path: str | os.PathLike, give: str) -> None:
    """Refuse an input that is there but is no file nor folder: a named pipe kept its reader waiting for ever while
    nothing wrote to it, a device (/dev/zero) never ends. `give`: what to give instead ('a model file')."""
    if os.path.exists(path) and not os.path.isfile(path) and not os.path.isdir(path):
        raise FormatError(path, f"not a regular file (a pipe or a device); give {give}")


class FormatWarning(UserWarning):
    """Something odd in a file that is still read (the CLI prints it as one line 'dlord: warning: PATH: ...')."""


def duplicate_names(names) -> list[str]:
    """The names that occur more than once, in order of first occurrence."""
    counts = Counter(names)
    return [name for name in dict.fromkeys(names) if counts[name] > 1]


def warn_duplicate_names(path, names, what: str = "joint") -> None:
    """Warn once per file when `names` repeat: steps that pick joints by name cannot tell them apart."""
    repeated = duplicate_names(names)
    if repeated:
        warnings.warn(FormatWarning(f"{path}: {what} names occur twice or more: {', '.join(repeated[:5])}"
                                    f"{' ...' if len(repeated) > 5 else ''} (steps that pick {what}s by name "
                                    "use the first)"), stacklevel=2)


def _few(names: list[str]) -> str:
    return ", ".join(names[:5]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")


def joint_mismatch(expected: list[str], found: list[str], expected_name: str = "the model",
                   found_name: str = "the cache") -> str | None:
    """Which joint names differ between two lists (for a one-line error), or None when the lists are equal."""
    expected, found = list(expected), list(found)
    if expected == found:
        return None
    missing = [n for n in expected if n not in found]
    extra = [n for n in found if n not in expected]
    if missing or extra:
        why = "; ".join(part for part in (missing and f"missing from {found_name}: {_few(missing)}",
                                          extra and f"only in {found_name}: {_few(extra)}") if part)
    elif len(expected) == len(found):
        k = next(i for i, (a, b) in enumerate(zip(expected, found)) if a != b)
        why = f"the same names in another order (joint {k} is {expected[k]} in {expected_name}, {found[k]} in {found_name})"
    else:
        why = f"a name repeats ({_few(duplicate_names(expected) or duplicate_names(found))})"
    return f"{expected_name}'s joints ({len(expected)}) do not match {found_name}'s ({len(found)}): {why}"
