"""`dlord train CACHE -o RUN_DIR`: stages 1, 2a, 2b (or the LORD baseline); one model bundle at the end.

torch and models/ are imported inside the command, so `dlord --help` stays light.
"""
from __future__ import annotations

import os
import time
from pathlib import Path

import click

from .ui import FiniteFloatRange, UserError, compute_options, folder_not_stdout, user_errors, warn


def _parse_stages(text: str) -> list[str]:
    stages = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in stages if s not in ("1", "2a", "2b")]
    if bad or not stages:
        raise UserError(f"--stages {text!r}: give a comma list of 1, 2a, 2b")
    return stages


def _parse_epochs(text: str | None, stages: list[str]) -> dict:
    """'300' (every selected stage) or '1=300,2a=100'."""
    if not text:
        return {}
    try:
        if "=" not in text:
            out = {s: int(text) for s in stages}
        else:
            pairs = (item.split("=") for item in text.split(","))
            out = {k.strip(): int(v) for k, v in pairs}
    except ValueError:
        raise UserError(f"--epochs {text!r}: give N or STAGE=N,... (e.g. 1=500,2a=300)") from None
    if set(out) - {"1", "2a", "2b"} or any(v < 0 for v in out.values()):
        raise UserError(f"--epochs {text!r}: stages are 1, 2a, 2b and epochs are >= 0")
    return out


class RichReporter:
    """Progress on stderr: one bar per stage with every loss term and samples/s; on a redirected stderr a line at
    each stage's start and then every `PLAIN_EVERY` s with the loss (`ui.progress`; duck-types
    dlord.models.train.Reporter)."""

    _SKIP = {"stage", "epoch", "lr", "latent_lr", "seconds", "samples_per_s", "rolled_back_to"}

    def __init__(self, quiet: bool, on_epoch=None):
        from .ui import progress

        self.quiet, self.on_epoch = quiet, on_epoch
        self.bar = progress(quiet=quiet, say_start=True)
        self.task = None

    def __enter__(self):
        self.bar.__enter__()
        return self

    def __exit__(self, *exc):
        return self.bar.__exit__(*exc)

    def stage_start(self, stage, epochs, first_epoch):
        self.task = self.bar.add_task(f"stage {stage}", total=epochs, completed=first_epoch, info="", unit="epochs")

    def epoch_end(self, record):
        if self.on_epoch is not None:
            self.on_epoch()
        terms = " ".join(f"{k} {v:.4g}" for k, v in record.items() if k not in self._SKIP)
        speed = f"{record['samples_per_s']:.0f} clips/s"
        self.bar.update(self.task, completed=record["epoch"], info=f"{terms}  {speed}",
                        brief=f"loss {record['loss']:.4g}, {speed}")

    def stage_end(self, stage):
        pass

    def message(self, text):
        if not self.quiet:
            self.bar.console.print(f"dlord: {text}")


@click.command()
@click.argument("cache", type=click.Path(dir_okay=False))
@click.option("-o", "--output", "run_dir", required=True, type=click.Path(file_okay=False), callback=folder_not_stdout,
              help="Run folder: checkpoint.pt, log.jsonl, loss.png and the bundle model.dlord.")
@click.option("--stages", default="1,2a,2b", show_default=True, help="Stages to run, in order.")
@click.option("--epochs", default=None,
              help="Epochs: N for every selected stage, or 1=N,2a=N,2b=N. Defaults from the preset "
                   "(default: 150, 80, 300; paper: 500, 300, 1000; quick: 800, 300, 500).")
@click.option("--preset", type=click.Choice(["default", "paper", "quick"]), default=None,
              help="default (the default) = the best measured recipe (trajectory representation); paper = the "
                   "appendix widths and schedule, literally; quick = narrow model for small sets, minutes on 2 CPU "
                   "cores. A resumed run keeps its own.")
@click.option("--mode", type=click.Choice(["dlord", "lord"]), default="dlord", show_default=True,
              help="lord = the LORD baseline: class code + per-clip content code, no content labels.")
@click.option("--class-input", type=click.Choice(["clip", "tpose"]), default=None,
              help="What the class encoder sees: a clip (default), or tpose = a static clip of the clip's body in "
                   "its rest pose (legs down, arms out; the paper's LORD retargeting baseline, --mode lord).")
@click.option("--class-is", "class_kind", type=click.Choice(["auto", "style", "person"]), default="auto",
              show_default=True,
              help="What a class label is: a person (stylize then retargets by default: the style clip's body, B's "
                   "own AU, timing and motion) or a style; auto = person for mhad / rris caches, else style.")
@click.option("--representation", type=click.Choice(["positions", "trajectory"]), default=None,
              help="What the networks read and write: positions (the paper's normalized positions) or trajectory "
                   "(root velocity + height and root-relative pose, standardized; reconstruction as a per-element "
                   "mean). Default: the preset's.")
@click.option("--au-noise", type=FiniteFloatRange(min=0), default=None,
              help="Sigma of the noise on AU codes in stage 1 (preset default: 0.5, paper / quick: 1).")
