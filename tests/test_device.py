"""models/device.py: the device resolver and the thread rule every command uses."""
from __future__ import annotations

import pytest
import torch
from click.testing import CliRunner

from dlord.cli.main import cli
from dlord.formats.errors import FormatError
from dlord.models import device
from dlord.models.device import auto_threads, resolve_device, set_threads


def test_auto_threads_rule():
    assert auto_threads(1, 0.0) == 1 and auto_threads(2, 0.0) == 1           # <= 2 cores: one thread, even idle
    assert auto_threads(16, 0.2) == 16                                         # idle many-core machine: all of them
    assert auto_threads(16, 5.6) == 10                                         # what the load leaves free
    assert auto_threads(16, 15.0) == 1 and auto_threads(16, 40.0) == 1        # fully taken: one
    assert auto_threads(16, 0.0, processes=4) == 4                             # torchrun ranks share the cores
    assert auto_threads(4, 0.0, processes=8) == 1


def test_set_threads_auto_uses_cores_and_load(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    monkeypatch.setattr(device, "usable_cores", lambda: 8)
    monkeypatch.setattr(device.os, "getloadavg", lambda: (5.2, 1.0, 1.0))
    assert set_threads("auto") == 3 == torch.get_num_threads()
    monkeypatch.setattr(device.os, "getloadavg", lambda: (0.1, 1.0, 1.0))
    assert set_threads("auto") == 8
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    assert set_threads("auto") == 4
    monkeypatch.setattr(device, "usable_cores", lambda: 2)
    assert set_threads("auto") == 1


def test_set_threads_respects_omp_num_threads_and_explicit_counts(monkeypatch):
    torch.set_num_threads(2)
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    monkeypatch.setattr(device, "usable_cores", lambda: 64)
    assert set_threads("auto") == 2 == torch.get_num_threads()   # torch already follows the variable: untouched
    assert set_threads("1") == 1 == torch.get_num_threads()      # an explicit count wins over it
    assert set_threads(3) == 3 == torch.get_num_threads()
    for bad in ("0", "-2", "many"):
        with pytest.raises(FormatError, match="--threads"):
            set_threads(bad)


def test_the_governor_takes_both_cores_only_while_nothing_else_ran(monkeypatch):
    """`dlord train --threads auto` on 2 cores: after each epoch, one thread if other processes used the CPU since
    the last look, both if they did not (the machine's busy CPU seconds minus this process's, over the wall time)."""
    before = torch.get_num_threads()
    samples = iter([(0.0, 100.0, 10.0),    # start: wall, machine busy CPU s, own CPU s
                    (2.0, 104.0, 12.0),    # 2 s: the machine 4 s busy, this process 2: others 1 core -> one thread
                    (4.0, 108.1, 16.0),    # others 0.05 core -> both cores
                    (4.5, 109.0, 16.5),    # half a second later: too soon to read, unchanged
                    (6.0, 112.0, 18.0),    # since 4 s: others 0.95 core -> one
                    None])                 # no /proc/stat any more: unchanged
    monkeypatch.setattr(device.ThreadGovernor, "_sample", staticmethod(lambda: next(samples)))
    try:
        torch.set_num_threads(2)
        governor = device.ThreadGovernor(2)
        assert [governor.update() for _ in range(5)] == [1, 2, 2, 1, 1]
        assert torch.get_num_threads() == 1
    finally:
        torch.set_num_threads(before)


def test_only_train_auto_on_two_cores_gets_a_governor(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("LOCAL_WORLD_SIZE", raising=False)
    monkeypatch.setattr(device, "usable_cores", lambda: 2)
    assert isinstance(device.thread_governor("auto"), device.ThreadGovernor)
    assert device.thread_governor("1") is None and device.thread_governor(2) is None  # a count asked for stays
    monkeypatch.setenv("LOCAL_WORLD_SIZE", "2")
    assert device.thread_governor("auto") is None                                    # torchrun ranks share them
    monkeypatch.delenv("LOCAL_WORLD_SIZE")
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert device.thread_governor("auto") is None
    monkeypatch.delenv("OMP_NUM_THREADS")
    for cores in (1, 8):                                                             # one core; the load rule
        monkeypatch.setattr(device, "usable_cores", lambda: cores)
        assert device.thread_governor("auto") is None
    assert device.ThreadGovernor._sample() is None or len(device.ThreadGovernor._sample()) == 3


def test_resolve_device():
    assert resolve_device("cpu") == torch.device("cpu")
    assert resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    with pytest.raises(FormatError, match="choose auto, cpu or cuda"):
        resolve_device("tpu")
    if not torch.cuda.is_available():
        with pytest.raises(FormatError, match="--device cuda: no CUDA device is available"):
            resolve_device("cuda")


@pytest.mark.parametrize("args", [["--threads", "0"], ["--threads", "x"]]
                         + ([] if torch.cuda.is_available() else [["--device", "cuda"]]))
def test_train_and_evaluate_reject_bad_compute_options_in_one_line(tmp_path, args):
    for command in (["train", str(tmp_path / "c.h5"), "-o", str(tmp_path / "run")],
                    ["evaluate", str(tmp_path / "c.h5"), "--report", str(tmp_path / "rep")]):
        result = CliRunner().invoke(cli, command + args)
        assert result.exit_code == 1, result.output
        assert result.output.startswith("dlord: error: --") and len(result.output.strip().splitlines()) == 1
        assert not (tmp_path / "run").exists() and not (tmp_path / "rep").exists()
