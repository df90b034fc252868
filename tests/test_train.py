"""`dlord train` on tiny real caches (fixture BVH): it learns, it resumes, it is deterministic, DDP keeps ranks equal."""
from __future__ import annotations

import copy
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from types import SimpleNamespace

import numpy as np
import pytest
import torch
from click.testing import CliRunner

from conftest import FIXTURES, ROOT
from dlord.cli.main import cli
from dlord.formats.datasets.cache import load_cache
from dlord.models import losses
from dlord.models.bundle import load_bundle
from dlord.models.data import metres_per_normalized_unit
from dlord.models.networks import to_channels
from dlord.models.train import fit, train, write_bundle

# Narrow widths so every run here takes seconds on 2 cores; the schedule is the quick preset's at lr 3e-3.
SMALL = {"class_dim": 16, "content_dim": 16, "au_dim": 4, "mlp_hidden": 32, "fc_mult": 4,
         "encoder_channels": (16, 16, 32, 32, 32, 32), "encoder_fc": 32}
FAST = {"lr": 3e-3, "batch_size": 1, "checkpoint_every": 1000}
# Full runs, as short as their tests allow with margin: at these epochs (Xia) the generated bones wobble 1.9 cm of
# the 3 cm allowed, and (Bandai) the content codes sit at 0.09 of the 0.2 distance ratio allowed.
XIA_EPOCHS = {"1": 300, "2a": 60, "2b": 200}
BANDAI_EPOCHS = {"1": 150, "2a": 40, "2b": 10}
XIA = ("angry_18_000.bvh", "neutral_18_000.bvh")                       # 2 classes, 1 content
BANDAI = ("dataset-2_raise-up-both-hands_active_001.bvh",              # 1 class, 2 contents: cross pairs
          "dataset-2_raise-up-left-hand_active_003.bvh")


