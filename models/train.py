"""Training: stage 1 (latent optimization), 2a (amortized encoders), 2b (AU-VAE); the LORD baseline; checkpoints; DDP.

    bundle_path = train(cache, "runs/xia", preset="quick")   # fit(...) + write_bundle (with calibrate's read-outs)

Device, threads and the CPU settings come from device.py; the read-outs fitted after stage 2a from calibrate.py.

Randomness (batch order, AU noise, cross-construction partners) comes from a generator seeded by
(seed, stage, epoch, rank), so a resumed run draws exactly what the uninterrupted run would have: on CPU the same
seed gives the same losses (at the same thread count), with or without a kill and `resume=True` in between.

Run state lives in RUN_DIR: `checkpoint.pt` (atomic, every `checkpoint_every` epochs and at the end of each
stage), `log.jsonl` (one record per epoch), `loss.png`, and at the end the bundle `model.dlord`.

Under `torchrun` (WORLD_SIZE > 1) every stage runs with DistributedDataParallel: gloo on CPU, nccl on CUDA; each rank
takes its share of every epoch's permutation; rank 0 alone writes files.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import distributed as dist
from torch.nn import functional as F
from torch.nn.parallel import DistributedDataParallel

from dlord.formats.atomic import atomic_path
from dlord.formats.datasets.cache import Cache
from dlord.formats.errors import FormatError

from . import losses
from .bundle import BUNDLE
from .config import (CLASS_KINDS, IDENTITY_LAYOUTS, STAGES, ModelConfig, TrainConfig, from_dict, preset as get_preset,
                     to_dict, with_overrides)
from .data import TrainingData, training_data
from .device import init_distributed, resolve_device, tune_cpu
from .networks import DLordModel
from dlord.formats.body.geometry import root_joint

CHECKPOINT = "checkpoint.pt"
LOG = "log.jsonl"
PLOT = "loss.png"
MODES = ("dlord", "lord")
CLASS_INPUTS = ("clip", "tpose")


class Reporter:
    """What the trainer tells the outside world; the CLI subclasses it with a rich progress bar."""

    def stage_start(self, stage: str, epochs: int, first_epoch: int) -> None: ...

    def epoch_end(self, record: dict) -> None: ...

    def stage_end(self, stage: str) -> None: ...

    def message(self, text: str) -> None: ...


# An epoch whose reconstruction error is this many times the best of its stage so far has diverged (a healthy
# run's worst spike: 3.0x, stage 2a of a Bandai-only run; diverged runs: 10^5-10^7x, the realism term's game lost
# in one step): the stage goes back to its best epoch's weights and goes on at half the learning rate.
DIVERGED = 10.0
MAX_ROLLBACKS = 5
# Epochs of a stage at its start that are never its best: a few-clip run's first stage-2a epochs spike 14x and
# recover (64 -> 883 -> 153 -> ... 60), and the weights at an epoch's end can already hold the next one's spike.
WARMUP = 3


def fit_error(record: dict) -> float:
    """An epoch's reconstruction error (reconstruction plus stage 2a's cross-construction): what diverges."""
    return record.get("reconstruction", 0.0) + record.get("cross_construction", 0.0)


@dataclass
class RunState:
    """What a checkpoint restores besides weights: where the run stands and what it logged."""

    model_cfg: ModelConfig
    train_cfg: TrainConfig
    mode: str
    seed: int
    preset: str
    completed: list = field(default_factory=list)   # stages finished
    stage: str | None = None                         # stage in progress
    epoch: int = 0                                   # epochs of `stage` done
    log: list = field(default_factory=list)
    seconds: float = 0.0
    cache: dict | None = None                        # `cache_identity` of the cache trained on (older runs: None)

    def meta(self) -> dict:
        return {"model_cfg": to_dict(self.model_cfg), "train_cfg": to_dict(self.train_cfg), "mode": self.mode,
                "seed": self.seed, "preset": self.preset, "completed": self.completed, "stage": self.stage,
                "epoch": self.epoch, "log": self.log, "seconds": self.seconds, "cache": self.cache}

    @classmethod
    def from_meta(cls, meta: dict) -> "RunState":
        return cls(model_cfg=from_dict(ModelConfig, meta["model_cfg"]),
                   train_cfg=from_dict(TrainConfig, meta["train_cfg"]), mode=meta["mode"], seed=meta["seed"],
                   preset=meta["preset"], completed=meta["completed"], stage=meta["stage"], epoch=meta["epoch"],
                   log=meta["log"], seconds=meta["seconds"], cache=meta.get("cache"))


def cache_identity(cache: Cache) -> dict:
    """What a run was trained on, so that `--resume` with another cache is refused (its weights would not load, or
    would go on learning other clips under the same labels): the sizes a user recognizes and a digest of the
    clips' files, labels, split, joints and frames."""
    what = [list(cache.positions.shape), cache.joint_names, cache.class_names, cache.content_names, list(cache.split),
            list(cache.sha256), cache.class_labels.tolist(), cache.content_labels.tolist()]
    return {"clips": int(cache.n_clips), "joints": len(cache.joint_names), "classes": len(cache.class_names),
            "sha256": hashlib.sha256(json.dumps(what).encode()).hexdigest()}


