"""The D-LORD networks (paper appendix): class MLP + AdaIN decoder, three 1D-conv encoders, the AU-VAE; and the
realism discriminator of stage 2a's adversarial term (not in the paper; training only, never in a bundle).

Motion tensors at the networks' boundary are [N, J*3, T] (the Conv1d shape) stored frame-major, i.e. as a transposed
view of the cache layout [N, T, J*3]: `to_channels` / `from_channels` are views, not copies. Inside, every temporal
convolution is a Conv2d with a (1, k) kernel on [N, C, 1, T] in torch.channels_last memory format, which is the same
frame-major memory: on CPU oneDNN runs these convolutions ~1.3-1.5x faster than Conv1d's channel-major layout
(benchmarks/bench_train.py). The maths is exactly a Conv1d's. Generator and encoders work in the feature space of
`DLordModel.coder` (models/representation.py): the normalized positions themselves in the paper's representation.
"""
from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from .config import ModelConfig
from .representation import MotionCoder

SLOPE = 0.2  # LeakyReLU negative slope (as in LORD)


def to_channels(positions: torch.Tensor) -> torch.Tensor:
    """[N, T, J, 3] -> [N, J*3, T], frame-major (a view of contiguous frames)."""
    n, t = positions.shape[:2]
    return positions.reshape(n, t, -1).transpose(1, 2)


def from_channels(x: torch.Tensor, n_joints: int) -> torch.Tensor:
    """[N, J*3, T] -> [N, T, J, 3] (a view when `x` is frame-major)."""
    n, _, t = x.shape
    return x.transpose(1, 2).reshape(n, t, n_joints, 3)


def _planar(x: torch.Tensor) -> torch.Tensor:
    """[N, C, T] -> [N, C, 1, T] channels_last (free when `x` is frame-major)."""
    return x.unsqueeze(2).contiguous(memory_format=torch.channels_last)


class TemporalConv(nn.Conv2d):
    """Conv1d(in, out, k, stride, padding) computed as a (1, k) Conv2d on [N, C, 1, T] channels_last tensors."""

    def __init__(self, cin: int, cout: int, kernel: int, stride: int = 1, padding: int = 0):
        super().__init__(cin, cout, (1, kernel), (1, stride), (0, padding))
        self.weight.data = self.weight.data.contiguous(memory_format=torch.channels_last)