def run_cli(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def make_cache(root, names) -> str:
    (root / "bvh").mkdir(parents=True)
    for name in names:
        shutil.copy(FIXTURES / "bvh" / name, root / "bvh" / name)
    result = run_cli("preprocess", root / "bvh", "-o", root / "c.h5", "--frames", 64, "--workers", 1, "--quiet")
    assert result.exit_code == 0, result.output
    return str(root / "c.h5")


@pytest.fixture(scope="module")
def xia_cache(tmp_path_factory):
    return make_cache(tmp_path_factory.mktemp("xia"), XIA)


@pytest.fixture(scope="module")
def bandai_cache(tmp_path_factory):
    return make_cache(tmp_path_factory.mktemp("bandai"), BANDAI)


def full_run(cache_path, run_dir, epochs):
    """(cache, bundle, log, trainer) of a full run, shared by the tests that read its results."""
    cache = load_cache(cache_path)
    trainer = fit(cache, run_dir, preset="quick", epochs=epochs, model_overrides=SMALL, train_overrides=FAST,
                  device="cpu")
    bundle = write_bundle(trainer, cache, run_dir)
    log = [json.loads(line) for line in open(run_dir / "log.jsonl")]
    return cache, load_bundle(bundle), log, trainer


@pytest.fixture(scope="module")
def xia_run(xia_cache, tmp_path_factory):
    return full_run(xia_cache, tmp_path_factory.mktemp("xia_run"), XIA_EPOCHS)


@pytest.fixture(scope="module")
def bandai_run(bandai_cache, tmp_path_factory):
    return full_run(bandai_cache, tmp_path_factory.mktemp("bandai_run"), BANDAI_EPOCHS)


@pytest.fixture
def no_loss_plot(monkeypatch):
    """Skip drawing loss.png, which is most of a short fit's time (~3 s of CPU a plot, one per stage end: 95 % of a
    4/2/2-epoch fit) and not what the tests using this check; test_kill_during_stage1_then_resume checks the PNG
    its CLI processes draw."""
    import dlord.models.plotting

    monkeypatch.setattr(dlord.models.plotting, "plot_losses", lambda log, path: None)


def bone_std_cm(cache, clips) -> float:
    """RMS over bones of each bone length's temporal std, in cm."""
    x = to_channels(torch.as_tensor(np.asarray(clips, np.float32)))
    var = losses.skeleton_consistency(x, torch.as_tensor(cache.bones), metres_per_normalized_unit(cache)).item()
    return (var / len(cache.bones)) ** 0.5 * 100


def label_distance_ratio(codes, table, labels) -> float:
    """Mean distance of encoded codes to their own label's table code / mean distance to the other labels' codes."""
    d = torch.cdist(codes, table)
    own = torch.zeros_like(d, dtype=torch.bool)
    own[torch.arange(len(labels)), torch.as_tensor(labels)] = True
    return (d[own].mean() / d[~own].mean()).item()


def test_stage1_learns_real_clips(xia_run):
    cache, b, log, _ = xia_run
    stage1 = [r for r in log if r["stage"] == "1"]
    assert [r["epoch"] for r in stage1] == list(range(1, XIA_EPOCHS["1"] + 1))
    assert stage1[0]["reconstruction"] / stage1[-1]["reconstruction"] > 100        # falls by a large factor
    labels = (cache.class_labels, cache.content_labels)
    out = b.decode(b.class_table[labels[0]], b.content_table[labels[1]], b.au_table).numpy()
    first_error = stage1[0]["reconstruction"]
    final_error = float(((out - cache.positions) ** 2).reshape(len(out), -1).sum(1).mean())
    assert final_error < first_error / 100
    # bone lengths: the outputs' wobble is near the real clips' (rigid BVH, ~0) and far below the untrained model's
    real, generated = bone_std_cm(cache, cache.positions), bone_std_cm(cache, out)
    untrained = (stage1[0]["skeleton"] / len(cache.bones)) ** 0.5 * 100
    assert real < 0.1 and generated < 3.0 and generated < untrained / 5
    # AU codes stay small next to the sigma = 1 noise they are trained under
    assert b.au_table.pow(2).mean().sqrt().item() < 0.5


def test_au_l2_shrinks_codes(bandai_cache, tmp_path, no_loss_plot):
    cache = load_cache(bandai_cache)
    rms = {}
    for lam in (0.0, 1.0):
        trainer = fit(cache, tmp_path / str(lam), preset="quick", stages=["1"], epochs={"1": 80},
                      model_overrides=SMALL, train_overrides={**FAST, "au_l2": lam}, device="cpu")
        rms[lam] = trainer.model.tables.au_codes.detach().pow(2).mean().sqrt().item()
    assert rms[1.0] < 0.7 * rms[0.0]


def test_stage2a_encoders_find_their_labels(xia_run, bandai_run):
    cache, b, _, _ = xia_run
    c, e, a = b.encode(cache.positions)
    class_ratio = label_distance_ratio(c, b.class_table, cache.class_labels)
    au_ratio = label_distance_ratio(a, b.au_table, np.arange(len(a)))
    cache2, b2, log2, _ = bandai_run
    c2, e2, _ = b2.encode(cache2.positions)
    content_ratio = label_distance_ratio(e2, b2.content_table, cache2.content_labels)
    print(f"distance ratio own/other label: class {class_ratio:.3g} (Xia), content {content_ratio:.3g} (Bandai), "
          f"AU {au_ratio:.3g}")
    assert class_ratio < 0.2 and content_ratio < 0.2 and au_ratio < 0.2
    # Bandai has same-class / different-content pairs, so stage 2a alternated with cross-construction
    stage2a = [r for r in log2 if r["stage"] == "2a"]
    assert all("cross_construction" in r and "reconstruction" in r for r in stage2a)
    assert stage2a[-1]["cross_construction"] < stage2a[0]["cross_construction"] / 10


def test_stage2b_samples_have_the_spread_of_the_au_codes(xia_run):
    _, b, log, _ = xia_run
    samples = b.sample_au(4000, torch.Generator().manual_seed(0))
    ratio = samples.std(0) / b.au_table.std(0)
    assert ((ratio > 0.6) & (ratio < 1.5)).all(), ratio
    assert torch.allclose(samples.mean(0), b.au_table.mean(0), atol=0.5 * b.au_table.std(0).max().item())
    stage2b = [r for r in log if r["stage"] == "2b"]
    assert stage2b[-1]["loss"] < stage2b[0]["loss"]


def test_lord_baseline_mode(bandai_cache, tmp_path, no_loss_plot):
    cache = load_cache(bandai_cache)
    bundle = train(cache, tmp_path / "lord", preset="quick", mode="lord", epochs={"1": 80, "2a": 5, "2b": 5},
                   model_overrides=SMALL, train_overrides=FAST, device="cpu")
    b = load_bundle(bundle)
    assert b.mode == "lord" and b.config.au_dim == 0 and b.summary["completed"] == ["1", "2a"]
    assert b.content_table.shape == (2, 16)                       # one content code per clip, no content labels
    assert b.content_names == [os.path.splitext(os.path.basename(s))[0] for s in cache.sources]
    _, e, a = b.encode(cache.positions)
    assert a.shape == (2, 0) and e.shape == (2, 16)
    log = [json.loads(line) for line in open(tmp_path / "lord" / "log.jsonl")]
    stage1 = [r for r in log if r["stage"] == "1"]
    assert "content_l2" in stage1[0] and stage1[0]["reconstruction"] / stage1[-1]["reconstruction"] > 20


def test_same_seed_same_losses(bandai_cache, tmp_path, no_loss_plot):
    cache = load_cache(bandai_cache)
    runs = [fit(cache, tmp_path / name, preset="quick", epochs={"1": 4, "2a": 2, "2b": 2}, model_overrides=SMALL,
                train_overrides=FAST, device="cpu", seed=seed).state.log for name, seed in (("a", 3), ("b", 3), ("c", 4))]
    strip = [[{k: v for k, v in r.items() if k not in ("seconds", "samples_per_s")} for r in log] for log in runs]
    assert strip[0] == strip[1] and strip[0] != strip[2]


def test_kill_during_stage1_then_resume(bandai_cache, tmp_path, no_loss_plot):
    """SIGKILL mid stage 1, then --resume: the log and losses are those of an uninterrupted run. Every run is on one
    thread (--threads 1, which the bundle records): intra-op threads that this test process started before the
    trainer's tune_cpu do not flush denormals, and would make the uninterrupted run differ in the last digits. Stage 1
    has room for the kill (killed from epoch 7 on, of 60)."""
    def command(run_dir):
        return [sys.executable, "-m", "dlord.cli.main", "train", bandai_cache, "-o", str(run_dir), "--preset",
                "quick", "--epochs", "1=60,2a=2,2b=2", "--checkpoint-every", "5", "--device", "cpu", "--threads",
                "1", "--quiet"]

    run = tmp_path / "run"
    proc = subprocess.Popen(command(run), cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline:
            lines = (run / "log.jsonl").read_text().splitlines() if (run / "log.jsonl").exists() else []
            if (run / "checkpoint.pt").exists() and len(lines) >= 7:
                break
            assert proc.poll() is None, proc.communicate()[1].decode()
            time.sleep(0.01)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL and not (run / "model.dlord").exists()
    killed_at = len((run / "log.jsonl").read_text().splitlines())
    assert 7 <= killed_at < 60
    # the same command again without --resume refuses to clobber the run
    again = run_cli(*command(run)[3:])
    assert again.exit_code == 1 and "--resume" in again.output
    resumed = subprocess.run(command(run) + ["--resume"], cwd=ROOT, capture_output=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr.decode()
    log = [json.loads(line) for line in open(run / "log.jsonl")]
    stage1 = [r for r in log if r["stage"] == "1"]
    assert [r["epoch"] for r in stage1] == list(range(1, 61))        # continues, no restart, no duplicates
    for record in log:
        assert {"stage", "epoch", "loss", "lr", "seconds"} <= set(record)
    assert (run / "loss.png").read_bytes()[:4] == b"\x89PNG" and (run / "model.dlord").exists()
    assert load_bundle(run / "model.dlord").summary["threads"] == 1    # --threads reached torch in the trainer
    # ... and it is the run an uninterrupted process makes (seeded per epoch; Adam state checkpointed)
    torch.set_num_threads(1)
    straight = fit(load_cache(bandai_cache), tmp_path / "straight", preset="quick",
                   epochs={"1": 60, "2a": 2, "2b": 2}, device="cpu").state.log
    assert [r["loss"] for r in log] == [r["loss"] for r in straight]


def test_ctrl_c_says_how_to_go_on(bandai_cache, tmp_path):
    """Ctrl-C of a training said 'dlord: interrupted' and no more: the run it leaves, checkpointed, is one to go on
    with, so it says the command that does (exit 130 as ever)."""
    run = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "dlord.cli.main", "train", bandai_cache, "-o", str(run),
                             "--preset", "quick", "--epochs", "1=400,2a=2,2b=2", "--checkpoint-every", "1",
                             "--device", "cpu", "--threads", "1", "--quiet"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 120
    try:
        while time.monotonic() < deadline and not (run / "checkpoint.pt").exists():
            assert proc.poll() is None, proc.communicate()[1].decode()
            time.sleep(0.01)
        time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, err.decode()
    assert f"`dlord train {bandai_cache} -o {run} --resume` goes on from its last checkpoint" in err.decode()


def _ddp_worker(rank, world, port, cache_path, out_dir, adversarial=0.0):
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), RANK=str(rank), WORLD_SIZE=str(world),
                      LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    import dlord.models.plotting  # rank 0's loss PNGs are seconds of this test and not what it checks (no_loss_plot)

    dlord.models.plotting.plot_losses = lambda log, path: None
    trainer = fit(load_cache(cache_path), os.path.join(out_dir, "run"), preset="quick",
                  epochs={"1": 4, "2a": 2, "2b": 2}, model_overrides=SMALL,
                  train_overrides={"batch_size": 2, "adversarial": adversarial},
                  device="cpu", seed=rank)  # different seeds: DDP's initial broadcast must make them agree
    state = trainer.model.state_dict()
    if trainer.critic is not None:
        state.update({f"critic.{k}": v for k, v in trainer.critic.net.state_dict().items()})
    torch.save(state, os.path.join(out_dir, f"rank{rank}.pt"))
    torch.distributed.destroy_process_group()


@pytest.mark.parametrize("adversarial", [0.0, 0.1])  # the realism term's discriminator is kept in sync too
def test_ddp_two_cpu_processes_stay_in_sync(bandai_cache, two_style_cache, tmp_path, adversarial):
    import torch.distributed as dist
    import torch.multiprocessing as mp

    if not dist.is_available() or not dist.is_gloo_available():
        pytest.skip("torch.distributed with gloo is not available in this torch build")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cache = two_style_cache if adversarial else bandai_cache
    mp.spawn(_ddp_worker, args=(2, port, cache, str(tmp_path), adversarial), nprocs=2, join=True)
    states = [torch.load(tmp_path / f"rank{r}.pt", weights_only=True) for r in range(2)]
    assert states[0].keys() == states[1].keys()
    assert any(k.startswith("critic.") for k in states[0]) == bool(adversarial)
    for name in states[0]:
        assert torch.equal(states[0][name], states[1][name]), name
    log = [json.loads(line) for line in open(tmp_path / "run" / "log.jsonl")]
    assert [r["stage"] for r in log] == ["1"] * 4 + ["2a"] * 2 + ["2b"] * 2
    assert not (tmp_path / "run" / "model.dlord").exists()          # fit() alone writes no bundle


def test_torchrun_progress_is_said_once_by_rank_0(bandai_cache, tmp_path):
    """Under torchrun each rank said every stage's start (two ranks: each line twice, two rich bars on a terminal);
    rank 0 alone writes the run's files, and alone says how it goes."""
    import torch.distributed as dist

    if not dist.is_available() or not dist.is_gloo_available():
        pytest.skip("torch.distributed with gloo is not available in this torch build")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    done = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2", "--master-port",
                           str(port), "-m", "dlord.cli.main", "train", str(bandai_cache), "-o", str(tmp_path / "ddp"),
                           "--preset", "quick", "--epochs", "1", "--threads", "1"], cwd=ROOT, capture_output=True,
                          text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    said = [line for line in done.stderr.splitlines() if line.startswith("dlord: ")]
    assert said == ["dlord: stage 1: 0/1 epochs", "dlord: stage 2a: 0/1 epochs", "dlord: stage 2b: 0/1 epochs",
                    said[-1]] and said[-1].startswith(f"dlord: wrote {tmp_path / 'ddp' / 'model.dlord'} in "), said


def test_cli_errors_are_one_line(bandai_cache, tmp_path):
    bad = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--stages", "1,3")
    assert bad.exit_code == 1 and "--stages" in bad.output and "Traceback" not in bad.output
    missing = run_cli("train", tmp_path / "none.h5", "-o", tmp_path / "r")
    assert missing.exit_code == 1 and "none.h5" in missing.output
    alone = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--stages", "2a", "--quiet")
    assert alone.exit_code == 1 and "stage 1" in alone.output
    epochs = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--epochs", "1=x")
    assert epochs.exit_code == 1 and "--epochs" in epochs.output


def test_a_redirected_stderr_gets_a_plain_progress_line(bandai_cache, tmp_path, no_loss_plot, monkeypatch):
    """`dlord train ... 2> train.log` (nohup, a batch job) said nothing until its 'wrote' line: rich draws its bars
    on a terminal only. CliRunner's stderr is no terminal: a line at each stage's start, then one every PLAIN_EVERY
    s (0 here: each epoch) with the loss; --quiet none."""
    import re

    from dlord.cli import ui

    monkeypatch.setattr(ui, "PLAIN_EVERY", 0.0)
    args = ("--preset", "quick", "--stages", "1,2a", "--epochs", "1=2,2a=1", "--threads", 1)
    said = run_cli("train", bandai_cache, "-o", tmp_path / "said", *args)
    assert said.exit_code == 0, said.output
    lines = [line for line in said.stderr.splitlines() if line.startswith("dlord: stage")]
    assert [line.split(",")[0] for line in lines] == [
        "dlord: stage 1: 0/2 epochs", "dlord: stage 1: 1/2 epochs", "dlord: stage 1: 2/2 epochs",
        "dlord: stage 2a: 0/1 epochs", "dlord: stage 2a: 1/1 epochs"], said.stderr
    assert re.fullmatch(r"dlord: stage 1: 1/2 epochs, loss \S+, \d+ clips/s; \d+ s elapsed, ~\d+ s left", lines[1])
    quiet = run_cli("train", bandai_cache, "-o", tmp_path / "quiet", *args, "--quiet")
    assert quiet.exit_code == 0 and quiet.stderr == "", quiet.output


@pytest.mark.parametrize("epochs", ["-1", "1=-5"])
def test_negative_epochs_are_refused_before_any_work(bandai_cache, tmp_path, epochs):
    """`--epochs -1` (every stage) wrote an untrained model, where `--epochs 1=-5` was refused."""
    refused = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--preset", "quick", "--epochs", epochs)
    assert refused.exit_code == 1 and refused.output == (f"dlord: error: --epochs '{epochs}': stages are 1, 2a, 2b "
                                                         "and epochs are >= 0\n")
    assert not (tmp_path / "r").exists()


def test_resume_on_another_cache_is_refused(bandai_cache, xia_cache, tmp_path, no_loss_plot):
    """A run resumed with another cache stops in one line naming it (it was a size-mismatch traceback)."""
    first = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--preset", "quick", "--stages", "1", "--epochs", 1,
                    "--threads", 1, "--quiet")
    assert first.exit_code == 0, first.output
    other = run_cli("train", xia_cache, "-o", tmp_path / "r", "--resume", "--threads", 1, "--quiet")
    assert other.exit_code == 1 and other.stderr.startswith(f"dlord: error: {xia_cache}: not the cache the run")
    assert "Traceback" not in other.output and len(other.stderr.splitlines()) == 1
    payload = torch.load(tmp_path / "r" / "checkpoint.pt", weights_only=True)  # as an older dlord wrote it
    meta = json.loads(payload["meta_json"])
    del meta["cache"]
    torch.save(dict(payload, meta_json=json.dumps(meta)), tmp_path / "r" / "checkpoint.pt")
    older = run_cli("train", xia_cache, "-o", tmp_path / "r", "--resume", "--threads", 1, "--quiet")
    assert older.exit_code == 1 and "do not fit a model of" in older.stderr and "Traceback" not in older.output