@click.option("--au-l2", type=FiniteFloatRange(min=0), default=None, help="Lambda of the AU code L2 (preset: 1e-3).")
@click.option("--freeze-generator", is_flag=True, default=None,
              help="Stage 2a trains the encoders only, against the stage-1 generator (the paper tunes both).")
@click.option("--adversarial", type=FiniteFloatRange(min=0), default=None,
              help="Weight of a realism term in stage 2a: a label-conditioned discriminator scores clips generated "
                   "with another class's clip (preset: 0 = off, the paper).")
@click.option("--dataset-codes", is_flag=True, default=None,
              help="A cache of several datasets (a mixed layout): each dataset gets a class-code part of its own, "
                   "for its actors' reading of a shared style name; the bundle keeps each style as learnt on the "
                   "dataset most of its clips came from (measured: docs/RESULTS.md (p); off by default).")
@click.option("--dataset-contents", is_flag=True, default=None,
              help="A cache of several datasets (a mixed layout): a content name they share (walk, run) gets a "
                   "content code per dataset; the bundle keeps each name's code from the dataset most of its clips "
                   "came from, so its labels are the cache's (measured: docs/RESULTS.md (w); off by default).")
@click.option("--batch-size", type=click.IntRange(1), default=None, help="Clips per step (preset: 16 / 64 / 8).")
@click.option("--lr", type=FiniteFloatRange(min=0, min_open=True), default=None,
              help="Adam learning rate of the networks (preset: 1e-4 / 1e-3).")
@click.option("--latent-lr-mult", type=FiniteFloatRange(min=0, min_open=True), default=None,
              help="Latent tables learn at lr x this (preset: 1 / 10).")
@click.option("--checkpoint-every", type=click.IntRange(1), default=None, help="Epochs between checkpoints (25).")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the initial weights, batch order, AU noise and cross-construction partners.")
@compute_options
@click.option("--resume", is_flag=True, help="Continue the run in RUN_DIR from its last checkpoint.")
@click.option("--half", is_flag=True, help="Store the bundle's weights as float16 (half the size).")
@click.option("-q", "--quiet", is_flag=True, help="No progress display.")
@user_errors
def command(cache, run_dir, stages, epochs, preset, mode, class_input, class_kind, representation, au_noise, au_l2,
            freeze_generator, adversarial, dataset_codes, dataset_contents, batch_size, lr, latent_lr_mult,
            checkpoint_every, seed, device, threads, resume, half, quiet):
    """Train D-LORD on CACHE (from `dlord preprocess`), writing RUN_DIR/model.dlord.

    Under torchrun (e.g. `torchrun --nproc-per-node 2 -m dlord.cli.main train CACHE -o RUN`) the stages run with
    DistributedDataParallel.
    """
    from dlord.formats.datasets.cache import load_cache
    from dlord.models.device import resolve_device, set_threads, thread_governor
    from dlord.models.train import CHECKPOINT, train

    device = resolve_device(device).type  # a bad --device / --threads fails before the cache loads
    set_threads(threads)
    governor = thread_governor(threads) if device == "cpu" else None
    stage_list = _parse_stages(stages)
    epoch_map = _parse_epochs(epochs, stage_list)
    data = load_cache(cache)  # checked (labels, joints, parents, bones)
    # torchrun (WORLD_SIZE > 1): rank 0 alone writes the run's files, and alone says how it goes
    other_rank = os.environ.get("WORLD_SIZE", "1") not in ("", "1") and os.environ.get("RANK", "0") not in ("", "0")
    quiet = quiet or other_rank

    started = time.perf_counter()
    try:
        with RichReporter(quiet=quiet, on_epoch=governor.update if governor else None) as reporter:
            bundle = train(
                data, run_dir, preset=preset, stages=stage_list, mode=mode, epochs=epoch_map,
                model_overrides={"representation": representation},
                train_overrides={"class_input": class_input, "class_kind": class_kind, "batch_size": batch_size,
                                 "lr": lr, "latent_lr_mult": latent_lr_mult, "checkpoint_every": checkpoint_every,
                                 "au_noise_std": au_noise, "au_l2": au_l2, "adversarial": adversarial,
                                 "dataset_codes": dataset_codes, "dataset_contents": dataset_contents,
                                 "tune_generator": False if freeze_generator else None,
                                 "per_element": None if representation is None else representation == "trajectory"},
                seed=seed, device=device, resume=resume, reporter=reporter, cache_path=cache, half=half,
            )
    except KeyboardInterrupt:  # (Ctrl-C said only 'interrupted': the run it leaves is one to go on with)
        if (Path(run_dir) / CHECKPOINT).is_file() and not other_rank:
            warn(f"{run_dir}: stopped; `dlord train {cache} -o {run_dir} --resume` goes on from its last checkpoint")
        raise
    if bundle is not None and not quiet:
        warn(f"wrote {bundle} in {time.perf_counter() - started:.0f} s")
