"""Write files so that a reader never sees half of one: temp file in the same folder, fsync, rename.

The temp file is named `.NAME.PID.RANDOM.part`, so that a later run can tell (by the process id) a leftover of a
killed run, which it removes, from the temp file of a run still going, which it leaves alone. NAME is the target's
name, its stem cut where the temp name would pass the folder's name limit (a target named near the limit is written
too). A write error (permission denied, disk full) becomes a FormatError naming the target, not the temp file.
"""
from __future__ import annotations

import contextlib
import errno
import os
import re
import signal
import sys
import tempfile
import threading
from pathlib import Path

from dlord.formats.errors import FormatError


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: alive
        return True
    return True


_SWEPT: set[tuple[int, str]] = set()  # (process, folder) already cleaned of other processes' leftovers
_WRITING: set[str] = set()  # this process's temp files being written (`remove_unfinished`)


def _umask() -> int:
    """The process's umask, read without setting it where Linux shows it (/proc/self/status): setting it to read
    it (os.umask) leaves a moment in which another writer thread's new folder would be made world-writable."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        umask = os.umask(0o077)  # (the most closed value, for that moment)
        os.umask(umask)
    return umask


_UMASK_LOCK = threading.Lock()


def remove_unfinished() -> None:
    """Remove the temp files this process is still writing: the last step of a worker about to exit at once
    (`os._exit`, which stops its writer threads mid-write): stopped while its batch waited for them
    (`models.batch`), or its parent gone and its grace over (`workers.die_with`: no parent is left to sweep the
    folder; a CI run on 2 busy cores once found such a file)."""
    for tmp in list(_WRITING):
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def remove_stale_parts(path: Path, again: bool = False) -> list[Path]:
    """Remove the temp files that killed runs left beside `path` (their process is gone); returns them. Each folder
    is swept once per process: a batch writing thousands of files there must not list it thousands of times.
    `again`: sweep it even so (this process has just killed writers of its own, `models.batch`)."""
    swept = (os.getpid(), os.path.abspath(path.parent))
    if swept in _SWEPT and not again:
        return []
    _SWEPT.add(swept)
    pattern = re.compile(r"\.(.+)\.(\d+)\.[a-z0-9_]{8}(\.[^/]*)?")
    removed = []
    with contextlib.suppress(OSError):
        for entry in os.scandir(path.parent):
            match = pattern.fullmatch(entry.name)
            if not match or (match.group(3) or "") not in (Path(match.group(1)).suffix + ".part",
                                                        Path(match.group(1)).suffix or None):
                continue  # not one of ours: `.TARGET.PID.RANDOM` + the target's suffix (+ ".part")
            if int(match.group(2)) != os.getpid() and not _alive(int(match.group(2))):
                with contextlib.suppress(OSError):
                    os.unlink(entry.path)
                    removed.append(Path(entry.path))
    return removed


def _temp_prefix(path: Path, suffix: str) -> str:
    """mkstemp's prefix `.NAME.PID.`, NAME cut to fit the folder's name limit with the rest of the temp name;
    NAME keeps the target's suffix, by which `remove_stale_parts` knows the file as ours."""
    try:
        limit = os.pathconf(path.parent, "PC_NAME_MAX")
    except (OSError, ValueError):
        limit = 255
    if len(os.fsencode(path.name)) > limit:  # (the rename would fail, after the whole write)
        raise OSError(errno.ENAMETOOLONG, os.strerror(errno.ENAMETOOLONG))
    pid = f".{os.getpid()}."
    room = limit - len(os.fsencode(f".{pid}{suffix}")) - 8  # 8: mkstemp's random part
    stem, ext = path.name[:len(path.name) - len(path.suffix)], path.suffix
    while len(os.fsencode(stem + ext)) > room and len(stem) > 1:
        stem = stem[:-1]
    if len(os.fsencode(stem + ext)) > room:  # an extension of some 100 bytes: no room for the temp name
        raise OSError(errno.ENAMETOOLONG, os.strerror(errno.ENAMETOOLONG))
    return f".{stem}{ext}{pid}"


class _Interrupts:
    """While a write is in progress: Ctrl-C / SIGTERM raise as usual, and one that a library swallowed
    (h5py and friends print "Exception ignored" for exceptions raised inside their destructors) is still seen."""

    def __init__(self):
        self.seen: int | None = None
        self.previous: dict = {}
        self.previous_hook = None

    def __enter__(self):
        if threading.current_thread() is not threading.main_thread():
            return self
        for signum in (signal.SIGINT, signal.SIGTERM):
            self.previous[signum] = signal.getsignal(signum)
            signal.signal(signum, self._raise)
        self.previous_hook = sys.unraisablehook
        sys.unraisablehook = self._unraisable
        return self

    def _raise(self, signum, frame):
        self.seen = signum
        raise KeyboardInterrupt if signum == signal.SIGINT else SystemExit(128 + signum)

    def _unraisable(self, info):
        if not isinstance(info.exc_value, (KeyboardInterrupt, SystemExit)):
            self.previous_hook(info)

    def check(self):
        """Raise the interrupt that arrived and was swallowed on the way."""
        if self.seen is not None:
            raise KeyboardInterrupt if self.seen == signal.SIGINT else SystemExit(128 + self.seen)

    def __exit__(self, *exc):
        for signum, handler in self.previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)
        if self.previous_hook is not None:
            sys.unraisablehook = self.previous_hook
        return False


def _write_error(path: Path, tmp: str, exc: OSError) -> FormatError:
    reason = exc.strerror or str(exc)
    return FormatError(path, f"cannot write the file: {reason.replace(tmp, str(path)) if tmp else reason}")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None):
    """Yield a temporary path beside `path`; on success it is fsynced and renamed over `path`.

    On any exception (SIGTERM and Ctrl-C included) the temporary file is removed and an existing `path` stays
    untouched. `suffix` defaults to the target's suffix plus ".part" (writers that look at extensions may pass
    their own). OSErrors while writing are raised as a FormatError naming `path`.
    """
    path = Path(path)
    blocking = next((p for p in path.parents if p.exists()), None)
    if blocking is not None and not blocking.is_dir():
        raise FormatError(path, f"cannot write the file: {blocking} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_parts(path)
        suffix = suffix if suffix is not None else path.suffix + ".part"
        fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(path, suffix), suffix=suffix, dir=path.parent)
    except OSError as exc:
        raise _write_error(path, "", exc) from None
    _WRITING.add(tmp)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the file the mode a plain open() would
        with _Interrupts() as interrupts:
            try:
                yield Path(tmp)
                interrupts.check()
                with open(tmp, "rb+") as f:
                    os.fsync(f.fileno())
                interrupts.check()
                os.replace(tmp, path)
            except OSError as exc:
                if exc.filename not in (None, tmp, str(path)):  # another file's error: not about this output
                    raise
                raise _write_error(path, tmp, exc) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    finally:
        _WRITING.discard(tmp)