def test_resume_with_other_epochs_says_the_run_keeps_its_schedule(bandai_cache, tmp_path, no_loss_plot):
    """--epochs given again with --resume is not applied (the stages' learning rates were planned for the run's
    own counts): it was ignored without a word; now a line says so and names the schedule kept."""
    first = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--preset", "quick", "--stages", "1", "--epochs", 1,
                    "--threads", 1, "--quiet")
    assert first.exit_code == 0, first.output
    again = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--resume", "--stages", "1", "--epochs", "1=3",
                    "--threads", 1)
    assert again.exit_code == 0, again.output
    assert "--epochs is not applied to a resumed run: it keeps its own schedule (1=1," in " ".join(again.output.split())
    same = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--resume", "--stages", "1", "--epochs", "1=1",
                   "--threads", 1)
    assert same.exit_code == 0 and "not applied" not in same.output, same.output
    # (another preset or a setting the run does not have was kept without a word too)
    other = run_cli("train", bandai_cache, "-o", tmp_path / "r", "--resume", "--stages", "1", "--preset", "paper",
                    "--lr", "0.01", "--batch-size", "8", "--threads", 1)
    assert other.exit_code == 0, other.output
    assert ("not applied to a resumed run, which keeps its own settings: preset paper, lr 0.01; train into another"
            in " ".join(other.output.split())), other.output  # (batch size 8 is the quick run's own)