# ---------------------------------------------------------------------------------------------------------- stages
class Stage1(torch.nn.Module):
    """Eq. 3 forward: codes looked up by label (content per clip in LORD mode), noise on the regularized code."""

    def __init__(self, model: DLordModel, lord: bool):
        super().__init__()
        self.generator, self.tables, self.lord = model.generator, model.tables, lord

    def forward(self, clip, class_label, content_label, domain_label, noise):
        t = self.tables
        c = t.class_code(class_label, domain_label)
        if self.lord:
            reg = t.content_codes[clip]
            return self.generator(c, reg + noise, reg.new_zeros(len(clip), 0)), reg
        reg = t.au_codes[clip]
        return self.generator(c, t.content_codes[content_label], reg + noise), reg


class Stage2a(torch.nn.Module):
    """Eq. 5 forward: class code from M_i, content and AU codes from M_j, generate M_j.

    `x_i` may stack k class inputs per clip of `x_j` ([k*N, ...]): each is combined with the same content and AU
    codes (the adversarial term's other-class combinations ride along with the reconstruction in one pass)."""

    def __init__(self, model: DLordModel):
        super().__init__()
        self.generator, self.encoders = model.generator, model.encoders

    def forward(self, x_i, x_j):
        enc = self.encoders
        c = enc.class_enc(enc.standardize(x_i))
        x_j_in = enc.standardize(x_j)
        e = enc.content_enc(x_j_in)
        a = enc.au_enc(x_j_in) if enc.au_enc is not None else x_j.new_zeros(len(x_j), 0)
        k = len(x_i) // len(x_j)
        return self.generator(c, e.repeat(k, 1), a.repeat(k, 1)), c, e, a


class Stage2b(torch.nn.Module):
    def __init__(self, model: DLordModel):
        super().__init__()
        self.vae = model.vae

    def forward(self, codes, noise):
        return self.vae.loss_terms(codes, noise)


# ---------------------------------------------------------------------------------------------------------- helpers
def _rng(seed: int, stage: str, epoch: int, rank: int) -> torch.Generator:
    return torch.Generator().manual_seed(((seed * 1_000_003 + STAGES.index(stage)) * 100_003 + epoch) * 101 + rank)


def _lr_factor(cfg: TrainConfig, epoch: int, epochs: int) -> float:
    """Cosine decay from 1 to cosine_floor over the stage (epoch is 0-based), or 1."""
    if not cfg.cosine or epochs <= 1:
        return 1.0
    return cfg.cosine_floor + (1 - cfg.cosine_floor) * 0.5 * (1 + math.cos(math.pi * epoch / (epochs - 1)))


def _optimizer(stage: str, model: DLordModel, cfg: TrainConfig) -> torch.optim.Optimizer:
    if stage == "1":
        groups = [{"params": list(model.generator.parameters()), "lr": cfg.lr},
                  {"params": [p for p in model.tables.parameters()], "lr": cfg.lr * cfg.latent_lr_mult}]
    elif stage == "2a":
        params = list(model.encoders.parameters())
        if cfg.tune_generator:
            params = list(model.generator.parameters()) + params
        groups = [{"params": params, "lr": cfg.lr}]
    else:
        groups = [{"params": list(model.vae.parameters()), "lr": cfg.vae_lr}]
    for g in groups:
        g["base_lr"] = g["lr"]
    return torch.optim.Adam(groups, betas=tuple(cfg.betas), fused=True)


