"""Model widths and training schedules, as two named presets.

Every value below is quoted by the README; change them here only.

`paper` — the appendix of the D-LORD paper (TSMC 2024):
    class code 128, content code 128, AU code 16 (decoder input Id = 144);
    decoder FC 144 -> 2304 (Id*16) -> 9216 (Id*64), reshaped to 144 channels x 64 frames, 4 AdaIN residual
    blocks (two k3 convolutions each), x2 upsample + Conv k5 (144), x2 upsample + Conv k5 (144), Conv k7 (J*3), tanh;
    class MLP 128 -> 256 -> 256 -> 2 * 8 * 144 (a scale and a bias for each of the 8 AdaIN layers);
    encoders Conv k7 64, k4/s2 128, 256, 256, 256, 256 (256 -> 8 frames), FC 256, FC 256, FC latent;
    AU-VAE 16 -> 8 -> (mu, log var) 2 -> 8 -> 16;
    Adam betas (0.5, 0.999), lr 1e-4 for networks and latent tables (latent_lr_mult 1), constant schedule;
    batch 64 (the paper gives none; 64 reaches ~60 % model FLOPs utilisation on 2 CPU cores, 32 ~45 %);
    AU noise sigma 1, AU L2 lambda 0.001, skeleton weight 1, alpha1 = alpha2 = alpha3 = 10;
    VAE lr 1e-3 and KL weight 1 (the plain negative ELBO) for stage 2b (the paper gives no stage-2 schedule);
    checkpoints every 25 epochs;
    epochs: stage 1 500 (paper), stage 2a 300 and stage 2b 1000 (the paper gives none: 2a as long as
    DESIGN.md §10's reference run, 2b long enough for the tiny VAE to converge; it costs seconds).
`quick` — a narrow model that learns the 41-clip Xia subset in a few minutes on 2 CPU cores and makes a small bundle:
    class 64, content 64, AU 8 (Id = 72; decoder FC 72 -> 1152 -> 4608), class MLP hidden 128,
    encoders 32, 64, 128, 128, 128, 128 channels and FC 128; VAE 8 -> 8 -> 2 -> 8 -> 8;
    lr 1e-3 with latent_lr_mult 10 and cosine decay to 1 % (LORD's reference recipe), batch 8,
    epochs: stage 1 800, stage 2a 300, stage 2b 500. Other values as `paper`.
    Measured on the 41-clip Xia subset (33 train clips), 2 CPU cores: 194 s wall; stage-1 reconstruction
    967 -> 0.79 (batch 16 / 300 epochs: 1373 -> 10.2); fp16 bundle 14 MB.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace


@dataclass(frozen=True)
class ModelConfig:
    """Widths of every network. J (joints) and T (frames) come from the cache."""

    class_dim: int = 128
    content_dim: int = 128
    au_dim: int = 16
    mlp_hidden: int = 256
    mlp_layers: int = 3
    fc_mult: int = 16            # first decoder FC: Id -> Id * fc_mult
    base_frames: int = 64        # second decoder FC: -> Id * base_frames, reshaped to Id channels x base_frames
    res_blocks: int = 4
    res_kernel: int = 3
    encoder_channels: tuple[int, ...] = (64, 128, 256, 256, 256, 256)
    encoder_fc: int = 256
    vae_hidden: int = 8
    vae_latent: int = 2
    frames: int = 256
    representation: str = "positions"  # what the networks read and write (models/representation.py):
                                       # "positions" (the paper; tanh output) or "trajectory" (linear output)

    @property
    def decoder_in(self) -> int:
        """Id: width of the decoder input (content code ++ AU code)."""
        return self.content_dim + self.au_dim


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation schedule and loss weights."""

    epochs: dict = field(default_factory=lambda: {"1": 500, "2a": 300, "2b": 1000})
    batch_size: int = 64
    lr: float = 1e-4
    latent_lr_mult: float = 1.0
    betas: tuple[float, float] = (0.5, 0.999)
    cosine: bool = False          # cosine decay of every learning rate to cosine_floor x its start value
    cosine_floor: float = 0.01
    au_noise_std: float = 1.0     # sigma of the noise added to AU codes at every stage-1 forward pass
    au_l2: float = 1e-3           # lambda
    skeleton_weight: float = 1.0
    alpha_class: float = 10.0
    alpha_au: float = 10.0
    alpha_content: float = 10.0
    kl_weight: float = 1.0        # 1 = the plain negative ELBO
    tune_generator: bool = True   # stage 2a also trains the generator (the paper); False keeps stage 1's, so the
                                  # encoders must land on codes the stage-1 generator knows
    per_element: bool = False     # reconstruction as a mean over frames x channels instead of Eq. 1's sum, so a
                                  # standardized representation keeps the loss weights' balance (terms ~1)
    vae_lr: float = 1e-3          # stage 2b only: the VAE is tiny and sees n codes per epoch
    adversarial: float = 0.0      # weight of stage 2a's realism term (not in the paper; 0 = off): every step also
                                  # generates each clip's content with another class's clip as the class input, and
                                  # a discriminator conditioned on (class, content) labels scores it against real
                                  # clips (hinge loss); the generator and encoders are trained to pass it
    disc_lr: float = 2e-4         # the discriminator's Adam learning rate (betas as `betas`)
    checkpoint_every: int = 25    # epochs
    class_input: str = "clip"     # what E_c sees in stage 2a and inference: "clip", or "tpose" = a static clip of
                                  # the clip's body in its rest pose (the paper's LORD retargeting baseline)
    dataset_codes: bool = False   # a cache of several datasets: each dataset gets a class-code part of its own (its
                                  # own reading of a shared style name), folded into each class's home dataset for the
                                  # bundle; measured in docs/RESULTS.md (p): more style by one judge, smoother outputs,
                                  # twice the content FID of the shipped model, so off by default
    dataset_contents: bool = False  # a cache of several datasets: a content name shared by datasets (walk, run) gets
                                  # one content code per dataset, so one dataset's walks are not asked to share
                                  # another's code (other actors, speeds, takes); the bundle keeps each name's code
                                  # from its home dataset (most of its clips), so its vocabulary is the cache's;
                                  # measured in docs/RESULTS.md (w) over three seeds: style +0.01-0.03 by the three
                                  # judges, content FID 1.46x the recipe's, so off by default
    class_kind: str = "auto"      # what a class label is: "person" (retargeting: stylize's auto choices take the
                                  # style clip's body, B's AU, timing and residual transfer) or "style"; "auto" =
                                  # by the cache's layout (IDENTITY_LAYOUTS), resolved when training starts