def adain(x: torch.Tensor, scale: torch.Tensor, bias: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """Instance-normalize each channel over time, then apply a per-clip affine map: d * a + bias with d = x - mean,
    a = (1 + scale) / std. `1 + scale` so that a freshly initialised MLP leaves the features' scale alone.

    Two plain means instead of torch.var_mean: on CPU var_mean is ~20x slower for these shapes (3.5 vs 0.17 ms).
    """
    dims = tuple(range(2, x.ndim))                       # time (and the unit height of [N, C, 1, T])
    shape = scale.shape + (1,) * len(dims)
    centred = x - x.mean(dims, keepdim=True)
    a = (1.0 + scale.view(shape)) * torch.rsqrt(centred.pow(2).mean(dims, keepdim=True) + eps)
    return torch.addcmul(bias.view(shape), centred, a)


class ResBlock(nn.Module):
    """Two convolutions with AdaIN and LeakyReLU, plus the identity path (paper Fig. 7)."""

    def __init__(self, channels: int, kernel: int):
        super().__init__()
        self.conv1 = TemporalConv(channels, channels, kernel, padding=kernel // 2)
        self.conv2 = TemporalConv(channels, channels, kernel, padding=kernel // 2)

    def forward(self, x, params):
        s1, b1, s2, b2 = params
        h = F.leaky_relu(adain(self.conv1(x), s1, b1), SLOPE)
        return x + adain(self.conv2(h), s2, b2)


class ClassMLP(nn.Module):
    """Class code -> the scale and bias of every AdaIN layer."""

    def __init__(self, cfg: ModelConfig, n_adain: int, channels: int):
        super().__init__()
        layers, width = [], cfg.class_dim
        for _ in range(cfg.mlp_layers - 1):
            layers += [nn.Linear(width, cfg.mlp_hidden), nn.LeakyReLU(SLOPE)]
            width = cfg.mlp_hidden
        layers.append(nn.Linear(width, 2 * n_adain * channels))
        self.net = nn.Sequential(*layers)
        self.n_adain, self.channels = n_adain, channels

    def forward(self, class_code):
        # [N, n_adain, 2, C] -> tuple of n_adain * 2 tensors [N, C]: scale_0, bias_0, scale_1, ...
        return self.net(class_code).view(-1, self.n_adain * 2, self.channels).unbind(1)


class Decoder(nn.Module):
    """(content ++ AU) -> FC -> FC -> Id x 64 frames -> AdaIN res blocks -> 2 x (upsample, conv) -> conv -> tanh."""

    def __init__(self, cfg: ModelConfig, n_joints: int):
        super().__init__()
        width = cfg.decoder_in
        if cfg.frames != cfg.base_frames * 4:
            raise ValueError(f"frames ({cfg.frames}) must be 4 x base_frames ({cfg.base_frames})")
        self.width, self.base_frames = width, cfg.base_frames
        self.fc1 = nn.Linear(width, width * cfg.fc_mult)
        self.fc2 = nn.Linear(width * cfg.fc_mult, width * cfg.base_frames)
        self.blocks = nn.ModuleList(ResBlock(width, cfg.res_kernel) for _ in range(cfg.res_blocks))
        self.up1 = TemporalConv(width, width, 5, padding=2)
        self.up2 = TemporalConv(width, width, 5, padding=2)
        self.out = TemporalConv(width, n_joints * 3, 7, padding=3)
        self.squash = cfg.representation == "positions"  # tanh for [0, 1] positions; standardized codes are unbounded

    @property
    def n_adain(self) -> int:
        return 2 * len(self.blocks)

    def forward(self, z, adain_params):
        """-> [N, J*3, T] frame-major. The FC output is read frame-major, [N, base_frames, Id] (a fixed
        permutation of the FC's output units, so the same layer as the paper's reshape to Id x 64)."""
        h = F.leaky_relu(self.fc1(z), SLOPE)
        h = F.leaky_relu(self.fc2(h), SLOPE).view(-1, self.base_frames, self.width).transpose(1, 2)
        h = _planar(h)
        for k, block in enumerate(self.blocks):
            h = block(h, adain_params[4 * k: 4 * k + 4])
        h = F.leaky_relu(self.up1(F.interpolate(h, scale_factor=(1, 2), mode="nearest")), SLOPE)
        h = F.leaky_relu(self.up2(F.interpolate(h, scale_factor=(1, 2), mode="nearest")), SLOPE)
        out = self.out(h).squeeze(2)
        return torch.tanh(out) if self.squash else out


class Generator(nn.Module):
    """G(class, content, AU) -> motion [N, J*3, T]: the class code drives the AdaIN layers via the MLP."""

    def __init__(self, cfg: ModelConfig, n_joints: int):
        super().__init__()
        self.decoder = Decoder(cfg, n_joints)
        self.mlp = ClassMLP(cfg, self.decoder.n_adain, self.decoder.width)

    def forward(self, class_code, content_code, au_code):
        z = torch.cat([content_code, au_code], dim=1) if au_code.shape[1] else content_code
        return self.decoder(z, self.mlp(class_code))


def conv_stack(width: int, channels: tuple[int, ...], wrap=None) -> tuple[nn.Sequential, int]:
    """(Conv k7, then Conv k4/s2 for every further width (T -> T / 2 each), each with a LeakyReLU; the last width):
    the encoders' and the discriminator's temporal layers. `wrap`: applied to each convolution (spectral norm)."""
    layers = []
    for k, out in enumerate(channels):
        conv = TemporalConv(width, out, 7, 1, 3) if k == 0 else TemporalConv(width, out, 4, 2, 1)
        layers += [wrap(conv) if wrap is not None else conv, nn.LeakyReLU(SLOPE)]
        width = out
    return nn.Sequential(*layers), width


class Encoder(nn.Module):
    """Motion [N, J*3, T] -> code [N, latent]: Conv k7, five Conv k4/s2 (T -> T/32), FC, FC, FC."""

    def __init__(self, cfg: ModelConfig, n_joints: int, latent: int):
        super().__init__()
        self.convs, width = conv_stack(n_joints * 3, cfg.encoder_channels)
        frames = cfg.frames // 2 ** (len(cfg.encoder_channels) - 1)
        self.fcs = nn.Sequential(
            nn.Flatten(), nn.Linear(width * frames, cfg.encoder_fc), nn.LeakyReLU(SLOPE),
            nn.Linear(cfg.encoder_fc, cfg.encoder_fc), nn.LeakyReLU(SLOPE), nn.Linear(cfg.encoder_fc, latent),
        )

    def forward(self, x):
        """[N, J*3, T] -> [N, latent]."""
        return self.fcs(self.convs(_planar(x)))


class Encoders(nn.Module):
    """E_c, E_e, E_a. In LORD mode (au_dim 0) there is no AU encoder and `au` returns an empty code.

    Inputs are standardized per channel (joint axis) with the training clips' mean / std (buffers, set before
    stage 2a). In [0, 1] units the body fills a sliver of the range (DESIGN.md §10), so raw clips differ by
    ~0.01 and the encoders sat on the mean code for most of stage 2a (measured on the Bandai fixture: content
    distance ratio 0.96 after 200 epochs raw, far below with standardized input).
    """

    def __init__(self, cfg: ModelConfig, n_joints: int):
        super().__init__()
        self.class_enc = Encoder(cfg, n_joints, cfg.class_dim)
        self.content_enc = Encoder(cfg, n_joints, cfg.content_dim)
        self.au_enc = Encoder(cfg, n_joints, cfg.au_dim) if cfg.au_dim else None
        self.au_dim = cfg.au_dim
        self.register_buffer("input_mean", torch.zeros(n_joints * 3, 1))
        self.register_buffer("input_std", torch.ones(n_joints * 3, 1))

    def set_input_stats(self, x: torch.Tensor) -> None:
        """x: training clips [N, J*3, T]."""
        self.input_mean.copy_(x.mean((0, 2)).unsqueeze(1))
        self.input_std.copy_(x.std((0, 2)).clamp_min(1e-4).unsqueeze(1))

    def standardize(self, x: torch.Tensor) -> torch.Tensor:
        return (x - self.input_mean) / self.input_std

    def forward(self, x):
        x = self.standardize(x)
        au = self.au_enc(x) if self.au_enc is not None else x.new_zeros(x.shape[0], 0)
        return self.class_enc(x), self.content_enc(x), au


class Discriminator(nn.Module):
    """Realism judge of stage 2a's adversarial term: is a clip [N, J*3, T] a real clip of (class, content)?

    Conv k7, four Conv k4/s2 (T -> T/16), a mean over time; the score is a linear read-out plus projections onto
    a class and a content embedding (a projection discriminator, Miyato & Koyama 2018), so a clip must look like
    real motion of that cell, not just real motion. Spectral norm on every layer keeps the game stable.
    Reads the encoders' standardized input, so its scale is the same for every representation.
    """

    def __init__(self, cfg: ModelConfig, n_joints: int, n_classes: int, n_contents: int):
        super().__init__()
        sn = nn.utils.parametrizations.spectral_norm
        self.convs, width = conv_stack(n_joints * 3, cfg.encoder_channels[:5], sn)
        self.score = sn(nn.Linear(width, 1))
        self.class_embed = sn(nn.Embedding(n_classes, width))
        self.content_embed = sn(nn.Embedding(n_contents, width))

    def forward(self, x, class_label, content_label):
        """Standardized clips [N, J*3, T] and their labels -> realism scores [N]."""
        h = self.convs(_planar(x)).mean((2, 3))
        cell = self.class_embed(class_label) + self.content_embed(content_label)
        return self.score(h).squeeze(1) + (h * cell).sum(1)


class AUVAE(nn.Module):
    """VAE on AU codes: 16 -> 8 -> (mu, log var) 2 ; z -> 8 -> 16.

    Codes are standardized with the training codes' mean / std (buffers, set before stage 2b) and the decoder has
    a learned per-dimension log variance, so the negative ELBO is scale-free: without it a fixed unit variance on
    codes of size ~0.1 makes the KL term win and the posterior collapses (DESIGN.md §10).
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        dim = cfg.au_dim
        self.enc = nn.Sequential(nn.Linear(dim, cfg.vae_hidden), nn.LeakyReLU(SLOPE))
        self.mu = nn.Linear(cfg.vae_hidden, cfg.vae_latent)
        self.logvar = nn.Linear(cfg.vae_hidden, cfg.vae_latent)
        self.dec = nn.Sequential(nn.Linear(cfg.vae_latent, cfg.vae_hidden), nn.LeakyReLU(SLOPE),
                                 nn.Linear(cfg.vae_hidden, dim))
        self.out_logvar = nn.Parameter(torch.zeros(dim))
        self.register_buffer("code_mean", torch.zeros(dim))
        self.register_buffer("code_std", torch.ones(dim))
        self.latent = cfg.vae_latent

    def set_code_stats(self, codes: torch.Tensor) -> None:
        self.code_mean.copy_(codes.mean(0))
        self.code_std.copy_(codes.std(0).clamp_min(1e-6))

    def decode(self, z, noise=None):
        """Latent -> AU code: the decoder mean, plus `noise` [N, dim] ~ N(0, I) scaled by the learned std if given."""
        x = self.dec(z)
        if noise is not None:
            x = x + noise * torch.exp(0.5 * self.out_logvar)
        return x * self.code_std + self.code_mean

    def loss_terms(self, codes, noise):
        """(reconstruction NLL, KL) per code, averaged; `noise` ~ N(0, I) [N, latent] for reparameterization."""
        x = (codes - self.code_mean) / self.code_std
        h = self.enc(x)
        mu, logvar = self.mu(h), self.logvar(h)
        z = mu + torch.exp(0.5 * logvar) * noise
        recon = self.dec(z)
        nll = 0.5 * (((x - recon) ** 2) * torch.exp(-self.out_logvar) + self.out_logvar).sum(1)
        kl = 0.5 * (mu ** 2 + logvar.exp() - 1.0 - logvar).sum(1)
        return nll.mean(), kl.mean()


class LatentTables(nn.Module):
    """The stage-1 codes: one per class label, one per content label (per clip in LORD mode), one AU code per clip.

    Class / content rows start U(-0.05, 0.05) as in LORD. AU codes start N(eps_i, s^2) with a random mean
    eps_i ~ N(0, s^2), s = 0.05 (the paper's sigma = 1 is the noise added at every training forward pass).
    With several datasets (`n_domains` > 1) a clip's class code is its class's row plus its dataset's row (zero at
    the start): a style name shared by datasets keeps one row, and each dataset's own reading of the styles (other
    actors, studio, instructions) has a place of its own instead of blurring the shared row. Training only:
    `fold_domains` writes each class's code with its own dataset's row before a bundle is made.
    """

    def __init__(self, cfg: ModelConfig, n_classes: int, n_contents: int, n_clips: int, init_std: float = 0.05,
                 n_domains: int = 1):
        super().__init__()
        self.class_codes = nn.Parameter(torch.empty(n_classes, cfg.class_dim).uniform_(-0.05, 0.05))
        self.content_codes = nn.Parameter(torch.empty(n_contents, cfg.content_dim).uniform_(-0.05, 0.05))
        if cfg.au_dim:
            means = torch.randn(n_clips, 1) * init_std
            self.au_codes = nn.Parameter(means + torch.randn(n_clips, cfg.au_dim) * init_std)
        else:
            self.au_codes = None
        self.domain_codes = nn.Parameter(torch.zeros(n_domains, cfg.class_dim)) if n_domains > 1 else None

    def class_code(self, class_label: torch.Tensor, domain_label: torch.Tensor) -> torch.Tensor:
        """The class code of clips of these classes from these datasets."""
        code = self.class_codes[class_label]
        return code if self.domain_codes is None else code + self.domain_codes[domain_label]

    @torch.no_grad()
    def fold_domains(self, home: torch.Tensor) -> None:
        """Each class's row becomes its code in `home[class]` (the dataset most of its training clips came from,
        where it was learnt), and the dataset rows go: what a bundle stores and a style name stands for."""
        if self.domain_codes is not None:
            self.class_codes.add_(self.domain_codes[home.to(self.domain_codes.device)])
            self.domain_codes = None

    @torch.no_grad()
    def fold_contents(self, n_names: int) -> None:
        """Keep the first `n_names` content rows (each name's code in its home dataset, `rows_by_dataset`) and drop
        the rows other datasets had for a shared name: what a bundle stores and a content name stands for."""
        self.content_codes = nn.Parameter(self.content_codes[:n_names].clone())


class DLordModel(nn.Module):
    """Everything training optimizes and a bundle stores: generator, latent tables, encoders, AU-VAE, and the
    coder between normalized positions and what generator and encoders work on (`root`: the root joint's index)."""

    def __init__(self, cfg: ModelConfig, n_joints: int, n_classes: int, n_contents: int, n_clips: int,
                 root: int = 0, n_domains: int = 1):
        super().__init__()
        self.cfg, self.n_joints = cfg, n_joints
        self.coder = MotionCoder(cfg.representation, n_joints, root)
        self.generator = Generator(cfg, n_joints)
        self.tables = LatentTables(cfg, n_classes, n_contents, n_clips, n_domains=n_domains)
        self.encoders = Encoders(cfg, n_joints)
        self.vae = AUVAE(cfg) if cfg.au_dim else None