def test_help_does_not_import_torch():
    code = "import sys; from dlord.cli.main import cli; cli(['train', '--help'], standalone_mode=False); " \
           "assert 'torch' not in sys.modules"
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "--resume" in result.stdout and "--preset" in result.stdout


def test_trajectory_representation_inverts_exactly_and_is_standardized(bandai_cache):
    """Root velocity + height and root-relative joints, standardized: decoding gives the positions back."""
    from dlord.models.representation import MotionCoder
    from dlord.formats.body.geometry import root_joint

    cache = load_cache(bandai_cache)
    x = to_channels(torch.as_tensor(np.asarray(cache.positions, np.float32)))
    root = root_joint(cache.parents)
    assert cache.joint_names[root] == "Hips"
    coder = MotionCoder("trajectory", len(cache.joint_names), root)
    coder.fit(x, x[:, 3 * root:3 * root + 2, 0].mean(0))
    features = coder.encode(x)
    assert torch.allclose(coder.decode(features), x, atol=1e-5)
    assert features.mean((0, 2)).abs().max() < 1e-3 and (features.std((0, 2)) - 1).abs().max() < 1e-2
    # the root's x channel is its frame-to-frame velocity: summing it gives the root's travel
    raw_vx = features[:, 3 * root] * coder.std[3 * root] + coder.mean[3 * root]
    travel = x[:, 3 * root, -1] - x[:, 3 * root, 0]
    assert torch.allclose(raw_vx[:, 1:].sum(1), travel, atol=1e-5)