IDENTITY_LAYOUTS = ("mhad", "rris")  # datasets whose class label is a person, not a style
CLASS_KINDS = ("auto", "style", "person")

PRESETS: dict[str, tuple[ModelConfig, TrainConfig]] = {
    "paper": (ModelConfig(), TrainConfig()),
    "quick": (
        ModelConfig(class_dim=64, content_dim=64, au_dim=8, mlp_hidden=128,
                    encoder_channels=(32, 64, 128, 128, 128, 128), encoder_fc=128),
        TrainConfig(epochs={"1": 800, "2a": 300, "2b": 500}, batch_size=8, lr=1e-3, latent_lr_mult=10.0,
                    cosine=True),
    ),
}

# `default` — the best measured recipe (docs/RESULTS.md, Bandai-Namco dataset-2 ablations and section (g)):
# `quick`'s widths and learning rates, the trajectory representation with a per-element reconstruction, AU noise
# sigma 0.5, batch 16, epochs 150 / 80 / 300, and stage 2a's realism term at weight 0.2 (content FID of the decoded
# outputs 47.4 -> 18.0, style +0.05 by two judges; 2909 s of epoch time for 977 clips on one CPU thread, 2 busy cores).
PRESETS["default"] = (
    replace(PRESETS["quick"][0], representation="trajectory"),
    replace(PRESETS["quick"][1], epochs={"1": 150, "2a": 80, "2b": 300}, batch_size=16, per_element=True,
            au_noise_std=0.5, adversarial=0.2),
)

STAGES = ("1", "2a", "2b")


def preset(name: str) -> tuple[ModelConfig, TrainConfig]:
    if name not in PRESETS:
        raise KeyError(f"unknown preset {name!r} (choose from {', '.join(PRESETS)})")
    return PRESETS[name]


def to_dict(config) -> dict:
    return asdict(config)


def from_dict(cls, data: dict):
    """Rebuild a config from `to_dict` output (lists back to tuples; unknown keys are an error)."""
    known = {f.name for f in fields(cls)}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields: {', '.join(sorted(unknown))}")
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    return cls(**values)


def with_overrides(config, **changes):
    """`replace` that ignores None values (CLI options left unset)."""
    return replace(config, **{k: v for k, v in changes.items() if v is not None})