def save_checkpoint(run_dir: Path, model: DLordModel, optimizer, state: RunState, critic=None) -> None:
    payload = {"format": "dlord-checkpoint", "meta_json": json.dumps(state.meta()), "model": model.state_dict(),
               "optimizer": optimizer.state_dict() if optimizer is not None else {}}
    if critic is not None:
        payload["critic"] = critic.state()
    with atomic_path(run_dir / CHECKPOINT) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: Path) -> dict:
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # pickle errors, truncated files, foreign objects
        raise FormatError(path, f"not a readable dlord checkpoint ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != "dlord-checkpoint":
        raise FormatError(path, "not a dlord checkpoint")
    return payload


class Critic:
    """The discriminator of stage 2a's realism term with its optimizer (training only; kept in checkpoints, never in
    bundles). Hinge losses: the discriminator pushes real clips above +1 and generated ones below -1; the generator
    is asked to raise its clips' scores."""

    def __init__(self, cfg: ModelConfig, train_cfg: TrainConfig, data: TrainingData, device):
        from .networks import Discriminator

        self.net = Discriminator(cfg, data.n_joints, data.n_classes, data.n_contents).to(device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=train_cfg.disc_lr, betas=tuple(train_cfg.betas))
        classes = data.class_labels.cpu()
        self.order = torch.argsort(classes, stable=True)          # clips grouped by class
        counts = torch.bincount(classes, minlength=data.n_classes)
        self.count, self.start = counts[classes], (torch.cumsum(counts, 0) - counts)[classes]  # per clip: its class's

    def other_class(self, idx: torch.Tensor, rng: torch.Generator) -> torch.Tensor:
        """For each clip of `idx`, a training clip drawn uniformly from those of the other classes."""
        u = (torch.rand(len(idx), generator=rng, dtype=torch.float64) * (len(self.order) - self.count[idx])).long()
        return self.order[torch.where(u < self.start[idx], u, u + self.count[idx])]

    def state(self) -> dict:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict()}

    def load(self, state: dict) -> None:
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])