def test_trajectory_model_learns_and_its_bundle_decodes_positions(bandai_cache, tmp_path, no_loss_plot):
    cache = load_cache(bandai_cache)
    bundle = load_bundle(train(cache, tmp_path / "traj", preset="quick", epochs={"1": 300, "2a": 2, "2b": 2},
                               model_overrides={**SMALL, "representation": "trajectory"},
                               train_overrides={**FAST, "per_element": True}, device="cpu"))
    assert bundle.config.representation == "trajectory" and not bundle.model.generator.decoder.squash
    out = bundle.decode(bundle.class_table[bundle.train_class_labels], bundle.content_table[bundle.train_content_labels],
                        bundle.au_table).numpy()
    scale_cm = float(cache.norm["scale"])  # Bandai units are cm
    error_cm = np.linalg.norm(out - cache.positions, axis=-1).mean() * scale_cm
    print(f"stage-1 reconstruction, trajectory representation: {error_cm:.2f} cm")
    assert error_cm < 3.0


def test_duration_model_follows_the_clips_durations(xia_run):
    """Two clips of two styles, one lasting 3x the other: the fitted log-duration regression gives each its own."""
    from dlord.models.bundle import duration_features
    from dlord.models.calibrate import encoder_codes, fit_duration

    cache, _, _, trainer = xia_run
    cache = copy.copy(cache)  # the run's cache with made-up durations, the shared one untouched
    cache.n_frames = np.array([80, 240])
    cache.fps = np.array([120.0, 120.0])
    model = fit_duration(trainer, cache, encoder_codes(trainer))
    enc = trainer.model.encoders
    with torch.no_grad():
        x = enc.standardize(trainer.targets)
        codes = duration_features(enc.class_enc(x).numpy(), enc.content_enc(x).numpy())
    predicted = np.exp(codes @ np.array(model["weights"]) + model["bias"])
    assert np.allclose(predicted, [79 / 120, 239 / 120], rtol=0.1), predicted
    assert model["interactions"] and model["low"] == pytest.approx(np.log(79 / 120))
    assert model["train_r2"] > 0.9


