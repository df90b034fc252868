"""`stylize --pairs` in worker processes (models/batch.py): the files one process writes, in the order asked, one
bad output failing alone, workers that die with the command; and the rules that pick how many."""
from __future__ import annotations

import itertools
import json
import multiprocessing
import os
import pickle
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from dlord.formats.atomic import atomic_path, remove_stale_parts, remove_unfinished
from dlord.formats.errors import FormatError
from dlord.formats.workers import free_cores
from dlord.models.batch import SMALLEST_BATCH, _stop_writers, pair_workers
from dlord.models.engine import Engine
from dlord.models.stylizer import Stylizer
from tests.test_reliability import _as_terminal_job, _descendants, _running

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "data"
PAIRS = 40  # three batches (`write_pairs`): more than one for each of two workers


def _pairs_file(folder: Path, name: str, ext: str = "npz", bad: int | None = None, count: int = PAIRS) -> Path:
    clips = sorted(EXAMPLES.glob("*.bvh"))
    pairs = itertools.islice(itertools.cycle(itertools.permutations(clips, 2)), count)
    (folder / "not_a_folder").write_text("a file")
    lines = [f"{s},{c},{folder / ('not_a_folder' if k == bad else name) / f'p{k}.{ext}'}"
             for k, (s, c) in enumerate(pairs)]
    path = folder / f"{name}.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def _stylize(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    """The command as a user runs it: workers are forked from a process that has started no thread."""
    return subprocess.run([sys.executable, "-m", "dlord.cli.main", "stylize", *args], capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, "OMP_NUM_THREADS": "1"})


def test_two_workers_write_the_files_one_process_writes_in_the_order_asked(tmp_path):
    runs = {}
    for workers in ("1", "2"):
        result = _stylize("--pairs", str(_pairs_file(tmp_path, f"w{workers}")), "--workers", workers, "--json",
                          "--quiet")
        assert result.returncode == 0, result.stderr
        runs[workers] = json.loads(result.stdout)
    assert [Path(i["path"]).name for i in runs["2"]] == [f"p{k}.npz" for k in range(PAIRS)]
    for one, two in zip(runs["1"], runs["2"]):
        assert {k: v for k, v in one.items() if k != "path"} == {k: v for k, v in two.items() if k != "path"}
        a, b = np.load(one["path"]), np.load(two["path"])
        assert a.files == b.files and all(np.array_equal(a[k], b[k]) for k in a.files)


def test_an_unwritable_output_in_a_worker_fails_alone(tmp_path):
    result = _stylize("--pairs", str(_pairs_file(tmp_path, "out", "csv", bad=3)), "--workers", "2", "--quiet")
    assert result.returncode == 1
    assert "not_a_folder/p3.csv: cannot write the file" in result.stderr
    assert "Traceback" not in result.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(f"p{k}.csv" for k in range(PAIRS)
                                                                        if k != 3)


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc to follow the worker processes")
@pytest.mark.parametrize("signum,group,code", [(signal.SIGKILL, False, -9), (signal.SIGINT, True, 130),
                                               (signal.SIGTERM, True, 143)],
                         ids=["SIGKILL", "Ctrl-C", "SIGTERM to the job"])
def test_a_stopped_stylize_leaves_no_worker_and_no_temp_file(tmp_path, signum, group, code):
    pairs = _pairs_file(tmp_path, "out", "bvh", count=10 * PAIRS)  # long enough to be stopped while writing
    child = subprocess.Popen([sys.executable, "-m", "dlord.cli.main", "stylize", "--pairs", str(pairs), "--workers",
                              "2", "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             start_new_session=True, preexec_fn=_as_terminal_job)
    deadline = time.monotonic() + 120
    while len(list((tmp_path / "out").glob("*.bvh"))) < 20 and time.monotonic() < deadline:
        time.sleep(0.02)
    workers = _descendants(child.pid)
    assert child.poll() is None and len(workers) >= 2, child.stderr.read()
    (os.killpg if group else os.kill)(child.pid, signum)
    assert child.wait(10) == code
    sent = time.monotonic()
    while time.monotonic() - sent < 5 and any(_running(p) for p in workers):
        time.sleep(0.05)
    assert not [p for p in workers if _running(p)], "worker processes outlived stylize"
    assert b"Traceback" not in child.stderr.read()
    assert not list((tmp_path / "out").glob(".*")), "a temp file was left"


def test_a_worker_exiting_at_once_removes_the_files_it_was_writing(tmp_path):
    """A worker whose parent was killed exits a grace after its SIGTERM even if a writer thread is still at work
    (a loaded machine): it first removes the temp files it was writing, which no sweep of its parent would now."""
    with pytest.raises(FormatError, match="x.bvh"):  # (the interrupted write itself then fails, naming its file)
        with atomic_path(tmp_path / "x.bvh") as tmp:
            tmp.write_text("half a file")
            remove_unfinished()
            assert not tmp.exists()
    assert list(tmp_path.iterdir()) == []
    with atomic_path(tmp_path / "y.bvh") as tmp:  # a finished write is no longer this process's to remove
        tmp.write_text("whole")
    remove_unfinished()
    assert (tmp_path / "y.bvh").read_text() == "whole"


def test_a_write_error_reaches_the_main_process_whole():
    error = pickle.loads(pickle.dumps(FormatError("out/x.bvh", "cannot write the file: No space left")))
    assert (error.path, error.reason, str(error)) == ("out/x.bvh", "cannot write the file: No space left",
                                                      "out/x.bvh: cannot write the file: No space left")


def test_how_many_workers():
    assert [free_cores(2, load) for load in (0.0, 0.4, 1.0, 1.6, 6.0)] == [2, 2, 1, 1, 1]
    assert free_cores(16, 3.2) == 13
    numpy_stylizer = Stylizer(Engine.load(None, runtime="numpy"))
    assert pair_workers("3", numpy_stylizer, 100) == 3
    assert pair_workers("auto", numpy_stylizer, SMALLEST_BATCH) == 1  # one batch: nothing to share out
    assert 1 <= pair_workers("auto", numpy_stylizer, 100) <= os.cpu_count()
    torch_stylizer = Stylizer(Engine.load(None, runtime="torch"))
    assert pair_workers("auto", torch_stylizer, 100) == 1


def test_workers_refused_below_one():
    result = _stylize("--pairs", "-", "--workers", "0", timeout=60)
    assert result.returncode == 2 and "expected 'auto' or a whole number >= 1" in result.stderr


def test_stopped_writers_leave_no_temp_file_even_when_killed(tmp_path):
    """A worker killed while writing (its grace over: a slow disk's fsync under load) leaves its temp file; the
    command removes it from the outputs' folder after stopping the workers, even a folder already swept, and
    leaves the temp file of a process still running alone."""
    gone = subprocess.Popen(["true"])
    gone.wait()
    out = tmp_path / "out"
    out.mkdir()
    remove_stale_parts(out / "p0.bvh")  # swept once already by this process
    dead = out / f".p1.bvh.{gone.pid}.abcd1234.bvh.part"
    alive = out / f".p2.bvh.{os.getpid()}.abcd1234.bvh.part"
    for part in (dead, alive):
        part.write_text("HIERARCHY")
    pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"))
    pool.submit(int).result()
    _stop_writers(pool, 0.0, [out / "p1.bvh", out / "p2.bvh"])
    assert not dead.exists() and alive.exists()