# ---------------------------------------------------------------------------------------------------------- trainer
class Trainer:
    def __init__(self, cache: Cache, run_dir: Path, state: RunState, device: torch.device,
                 reporter: Reporter, cache_path=None):
        self.cache, self.run_dir, self.state, self.device = cache, run_dir, state, device
        self.reporter = reporter
        tune_cpu()
        self._plotted = time.monotonic()
        self.rank, self.world = init_distributed(device)
        if self.world > 1:  # rank 0's seed wins, so every rank shuffles the same permutation
            seed = torch.tensor([state.seed], dtype=torch.int64, device=device)
            dist.broadcast(seed, 0)
            state.seed = int(seed.item())
        self.data: TrainingData = training_data(cache, cache_path, state.train_cfg.dataset_codes,
                                                      state.train_cfg.dataset_contents).to(device)
        self.lord = state.mode == "lord"
        cfg = state.model_cfg
        n_contents = self.data.n_clips if self.lord else self.data.n_contents
        torch.manual_seed(state.seed)
        root = root_joint(cache.parents)
        self.model = DLordModel(cfg, self.data.n_joints, self.data.n_classes, n_contents, self.data.n_clips,
                                root=root, n_domains=self.data.n_domains).to(device)
        coder, x = self.model.coder, self.data.positions
        with torch.no_grad():  # deterministic in the data, so a resumed run refits the same statistics
            coder.fit(x, x[:, 3 * root:3 * root + 2, 0].mean(0))
            self.targets = coder.encode(x)  # what the generator reconstructs and the encoders read
        self.class_inputs = self.targets
        several_classes = len(torch.unique(self.data.class_labels)) > 1
        self.critic = (Critic(cfg, state.train_cfg, self.data, device) if state.train_cfg.adversarial > 0
                       and self.data.has_pairs and several_classes and not self.lord else None)
        if state.train_cfg.class_input == "tpose":  # E_c sees each clip's body as a static T-pose clip
            from .networks import to_channels
            from .retarget import tpose_clips

            clips = cache.positions[self.data.clip_index]
            poses = tpose_clips(clips, cache.joint_names, cache.parents, cache.bones, cache.norm)
            with torch.no_grad():
                self.class_inputs = coder.encode(to_channels(torch.from_numpy(poses)).to(device))

    # -- bookkeeping
    @property
    def main(self) -> bool:
        return self.rank == 0

    def _wrap(self, module):
        if self.world == 1:
            return module
        ids = [self.device.index] if self.device.type == "cuda" else None
        return DistributedDataParallel(module, device_ids=ids)

    def _reduce(self, sums: dict, count: float) -> dict:
        """Per-epoch means of the loss terms over all ranks."""
        keys = sorted(sums)
        vec = torch.tensor([sums[k] for k in keys] + [count], dtype=torch.float64)
        if self.world > 1:
            vec = vec.to(self.device)
            dist.all_reduce(vec)
            vec = vec.cpu()
        return {k: float(vec[i] / max(vec[-1], 1e-12)) for i, k in enumerate(keys)}

    def _shard(self, rng: torch.Generator, n: int) -> torch.Tensor:
        """This rank's share of a random permutation; every rank gets the same count (wrapping around)."""
        perm = torch.randperm(n, generator=rng)
        if self.world > 1:
            total = math.ceil(n / self.world) * self.world
            perm = torch.cat([perm, perm[: total - n]])[self.rank::self.world]
        return perm

    def _batches(self, perm: torch.Tensor):
        per_rank = max(1, math.ceil(self.state.train_cfg.batch_size / self.world))
        return [perm[k:k + per_rank] for k in range(0, len(perm), per_rank)]

    # -- one epoch of each stage; each returns (sums of loss terms weighted by batch size, samples)
    def _epoch_1(self, net, opt, rng) -> tuple[dict, int]:
        cfg, d = self.state.train_cfg, self.data
        sums, count = {}, 0
        for idx in self._batches(self._shard(rng, d.n_clips)):
            width = self.state.model_cfg.content_dim if self.lord else self.state.model_cfg.au_dim
            noise = (torch.randn(len(idx), width, generator=rng) * cfg.au_noise_std).to(self.device)
            idx = idx.to(self.device)
            target = self.targets[idx]
            out, reg = net(idx, d.class_labels[idx], d.content_labels[idx], d.domain_labels[idx], noise)
            terms = {"reconstruction": losses.reconstruction(out, target, cfg.per_element),
                     "skeleton": losses.skeleton_consistency(self.model.coder.decode(out), d.bones,
                                                             d.metres_per_unit),
                     ("content_l2" if self.lord else "au_l2"): losses.code_l2(reg)}
            loss = terms["reconstruction"] + cfg.skeleton_weight * terms["skeleton"] + cfg.au_l2 * \
                terms["content_l2" if self.lord else "au_l2"]
            self._step(opt, loss)
            count = self._accumulate(sums, count, loss, terms, len(idx))
        return sums, count

    def _epoch_2a(self, net, opt, rng) -> tuple[dict, int]:
        cfg, d, t = self.state.train_cfg, self.data, self.model.tables
        sums, count = {}, 0
        cross_possible = d.has_pairs and not self.lord
        for step, idx in enumerate(self._batches(self._shard(rng, d.n_clips))):
            partner = idx
            cross = cross_possible and step % 2 == 1
            if cross:  # alternate: odd steps take the class code from a same-class, other-content clip
                picks = torch.randint(0, 1 << 30, (len(idx),), generator=rng)
                partner = torch.tensor([int(d.partners[j][int(p) % len(d.partners[j])]) if len(d.partners[j])
                                        else int(j) for j, p in zip(idx, picks)], dtype=torch.long)
            class_input = self.class_inputs[partner.to(self.device)]
            if self.critic is not None:
                other = self.critic.other_class(idx, rng).to(self.device)
                class_input = torch.cat([class_input, self.class_inputs[other]])
            idx = idx.to(self.device)
            target = self.targets[idx]
            out, c, e, a = net(class_input, target)
            n = len(idx)
            out, fake, c = out[:n], out[n:], c[:n]
            content_target = t.content_codes[idx] if self.lord else t.content_codes[d.content_labels[idx]]
            terms = {"cross_construction" if cross else "reconstruction":
                     losses.reconstruction(out, target, cfg.per_element),
                     "class_code": losses.code_distance(c, t.class_code(d.class_labels[idx],
                                                                        d.domain_labels[idx]).detach()),
                     "content_code": losses.code_distance(e, content_target.detach()),
                     "skeleton": losses.skeleton_consistency(self.model.coder.decode(out), d.bones,
                                                             d.metres_per_unit)}
            loss = (terms.get("reconstruction", 0) + terms.get("cross_construction", 0)
                    + cfg.alpha_class * terms["class_code"] + cfg.alpha_content * terms["content_code"]
                    + cfg.skeleton_weight * terms["skeleton"])
            if not self.lord:
                terms["au_code"] = losses.code_distance(a, t.au_codes[idx].detach())
                loss = loss + cfg.alpha_au * terms["au_code"]
            if self.critic is not None:
                cell = (d.class_labels[other], d.content_labels[idx])
                terms["adversarial"] = -self.critic_net(self.model.encoders.standardize(fake), *cell).mean()
                loss = loss + cfg.adversarial * terms["adversarial"]
            self._step(opt, loss)
            if self.critic is not None:
                terms.update(self._critic_step(target, fake.detach(), (d.class_labels[idx], d.content_labels[idx]),
                                               cell))
            count = self._accumulate(sums, count, loss, terms, len(idx))
        return sums, count

    def _critic_step(self, real, fake, real_cell, fake_cell) -> dict:
        """One discriminator step (hinge loss) on real clips and the generator's other-class clips."""
        standardize = self.model.encoders.standardize
        real_score = self.critic_net(standardize(real), *real_cell)
        fake_score = self.critic_net(standardize(fake), *fake_cell)
        loss = F.relu(1 - real_score).mean() + F.relu(1 + fake_score).mean()
        self._step(self.critic.opt, loss)
        return {"discriminator": loss, "real_score": real_score.mean(), "fake_score": fake_score.mean()}

    def _epoch_2b(self, net, opt, rng) -> tuple[dict, int]:
        cfg, codes = self.state.train_cfg, self.model.tables.au_codes.detach()
        sums, count = {}, 0
        for idx in self._batches(self._shard(rng, len(codes))):
            noise = torch.randn(len(idx), self.state.model_cfg.vae_latent, generator=rng).to(self.device)
            nll, kl = net(codes[idx.to(self.device)], noise)
            loss = nll + cfg.kl_weight * kl
            self._step(opt, loss)
            count = self._accumulate(sums, count, loss, {"nll": nll, "kl": kl}, len(idx))
        return sums, count

    @staticmethod
    def _step(opt, loss):
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    @staticmethod
    def _accumulate(sums, count, loss, terms, n) -> int:
        sums["loss"] = sums.get("loss", 0.0) + float(loss.detach()) * n
        for k, v in terms.items():
            sums[k] = sums.get(k, 0.0) + float(v.detach()) * n
            sums[f"_n_{k}"] = sums.get(f"_n_{k}", 0) + n
        return count + n

    # -- a stage
    def run_stage(self, stage: str, optimizer_state: dict | None) -> None:
        state, cfg = self.state, self.state.train_cfg
        epochs = int(cfg.epochs[stage])
        first_time = state.stage != stage  # not resuming this stage: statistics are set once, then checkpointed
        if stage == "2a" and first_time:
            self.model.encoders.set_input_stats(self.targets)
        if stage == "2b":
            self.model.vae.set_code_stats(self.model.tables.au_codes.detach())
        module = {"1": lambda: Stage1(self.model, self.lord), "2a": lambda: Stage2a(self.model),
                  "2b": lambda: Stage2b(self.model)}[stage]()
        net = self._wrap(module)
        if stage == "2a" and self.critic is not None:
            self.critic_net = self._wrap(self.critic.net)
        opt = _optimizer(stage, self.model, cfg)
        if optimizer_state:
            opt.load_state_dict(optimizer_state)
        epoch_fn = {"1": self._epoch_1, "2a": self._epoch_2a, "2b": self._epoch_2b}[stage]
        first = state.epoch if state.stage == stage else 0
        state.stage, state.epoch = stage, first
        rollbacks = sum(1 for r in state.log if r["stage"] == stage and "rolled_back_to" in r)
        best = None  # (fit_error, epoch, weights and optimizer states) of this stage's best epoch
        done = [r for r in state.log if r["stage"] == stage and r["epoch"] <= first]
        if done:  # resumed: the checkpointed weights are the last epoch's (after a rollback: the best one's)
            last = done[-1] if "rolled_back_to" not in done[-1] else \
                next(r for r in done if r["epoch"] == done[-1]["rolled_back_to"])
            if math.isfinite(fit_error(last)):
                best = (fit_error(last), last["epoch"], self._snapshot(opt))
        self.reporter.stage_start(stage, epochs, first)
        for epoch in range(first, epochs):
            factor = _lr_factor(cfg, epoch, epochs) * 0.5 ** rollbacks
            for g in opt.param_groups:
                g["lr"] = g["base_lr"] * factor
            started = time.perf_counter()
            sums, count = epoch_fn(net, opt, _rng(state.seed, stage, epoch, self.rank))
            seconds = time.perf_counter() - started
            record = self._record(stage, epoch + 1, sums, count, opt, seconds)
            error = fit_error(record)
            if best is not None and not error <= DIVERGED * best[0]:  # (NaN too)
                if rollbacks == MAX_ROLLBACKS:
                    raise FormatError(self.run_dir, f"stage {stage} diverged {rollbacks + 1} times (reconstruction "
                                                    f"error {error:.3g} at epoch {epoch + 1}); try a lower --lr")
                self._restore(best[2], opt)
                rollbacks += 1
                record["rolled_back_to"] = best[1]
                self.reporter.message(f"stage {stage} epoch {epoch + 1} diverged (reconstruction error {error:.3g}, "
                                      f"best {best[0]:.3g}): back to epoch {best[1]}'s weights, learning rate "
                                      f"x{0.5 ** rollbacks:g}")
            elif epoch + 1 >= WARMUP and math.isfinite(error) and (best is None or error < best[0]):
                best = (error, epoch + 1, self._snapshot(opt))
            state.log.append(record)
            state.epoch, state.seconds = epoch + 1, state.seconds + seconds
            if self.main:
                with open(self.run_dir / LOG, "a") as f:
                    f.write(json.dumps(record) + "\n")
            self.reporter.epoch_end(record)
            # Stage 2b costs seconds: it is checkpointed only at its end.
            if (stage != "2b" and (epoch + 1) % cfg.checkpoint_every == 0) or epoch + 1 == epochs:
                if epoch + 1 == epochs:
                    state.completed.append(stage)
                    state.stage, state.epoch = None, 0
                self._checkpoint(opt if state.stage else None, plot=state.stage is None)
        if epochs == 0:
            state.completed.append(stage)
            state.stage, state.epoch = None, 0
            self._checkpoint(None, plot=True)
        self.reporter.stage_end(stage)

    def _snapshot(self, opt) -> dict:
        """The weights and optimizer states a diverged epoch goes back to (copies, in memory)."""
        return copy.deepcopy({"model": self.model.state_dict(), "opt": opt.state_dict(),
                              "critic": self.critic.state() if self.critic is not None else None})

    def _restore(self, snapshot: dict, opt) -> None:
        self.model.load_state_dict(snapshot["model"])
        opt.load_state_dict(snapshot["opt"])
        if snapshot["critic"] is not None:
            self.critic.load(snapshot["critic"])

    def _record(self, stage, epoch, sums, count, opt, seconds) -> dict:
        reduced = self._reduce(sums, count)
        # Terms seen on only some steps (reconstruction vs cross-construction) are averaged over their own steps.
        means = {k: v / reduced.get(f"_n_{k}", 1.0) for k, v in reduced.items() if not k.startswith("_n_")}
        record = {"stage": stage, "epoch": epoch, **means, "lr": opt.param_groups[0]["lr"]}
        if len(opt.param_groups) > 1:
            record["latent_lr"] = opt.param_groups[1]["lr"]
        record["seconds"] = seconds
        record["samples_per_s"] = count * self.world / seconds if seconds > 0 else 0.0
        return record

    def _checkpoint(self, optimizer, plot: bool) -> None:
        """Checkpoint; redraw the loss curve at stage ends and at most once a minute in between (~1 s a plot)."""
        if self.main:
            save_checkpoint(self.run_dir, self.model, optimizer, self.state, self.critic)
            if plot or time.monotonic() - self._plotted > 60:
                from .plotting import plot_losses
                plot_losses(self.state.log, self.run_dir / PLOT)
                self._plotted = time.monotonic()
        if self.world > 1:
            dist.barrier()