def test_duration_model_reads_a_style_s_own_factor_for_each_action():
    """A style that slows one action 4x and another not at all: the class and content codes alone cannot say it
    (log time linear in the two), their products can; `Bundle.predict_seconds` reads such a model back, clamped
    to the training clips' range."""
    from types import SimpleNamespace

    from dlord.models.bundle import Bundle, duration_features
    from dlord.models.calibrate import DURATION_RIDGE, ridge

    rng = np.random.default_rng(0)
    styles, actions = np.eye(2)[[0, 0, 1, 1] * 10], np.eye(2)[[0, 1, 0, 1] * 10]  # one-hot codes, 10 takes a cell
    styles, actions = styles + 0.01 * rng.normal(size=styles.shape), actions + 0.01 * rng.normal(size=actions.shape)
    seconds = np.array([2.0, 3.0, 2.0, 12.0] * 10)  # style 1 makes action 1 4x longer, action 0 no longer
    y = torch.from_numpy(np.log(seconds))
    for interactions, worst in ((False, 0.3), (True, 0.05)):
        x = torch.from_numpy(duration_features(styles, actions, interactions))
        weights, bias, fitted = ridge(x, y, DURATION_RIDGE / 100)
        error = np.abs(np.exp(fitted.numpy()) / seconds - 1).max()
        assert (error > worst) if not interactions else (error < worst), (interactions, error)
    model = {"weights": weights.tolist(), "bias": float(bias), "interactions": True,
             "low": float(np.log(2.0)), "high": float(np.log(12.0))}
    bundle = SimpleNamespace(duration=model)
    predicted = Bundle.predict_seconds(bundle, styles[:4], actions[:4])
    np.testing.assert_allclose(predicted, [2.0, 3.0, 2.0, 12.0], rtol=0.05)
    far = Bundle.predict_seconds(bundle, 50 * styles[3:4], 50 * actions[3:4])  # a code unlike any training one
    assert far[0] == pytest.approx(12.0)  # clamped: no length beyond the training clips'


