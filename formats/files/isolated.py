"""Third-party parsers run in a child process, so that a crash (ezc3d segfaults on some corrupt C3D, ufbx on some
FBX access patterns) or a stall fails one file with a one-line error instead of taking the command down.

    parse_isolated(func, path, timeout, what="C3D")   # func(path) in a forked child (a spawned one without fork)

The child sends back ("ok", result), ("format", reason) or ("error", text), pickled; the parent kills it after
`timeout` seconds, or when it is interrupted itself. A child that crashes is run once more before the file is
called corrupt: a corrupt file crashes every time, and a dlord-written FBX crashed ufbx's child once in ~250 reads.
"""
from __future__ import annotations

import faulthandler
import os
import pickle
import select
import signal
import time
from pathlib import Path

from dlord.formats.errors import FormatError


class _Crashed(FormatError):
    """The parser's child process died of a signal (or without an answer)."""


# ------------------------------------------------------------------------------------------------ the isolation
def _child_payload(func, path: Path) -> bytes:
    """The child's answer, pickled: ("ok", result), ("format", reason) or ("error", text)."""
    try:
        return pickle.dumps(("ok", func(path)), protocol=pickle.HIGHEST_PROTOCOL)
    except FormatError as exc:
        return pickle.dumps(("format", exc.reason))
    except BaseException as exc:  # noqa: BLE001 - every failure goes back as text
        return pickle.dumps(("error", f"{type(exc).__name__}: {exc}"))


def _run_forked(func, path: Path, timeout: float, what: str = "C3D") -> bytes:
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: never return into the caller's stack, never run its atexit handlers
        try:
            os.close(read_fd)
            faulthandler.disable()  # a crash is reported by the parent in one line, not as a C-level traceback
            with os.fdopen(write_fd, "wb") as pipe:
                pipe.write(_child_payload(func, path))
        finally:
            os._exit(0)
    os.close(write_fd)
    chunks, deadline = [], time.monotonic() + timeout
    try:
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([read_fd], [], [], remaining)[0]:
                raise FormatError(path, f"{what} parser timed out after {timeout:g} s")
            chunk = os.read(read_fd, 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
    except BaseException:  # timeout, or the caller interrupted: leave no child behind
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)
        raise
    finally:
        os.close(read_fd)
    _, status = os.waitpid(pid, 0)
    if os.WIFSIGNALED(status):
        description = _exit_description(-os.WTERMSIG(status))
        raise _Crashed(path, f"{what} parser crashed ({description}): the file is corrupt")
    return b"".join(chunks)


def _spawned_child(func, path, connection) -> None:
    connection.send_bytes(_child_payload(func, path))
    connection.close()


def _run_spawned(func, path: Path, timeout: float, what: str = "C3D") -> bytes:
    """For platforms without fork (Windows): a fresh interpreter per file, slower but just as safe."""
    import multiprocessing

    context = multiprocessing.get_context("spawn")
    receiver, sender = context.Pipe(duplex=False)
    child = context.Process(target=_spawned_child, args=(func, path, sender), daemon=True)
    child.start()
    sender.close()
    data, closed = None, False
    if receiver.poll(timeout):
        try:
            data = receiver.recv_bytes()
        except EOFError:  # the child died before sending anything
            closed = True
    if data is None and not closed:
        child.kill()
        child.join()
        raise FormatError(path, f"{what} parser timed out after {timeout:g} s")
    child.join(5)
    if data is None:
        raise _Crashed(path, f"{what} parser crashed ({_exit_description(child.exitcode)}): the file is corrupt")
    return data


def _exit_description(exitcode: int | None) -> str:
    if exitcode is not None and exitcode < 0:
        number = -exitcode
        name = signal.Signals(number).name if number in signal.Signals._value2member_map_ else "?"
        return f"signal {number}, {name}"
    return f"exit code {exitcode}"


def parse_isolated(func, path: Path, timeout: float, what: str = "C3D"):
    """func(path) run in a child process (see the module docstring); `what` names the format in messages."""
    run = _run_forked if hasattr(os, "fork") else _run_spawned
    try:
        data = run(func, path, timeout, what)
    except _Crashed:  # (once more: see the module docstring)
        data = run(func, path, timeout, what)
    if not data:
        raise FormatError(path, f"{what} parser exited without a result")
    kind, value = pickle.loads(data)
    if kind == "ok":
        return value
    if kind == "format":
        raise FormatError(path, value)
    raise FormatError(path, f"not a valid {what} file ({value})")