def _write_log(run_dir: Path, log: list) -> None:
    """Rewrite log.jsonl from the checkpoint's records, dropping epochs logged after it (a killed run)."""
    with atomic_path(run_dir / LOG) as tmp:
        tmp.write_text("".join(json.dumps(r) + "\n" for r in log))


def _not_the_runs(state: RunState, preset: str | None, model_overrides: dict | None,
                  train_overrides: dict | None) -> list[str]:
    """The settings asked of a resumed run that are not its own ('preset paper', 'lr 0.001'), which it keeps."""
    asked = [f"preset {preset}"] if preset is not None and preset != state.preset else []
    for config, overrides in ((state.model_cfg, model_overrides), (state.train_cfg, train_overrides)):
        asked += [f"{key} {value}" for key, value in (overrides or {}).items()
                  if value not in (None, "auto") and getattr(config, key) != value]
    return asked


def fit(cache: Cache, run_dir, *, preset: str | None = None, stages=STAGES, mode: str = "dlord",
        epochs: dict | None = None, model_overrides: dict | None = None, train_overrides: dict | None = None,
        seed: int = 0, device: str = "auto", resume: bool = False, reporter: Reporter | None = None,
        cache_path=None) -> Trainer:
    """Run the stages on the cache's train split; returns the Trainer (its `model`, `state`, `data`).

    `preset`: None = "default"; `epochs` overrides stage epochs ({"1": 50}); `*_overrides` override preset fields
    (None values ignored). With `resume`, configuration comes from RUN_DIR/checkpoint.pt and the run continues
    where it stopped (a message names any setting asked for that differs from the run's own); stages already
    completed are skipped.
    """
    reporter = reporter or Reporter()
    run_dir = Path(run_dir)
    stages = [s for s in STAGES if s in set(stages)]
    if mode not in MODES:
        raise FormatError(None, f"unknown mode {mode!r} (dlord or lord)")
    if (train_overrides or {}).get("class_input") not in (None, *CLASS_INPUTS):
        raise FormatError(None, f"unknown class input {train_overrides['class_input']!r} (clip or tpose)")
    if (train_overrides or {}).get("class_kind") not in (None, *CLASS_KINDS):
        raise FormatError(None, f"unknown class kind {train_overrides['class_kind']!r} ({', '.join(CLASS_KINDS)})")
    torch_device = resolve_device(device)
    ckpt_path = run_dir / CHECKPOINT
    payload = None
    if resume and ckpt_path.exists():
        payload = load_checkpoint(ckpt_path)
        state = RunState.from_meta(json.loads(payload["meta_json"]))
        if state.cache is not None and state.cache != (now := cache_identity(cache)):
            was = f"{state.cache['clips']} clips, {state.cache['joints']} joints, {state.cache['classes']} classes"
            raise FormatError(cache_path, f"not the cache the run in {run_dir} was trained on ({was}; this one: "
                                          f"{now['clips']} clips, {now['joints']} joints, {now['classes']} classes): "
                                          "resume it with that cache, or train into another folder")
        reporter.message(f"resuming: stages done {state.completed or 'none'}, "
                         f"stage {state.stage or '-'} at epoch {state.epoch}")
        if epochs and any(int(state.train_cfg.epochs[s]) != int(n) for s, n in epochs.items()):
            kept = ",".join(f"{s}={int(state.train_cfg.epochs[s])}" for s in STAGES)
            reporter.message(f"--epochs is not applied to a resumed run: it keeps its own schedule ({kept}; its "
                             "learning rates were planned for it); train into another folder for another one")
        ignored = _not_the_runs(state, preset, model_overrides, train_overrides)
        if ignored:
            reporter.message(f"not applied to a resumed run, which keeps its own settings: {', '.join(ignored)}; "
                             "train into another folder for other ones")
    else:
        if ckpt_path.exists():
            raise FormatError(run_dir, "already holds a training run; pass --resume to continue it or choose "
                                       "another folder")
        preset = preset or "default"
        model_cfg, train_cfg = get_preset(preset)
        model_cfg = with_overrides(model_cfg, **(model_overrides or {}))
        train_cfg = with_overrides(train_cfg, **(train_overrides or {}))
        if epochs:
            train_cfg = with_overrides(train_cfg, epochs={**train_cfg.epochs, **epochs})
        if train_cfg.class_kind == "auto":  # the bundle says what its class is, whatever the cache was called
            train_cfg = with_overrides(train_cfg,
                                       class_kind="person" if cache.layout in IDENTITY_LAYOUTS else "style")
        frames = cache.positions.shape[1]
        model_cfg = with_overrides(model_cfg, frames=frames, base_frames=frames // 4,
                                   au_dim=0 if mode == "lord" else None)
        state = RunState(model_cfg, train_cfg, mode, seed, preset, cache=cache_identity(cache))
    if stages and stages[0] != "1" and "1" not in state.completed:
        raise FormatError(run_dir, f"stage {stages[0]} needs a finished stage 1: run it first (or --resume a run "
                                   "that has one)")
    trainer = Trainer(cache, run_dir, state, torch_device, reporter, cache_path)
    if trainer.main:
        run_dir.mkdir(parents=True, exist_ok=True)
        _write_log(run_dir, state.log)
    optimizer_state = None
    if payload is not None:
        try:
            trainer.model.load_state_dict(payload["model"])
        except RuntimeError:  # a checkpoint of an older dlord, which did not record its cache
            raise FormatError(ckpt_path, f"its weights do not fit a model of {cache_path or 'this cache'}: was the "
                                         "run trained on another cache? Resume it with that one") from None
        if trainer.critic is not None and "critic" in payload:
            trainer.critic.load(payload["critic"])
        optimizer_state = payload["optimizer"] or None
    for stage in stages:
        if stage in state.completed:
            continue
        if stage == "2b" and trainer.lord:
            reporter.message("LORD mode has no AU codes: stage 2b skipped")
            continue
        trainer.run_stage(stage, optimizer_state if state.stage == stage else None)
        optimizer_state = None
    return trainer