def test_duration_model_reads_a_style_of_one_dataset_at_the_largest_dataset_s_lengths():
    """Two datasets cut their takes to lengths of their own (B's are a quarter of A's); style 1 exists only in B and
    lasts 0.75x style 0 there. With a term per dataset its tempo is its own, read at the largest dataset's lengths
    (6 s beside style 0's 8 s); without, it took B's segment length for the style's (about 1.5 s)."""
    from dlord.models.bundle import Bundle, duration_features
    from dlord.models.calibrate import duration_regression

    rng = np.random.default_rng(0)
    cells = [(0, "A", 8.0)] * 30 + [(0, "B", 2.0)] * 10 + [(1, "B", 1.5)] * 10
    styles = np.eye(2)[[c for c, _, _ in cells]] + 0.01 * rng.normal(size=(len(cells), 2))
    actions = np.ones((len(cells), 1)) + 0.01 * rng.normal(size=(len(cells), 1))
    seconds = torch.tensor([s for _, _, s in cells], dtype=torch.float64)
    x = torch.from_numpy(duration_features(styles, actions))
    query = duration_features(np.eye(2), np.ones((2, 1)))
    with_terms = duration_regression(x, seconds, [d for _, d, _ in cells])
    assert with_terms["read_at"] == "A" and with_terms["datasets"]["A"] == 0.0
    assert with_terms["datasets"]["B"] == pytest.approx(np.log(0.25), abs=0.1)
    np.testing.assert_allclose(Bundle.predict_seconds(SimpleNamespace(duration=with_terms), np.eye(2),
                                                      np.ones((2, 1))), [8.0, 6.0], rtol=0.1)
    without = duration_regression(x, seconds, [])
    assert "datasets" not in without
    assert np.exp(query[1] @ np.array(without["weights"]) + without["bias"]) < 2.5


def test_bundle_measures_the_smoothing_its_outputs_need(xia_run):
    """The least sigma of the grid whose smoothed training reconstructions are within 1.2x real acceleration;
    `--smooth auto` reads it back."""
    from dlord.models.calibrate import SMOOTH_GRID, SMOOTH_TARGET
    from dlord.models.engine import Engine
    from dlord.models.stylizer import smoothing_sigma

    _, b, _, _ = xia_run
    chosen = b.summary["smoothing"]
    assert chosen["sigma"] in SMOOTH_GRID
    assert chosen["accel_ratio"] <= SMOOTH_TARGET or chosen["sigma"] == SMOOTH_GRID[-1]
    if chosen["sigma"] > 0:  # a smaller sigma would not have been enough
        assert chosen["raw_accel_ratio"] > SMOOTH_TARGET
    assert smoothing_sigma(Engine(b), "auto") == chosen["sigma"] and smoothing_sigma(Engine(b), 2) == 2.0


def _blow_up_at(monkeypatch, epochs):
    """Stage 2a's epochs `epochs` (1-based) start from weights blown up 1000x: the one-step divergence of the
    realism term's game (two of nine default-preset trainings, docs/RESULTS.md (o))."""
    from dlord.models.train import Trainer

    original, seen = Trainer._epoch_2a, []

    def epoch(self, net, opt, rng):
        seen.append(len(seen) + 1)
        if seen[-1] in epochs:
            with torch.no_grad():
                for p in self.model.generator.parameters():
                    p.mul_(1000.0)
        return original(self, net, opt, rng)
    monkeypatch.setattr(Trainer, "_epoch_2a", epoch)


