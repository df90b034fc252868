"""Worker processes: how many cores are free for them, and workers that die with the process that started them
(preprocess's readers, `stylize --pairs`'s writers). No torch here: the numpy commands count cores too."""
from __future__ import annotations

import contextlib
import os
import select
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor

from dlord.formats.atomic import remove_unfinished


def usable_cores() -> int:
    """Cores this process may run on (its CPU affinity), else the machine's count."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def load_average() -> float:
    """The 1-minute load average (0 where the platform has none: taken as idle)."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return 0.0


def free_cores(cores: int, load: float) -> int:
    """The cores that the load average leaves to this command (at least one)."""
    return max(1, min(cores, cores - int(load + 0.5)))


def die_with(pid: int) -> None:
    """Exit as soon as process `pid` is gone (a thread of each worker): by SIGTERM first, which a writer
    (`writer_start`) takes as its cue to finish or remove the file it is writing."""
    try:
        handle = os.pidfd_open(pid)  # readable once the process has exited
        select.select([handle], [], [])
    except (AttributeError, OSError):  # no pidfd (not Linux, old kernel): poll
        while True:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                break
            except PermissionError:
                pass
            time.sleep(0.5)
    os.kill(os.getpid(), signal.SIGTERM)
    time.sleep(1.0)
    remove_unfinished()  # (a writer thread still at work after the grace: a loaded machine)
    os._exit(1)


def start_helpers(context) -> None:
    """multiprocessing's helper processes started before a pool of `context` needs them, ignoring Ctrl-C from
    their first instruction (a disposition an exec keeps; a blocked mask it did not): a Ctrl-C goes to every
    process of the command, and a forkserver importing its modules printed its own traceback under the main
    process's one line. The resource tracker (it unlinks the semaphores a pool left behind) writes to the null
    device: an interrupted command leaves at once (`os._exit`), its pool's semaphores with it, and the tracker
    warned of "leaked semaphore objects". The main process ignores Ctrl-C only while the two start (ms)."""
    from multiprocessing import forkserver, resource_tracker

    handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        sys.stderr.flush()
        kept, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, 2)
            resource_tracker.ensure_running()
        finally:
            os.dup2(kept, 2)
            os.close(kept)
            os.close(null)
        if context.get_start_method() == "forkserver":
            forkserver.ensure_running()
    finally:
        signal.signal(signal.SIGINT, handler)


def worker_start(main_pid: int) -> None:
    """A worker leaves Ctrl-C to the main process, and dies with it, even when that one is killed with SIGKILL.
    (A forkserver's worker: the forkserver itself waits for every worker, which hold its pipe.)"""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=die_with, args=(main_pid,), daemon=True).start()


def writer_start(main_pid: int) -> None:
    """`worker_start` for a worker that writes files: SIGTERM (`stop` with a grace) raises SystemExit in it, so
    that the file it is writing is finished or removed (atomic_path) before it exits."""
    worker_start(main_pid)
    signal.signal(signal.SIGTERM, _exit_on_sigterm)


def _exit_on_sigterm(signum, frame):
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once: a second SIGTERM must not cut the clean-up short
    raise SystemExit(128 + signum)


def stop(pool: ProcessPoolExecutor, grace: float = 0.0) -> None:
    """Stop the workers now instead of waiting for their tasks (Ctrl-C / SIGTERM must act at once): with a grace
    (writers, `writer_start`), SIGTERM and up to `grace` seconds to clean up; then SIGKILL."""
    processes = list((getattr(pool, "_processes", None) or {}).values())  # no public way before Python 3.14
    if grace:
        for process in processes:
            with contextlib.suppress(Exception):
                process.terminate()
        deadline = time.monotonic() + grace
        for process in processes:
            with contextlib.suppress(Exception):
                process.join(timeout=max(0.0, deadline - time.monotonic()))
    for process in processes:
        with contextlib.suppress(Exception):
            process.kill()
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        with contextlib.suppress(Exception):
            process.join(timeout=1)