def train(cache: Cache, run_dir, *, half: bool = False, **options) -> Path | None:
    """`fit`, then write RUN_DIR/model.dlord (rank 0); returns its path (None on other ranks).

    `half` stores the bundle's weights as float16; `options` are those of `fit`.
    """
    trainer = fit(cache, run_dir, **options)
    return write_bundle(trainer, cache, run_dir, half=half) if trainer.main else None


def _content_datasets(data: TrainingData, cache: Cache) -> dict:
    """Per content name that had rows of its own per dataset, the dataset whose row the bundle keeps (home) and
    the others."""
    labels = data.content_labels.cpu()
    dataset_of = {int(r): cache.datasets[int(data.clip_index[int(torch.nonzero(labels == r)[0])])]
                  for r in torch.unique(labels)}
    split = {}
    for r in range(len(cache.content_names), data.n_contents):
        name = cache.content_names[int(data.content_rows[r])]
        entry = split.setdefault(name, {"home": dataset_of[int(data.content_rows[r])], "others": []})
        entry["others"].append(dataset_of[r])
    return split


def write_bundle(trainer: Trainer, cache: Cache, run_dir, *, half: bool = False) -> Path:
    """RUN_DIR/model.dlord from a fitted trainer: weights, the run's summary and, after stage 2a, the read-outs
    of `calibrate` (smoothing, duration, body). A run with dataset codes has them folded into its class table first,
    and one with dataset contents keeps each content name's home row (`fold_domains`, `fold_contents`, in the
    trainer's model itself: the bundle's tables are the only ones inference knows)."""
    from .bundle import save_bundle
    from .calibrate import calibrate

    state = trainer.state
    summary = {"completed": state.completed, "epochs": {s: int(state.train_cfg.epochs[s]) for s in state.completed},
               "seconds": state.seconds, "final": {r["stage"]: r for r in state.log}, "preset": state.preset,
               "seed": state.seed, "world_size": trainer.world, "threads": torch.get_num_threads()}
    if trainer.model.tables.domain_codes is not None:
        home = trainer.data.home_domains()
        trainer.model.tables.fold_domains(home)
        summary["datasets"] = {"names": trainer.data.domain_names,
                               "class_home": {cache.class_names[c]: trainer.data.domain_names[int(d)]
                                              for c, d in enumerate(home)
                                              if (trainer.data.class_labels == c).any()}}
    if trainer.data.n_contents > len(cache.content_names) and not trainer.lord:
        summary["content_datasets"] = _content_datasets(trainer.data, cache)
        trainer.model.tables.fold_contents(len(cache.content_names))
    read_outs = {"duration": None, "body": None}
    if "2a" in state.completed:
        read_outs = calibrate(trainer, cache)
        summary["smoothing"] = read_outs["smoothing"]
    bundle = Path(run_dir) / BUNDLE
    save_bundle(bundle, trainer.model, state.model_cfg, cache, trainer.data, mode=state.mode,
                train_cfg=state.train_cfg, summary=summary, half=half, duration=read_outs["duration"],
                body=read_outs["body"])
    return bundle