def test_a_diverged_epoch_goes_back_to_the_best_weights_at_half_the_rate(bandai_cache, tmp_path, no_loss_plot,
                                                                          monkeypatch):
    from dlord.models.train import WARMUP

    cache = load_cache(bandai_cache)
    kw = dict(preset="quick", epochs={"1": 4, "2a": 8, "2b": 1}, model_overrides=SMALL, train_overrides=FAST,
              device="cpu", seed=3)
    calm = [r for r in fit(cache, tmp_path / "calm", **kw).state.log if r["stage"] == "2a"]
    _blow_up_at(monkeypatch, {6})
    trainer = fit(cache, tmp_path / "blown", **kw)
    log = [r for r in trainer.state.log if r["stage"] == "2a"]
    strip = lambda r: {k: v for k, v in r.items() if k not in ("seconds", "samples_per_s")}  # noqa: E731
    assert [strip(r) for r in log[:5]] == [strip(r) for r in calm[:5]]  # nothing changes before
    kept = range(WARMUP - 1, 5)  # (the first epochs are never a stage's best: their spikes recover)
    best = min(kept, key=lambda i: log[i]["reconstruction"] + log[i].get("cross_construction", 0)) + 1
    assert log[5]["rolled_back_to"] == best and "rolled_back_to" not in log[6]
    assert log[5]["reconstruction"] > 100 * calm[5]["reconstruction"]
    assert log[6]["lr"] == pytest.approx(calm[6]["lr"] / 2)  # and on at half the rate
    assert log[7]["reconstruction"] < 2 * calm[7]["reconstruction"]  # from sane weights
    assert all(torch.isfinite(p).all() for p in trainer.model.parameters())


def test_a_stage_that_keeps_diverging_stops_with_one_line(bandai_cache, tmp_path, no_loss_plot, monkeypatch):
    from dlord.formats.errors import FormatError
    from dlord.models.train import MAX_ROLLBACKS, WARMUP

    _blow_up_at(monkeypatch, set(range(WARMUP + 1, WARMUP + 2 + MAX_ROLLBACKS)))  # every epoch after the first best
    with pytest.raises(FormatError, match=f"stage 2a diverged {MAX_ROLLBACKS + 1} times .* try a lower --lr"):
        fit(load_cache(bandai_cache), tmp_path / "run", preset="quick", epochs={"1": 4, "2a": 12, "2b": 1},
            model_overrides=SMALL, train_overrides=FAST, device="cpu", seed=3)


@pytest.fixture(scope="module")
def two_style_cache(tmp_path_factory):
    """Two styles x two contents (the Bandai fixtures, each also filed under the other style and content), so every
    clip has a same-class partner and clips of another class: what the adversarial term needs."""
    root = tmp_path_factory.mktemp("two_styles")
    (root / "bvh").mkdir()
    both, left = BANDAI
    for name, target in ((both, both), (left, left), (left, "dataset-2_raise-up-both-hands_normal_001.bvh"),
                         (both, "dataset-2_raise-up-left-hand_normal_003.bvh")):
        shutil.copy(FIXTURES / "bvh" / name, root / "bvh" / target)
    result = run_cli("preprocess", root / "bvh", "-o", root / "c.h5", "--frames", 64, "--workers", 1, "--quiet")
    assert result.exit_code == 0, result.output
    return str(root / "c.h5")


def test_adversarial_term_trains_a_discriminator_that_stays_out_of_the_bundle(two_style_cache, tmp_path,
                                                                              no_loss_plot):
    cache = load_cache(two_style_cache)
    assert sorted(cache.class_names) == ["active", "normal"]
    run = tmp_path / "adv"
    trainer = fit(cache, run, preset="quick", epochs={"1": 60, "2a": 40, "2b": 2}, model_overrides=SMALL,
                  train_overrides={**FAST, "adversarial": 0.1, "disc_lr": 2e-3}, device="cpu")
    stage2a = [r for r in trainer.state.log if r["stage"] == "2a"]
    assert all({"adversarial", "discriminator", "real_score", "fake_score"} <= set(r) for r in stage2a)
    # the discriminator learns to tell real clips from other-class combinations (hinge loss below its start of 2)
    assert stage2a[-1]["real_score"] > stage2a[-1]["fake_score"]
    assert stage2a[-1]["discriminator"] < stage2a[0]["discriminator"] < 2.1
    # its weights are checkpointed (a resumed run continues the same game) and never written to the bundle
    saved = torch.load(run / "checkpoint.pt", weights_only=True)["critic"]["net"]
    assert all(torch.equal(saved[k], v) for k, v in trainer.critic.net.state_dict().items())
    bundle = load_bundle(write_bundle(trainer, cache, run))
    assert not any("embed" in k or "critic" in k for k in bundle.weights)
    # the class input of a generated clip is always a clip of another class, every one of them drawn
    clips, labels = torch.arange(trainer.data.n_clips).repeat(100), trainer.data.class_labels
    picks = trainer.critic.other_class(clips, torch.Generator().manual_seed(0))
    assert (labels[picks] != labels[clips]).all()
    assert set(picks.tolist()) == set(range(trainer.data.n_clips))


def test_no_adversarial_term_by_default(bandai_run):
    *_, log, trainer = bandai_run
    assert trainer.critic is None
    assert not any("adversarial" in r or "discriminator" in r for r in log)
