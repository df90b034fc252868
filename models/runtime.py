"""Inference backends behind `Engine`: the networks' forward pass in numpy (no torch import, the fast start-up of
`dlord stylize`) or the torch modules (CUDA, and the reference the numpy pass is tested against).

The numpy pass is the maths of models/networks.py and models/representation.py written frame-major ([N, T, C], the
memory order the torch modules use too), reading the bundle's state dict by the same names; tests/test_runtime.py
holds it to the torch modules' outputs. AU samples draw their normal noise with `TorchRandn`, a replica of torch's
CPU generator (mt19937 and its two normal kernels), so a seed gives the same samples in both backends.

Choice (--runtime or $DLORD_RUNTIME): "auto" (default) = numpy unless --device cuda, "numpy", or "torch" (whose
--device auto takes CUDA when present). This module imports neither torch nor the bundle code at the top, so the
command line can name RUNTIMES cheaply.
"""
from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

import numpy as np

from dlord.formats.body.geometry import root_joint
from dlord.formats.errors import FormatError

if TYPE_CHECKING:
    from .bundle import Bundle

RUNTIMES = ("auto", "numpy", "torch")
CHUNK = 32  # clips per pass, on one BLAS thread: no thread hand-offs (on 2 busy cores, 128 clips: decode 0.50 s in
            # chunks of 8 on one thread vs 0.94 s in one pass on 2 BLAS threads, encode 0.37 vs 0.95 s); on one
            # thread, the built-in model per clip: decode 1.66 / 1.41 / 1.34 / 1.31 ms in chunks of 8 / 16 / 32 / 64,
            # encode 1.38 / 1.21 / 1.24 / 1.24 ms
SLOPE = np.float32(0.2)  # networks.SLOPE


def choose_runtime(choice: str | None, device: str) -> str:
    """"numpy" or "torch" for the runtime `choice` (None: $DLORD_RUNTIME, else auto) on `device`."""
    choice = choice or os.environ.get("DLORD_RUNTIME") or "auto"
    if choice not in RUNTIMES:
        raise FormatError(None, f"DLORD_RUNTIME={choice}: choose from {', '.join(RUNTIMES)}")
    if choice == "numpy" and device == "cuda":
        raise FormatError(None, "--device cuda needs the torch runtime (DLORD_RUNTIME=torch or auto)")
    if choice == "auto":
        return "torch" if device == "cuda" else "numpy"
    return choice


class TorchBackend:
    """The torch modules on `device` ("auto", "cpu" or "cuda")."""

    name = "torch"

    def __init__(self, bundle: "Bundle", device: str = "cpu", threads: str | int | None = None):
        from .device import resolve_device, set_threads

        if threads is not None:
            set_threads(threads)
        self.bundle, self.device = bundle, resolve_device(device)
        bundle.model.to(self.device)

    def encode(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        import torch

        c, e, a = self.bundle.encode(torch.from_numpy(np.ascontiguousarray(x, np.float32)).to(self.device))
        return c.cpu().numpy(), e.cpu().numpy(), a.cpu().numpy()

    def decode(self, c: np.ndarray, e: np.ndarray, a: np.ndarray) -> np.ndarray:
        return self.bundle.decode(c, e, a).cpu().numpy()

    def sample_au(self, n: int, seed: int) -> np.ndarray:
        import torch

        return self.bundle.sample_au(n, generator=torch.Generator().manual_seed(int(seed))).cpu().numpy()


class NumpyBackend:
    """The forward pass of encoders, generator, coder and AU-VAE decoder in numpy, from the bundle's weights."""

    name = "numpy"

    def __init__(self, bundle: "Bundle"):
        self.bundle, self.cfg, self.w = bundle, bundle.config, bundle.weights
        self.n_joints = len(bundle.joint_names)
        self.root = root_joint(bundle.parents)  # as DLordModel's coder
        needed = ["generator.decoder.fc1.weight", "generator.decoder.out.weight", "generator.mlp.net.0.weight"]
        if bundle.has_encoders:
            needed += ["encoders.input_mean", "encoders.class_enc.fcs.5.weight"]
        if self.cfg.representation == "trajectory":
            needed += ["coder.mean", "coder.std", "coder.start"]
        missing = [k for k in needed if k not in self.w]
        if missing:
            raise FormatError(bundle.path, f"damaged dlord model bundle (missing weights {', '.join(missing)})")
        self._kernels: dict[str, np.ndarray] = {}
        self._blas = None

    def _chunked(self, forward, *arrays: np.ndarray):
        """`forward` over CHUNK clips at a time on one BLAS thread (threadpoolctl, a scikit-learn dependency),
        its outputs (one array or a tuple of them) concatenated."""
        if self._blas is None:
            from threadpoolctl import ThreadpoolController

            self._blas = ThreadpoolController()
        with self._blas.limit(limits=1, user_api="blas"):
            parts = [forward(*(a[i:i + CHUNK] for a in arrays)) for i in range(0, len(arrays[0]), CHUNK)]
        if isinstance(parts[0], tuple):
            return tuple(np.concatenate(p) for p in zip(*parts))
        return np.concatenate(parts)

    # ------------------------------------------------------------------ layers
    def _linear(self, name: str, x: np.ndarray) -> np.ndarray:
        return x @ self.w[f"{name}.weight"].T + self.w[f"{name}.bias"]

    def _conv(self, name: str, x: np.ndarray, stride: int, padding: int) -> np.ndarray:
        """TemporalConv on frame-major [N, T, C] -> [N, T', C_out]: windows of the padded frames times the kernel."""
        kernel = self._kernels.get(name)
        if kernel is None:  # [O, C, 1, k] -> [k*C, O], the row order of a window's frames
            weight = self.w[f"{name}.weight"][:, :, 0, :]
            kernel = self._kernels[name] = np.ascontiguousarray(weight.transpose(2, 1, 0).reshape(-1, len(weight)))
        k = kernel.shape[0] // x.shape[2]
        padded = np.pad(x, ((0, 0), (padding, padding), (0, 0)))
        windows = np.lib.stride_tricks.sliding_window_view(padded, k, axis=1)[:, ::stride]   # [N, T', C, k]
        n, t = windows.shape[:2]
        out = windows.transpose(0, 1, 3, 2).reshape(n * t, -1) @ kernel          # copies frames, channels inner
        out += self.w[f"{name}.bias"]
        return out.reshape(n, t, -1)

    def _conv_doubled(self, name: str, x: np.ndarray) -> np.ndarray:
        """`_conv` (kernel 5, padding 2) of x's frames each repeated twice (nearest upsampling), [N, T, C] ->
        [N, 2T, O], without repeating them: an even output frame 2i sees frames i-1, i-1, i, i, i+1 of x and an
        odd one i-1, i, i, i+1, i+1, so both are a kernel of 3 frames over x (summed taps), one product for the
        pair (6/10 of the products of the repeated frames)."""
        kernel = self._kernels.get(f"{name}:doubled")
        if kernel is None:  # [O, C, 1, 5] -> taps [5, C, O] -> [3*C, 2*O]: (frames i-1, i, i+1) x (even, odd)
            taps = self.w[f"{name}.weight"][:, :, 0, :].transpose(2, 1, 0)
            even = np.stack([taps[0] + taps[1], taps[2] + taps[3], taps[4]])
            odd = np.stack([taps[0], taps[1] + taps[2], taps[3] + taps[4]])
            kernel = self._kernels[f"{name}:doubled"] = np.ascontiguousarray(
                np.concatenate([even, odd], axis=2).reshape(3 * taps.shape[1], -1))
        padded = np.pad(x, ((0, 0), (1, 1), (0, 0)))
        windows = np.lib.stride_tricks.sliding_window_view(padded, 3, axis=1)   # [N, T, C, 3]
        n, t = windows.shape[:2]
        out = windows.transpose(0, 1, 3, 2).reshape(n * t, -1) @ kernel           # [N*T, 2*O]: even | odd
        out = out.reshape(n, 2 * t, -1)                                         # frames 2i, 2i+1 in turn
        out += self.w[f"{name}.bias"]
        return out

    @staticmethod
    def _leaky(x: np.ndarray) -> np.ndarray:
        return np.maximum(x, x * SLOPE)  # = LeakyReLU for a slope below 1

    @staticmethod
    def _adain(x: np.ndarray, scale: np.ndarray, bias: np.ndarray, eps: float = 1e-5) -> np.ndarray:
        centred = x - x.mean(1, keepdims=True)
        a = (1.0 + scale[:, None]) / np.sqrt((centred * centred).mean(1, keepdims=True) + np.float32(eps))
        return centred * a + bias[:, None]

    # ---------------------------------------------------------------- networks
    def _generator(self, c: np.ndarray, e: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Generator: codes -> features [N, T, J*3]."""
        h = c
        for k in range(self.cfg.mlp_layers):
            h = self._linear(f"generator.mlp.net.{2 * k}", h)
            h = self._leaky(h) if k < self.cfg.mlp_layers - 1 else h
        width = self.cfg.decoder_in
        params = h.reshape(len(c), -1, width)                                  # scale_0, bias_0, scale_1, ...
        z = np.concatenate([e, a], axis=1) if a.shape[1] else e
        h = self._leaky(self._linear("generator.decoder.fc1", z))
        h = self._leaky(self._linear("generator.decoder.fc2", h)).reshape(len(z), self.cfg.base_frames, width)
        pad = self.cfg.res_kernel // 2
        for k in range(self.cfg.res_blocks):
            s1, b1, s2, b2 = (params[:, 4 * k + j] for j in range(4))
            block = f"generator.decoder.blocks.{k}"
            r = self._leaky(self._adain(self._conv(f"{block}.conv1", h, 1, pad), s1, b1))
            h = h + self._adain(self._conv(f"{block}.conv2", r, 1, pad), s2, b2)
        for up in ("up1", "up2"):  # (torch: nearest interpolation to twice the frames, then a conv of kernel 5)
            h = self._leaky(self._conv_doubled(f"generator.decoder.{up}", h))
        out = self._conv("generator.decoder.out", h, 1, 3)
        return np.tanh(out) if self.cfg.representation == "positions" else out

    def _encoder(self, name: str, x: np.ndarray) -> np.ndarray:
        """Encoder: standardized features [N, T, J*3] -> code [N, latent]."""
        h = x
        for k in range(len(self.cfg.encoder_channels)):
            h = self._leaky(self._conv(f"{name}.convs.{2 * k}", h, *((1, 3) if k == 0 else (2, 1))))
        h = h.transpose(0, 2, 1).reshape(len(x), -1)                           # Flatten of [N, C, 1, T']
        h = self._leaky(self._linear(f"{name}.fcs.1", h))
        h = self._leaky(self._linear(f"{name}.fcs.3", h))
        return self._linear(f"{name}.fcs.5", h)

    def _standardize(self, features: np.ndarray) -> np.ndarray:
        return (features - self.w["encoders.input_mean"][:, 0]) / self.w["encoders.input_std"][:, 0]

    # ------------------------------------------------------------------- coder
    def _to_features(self, positions: np.ndarray) -> np.ndarray:
        """MotionCoder.encode: [N, T, J, 3] -> [N, T, J*3]."""
        n, t = positions.shape[:2]
        if self.cfg.representation == "positions":
            return positions.reshape(n, t, -1)
        root = positions[:, :, self.root]                                      # [N, T, 3]
        rel = positions - root[:, :, None]
        start = np.broadcast_to(self.w["coder.start"][:, 0], (n, 1, 2))
        previous = np.concatenate([start, root[:, :-1, :2]], axis=1)
        rel[:, :, self.root] = np.concatenate([root[..., :2] - previous, root[..., 2:]], axis=-1)
        return (rel.reshape(n, t, -1) - self.w["coder.mean"][:, 0]) / self.w["coder.std"][:, 0]

    def _to_positions(self, features: np.ndarray) -> np.ndarray:
        """MotionCoder.decode: [N, T, J*3] -> [N, T, J, 3]."""
        n, t = features.shape[:2]
        if self.cfg.representation == "positions":
            return features.reshape(n, t, self.n_joints, 3)
        raw = (features * self.w["coder.std"][:, 0] + self.w["coder.mean"][:, 0]).reshape(n, t, self.n_joints, 3)
        code = raw[:, :, self.root]
        root = np.concatenate([self.w["coder.start"][:, 0] + np.cumsum(code[..., :2], axis=1), code[..., 2:]], -1)
        raw[:, :, self.root] = 0.0
        return raw + root[:, :, None]

    # --------------------------------------------------------------- interface
    def encode(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Normalized clips [N, T, J, 3] -> class, content, AU codes (Bundle.encode)."""
        self.bundle.check_clips(x.shape)
        return self._chunked(self._encode, np.asarray(x, np.float32))

    def _encode(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        features = self._standardize(self._to_features(x))
        c = self._encoder("encoders.class_enc", features)
        e = self._encoder("encoders.content_enc", features)
        a = self._encoder("encoders.au_enc", features) if self.cfg.au_dim else np.zeros((len(x), 0), np.float32)
        if self.bundle.class_from_tpose:
            poses = np.asarray(self.bundle.tpose_clips(x), np.float32)
            c = self._encoder("encoders.class_enc", self._standardize(self._to_features(poses)))
        return c, e, a

    def decode(self, c: np.ndarray, e: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Codes -> normalized clips [N, T, J, 3] (Bundle.decode)."""
        return self._chunked(lambda *codes: self._to_positions(self._generator(*codes)),
                             *(np.asarray(v, np.float32) for v in (c, e, a)))

    def sample_au(self, n: int, seed: int) -> np.ndarray:
        """Bundle.sample_au with a torch generator seeded `seed`: z, then the decoder noise, from one stream."""
        if not self.bundle.has_vae:
            raise ValueError("this bundle has no trained AU-VAE (stage 2b; LORD mode has none)")
        rng = TorchRandn(seed)
        z = rng.randn(n * self.cfg.vae_latent).reshape(n, -1)
        noise = rng.randn(n * self.cfg.au_dim).reshape(n, -1)
        x = self._linear("vae.dec.2", self._leaky(self._linear("vae.dec.0", z)))
        x = x + noise * np.exp(np.float32(0.5) * self.w["vae.out_logvar"])
        return (x * self.w["vae.code_std"] + self.w["vae.code_mean"]).astype(np.float32)


def make_backend(bundle: "Bundle", device: str = "cpu", runtime: str | None = None, threads: str | int | None = None):
    """The backend `choose_runtime` picks for this bundle on `device` (`threads`: torch's, for the torch one)."""
    if choose_runtime(runtime, device) == "torch":
        return TorchBackend(bundle, device, threads)
    return NumpyBackend(bundle)


class TorchRandn:
    """`torch.randn(n, generator=torch.Generator().manual_seed(seed))`, call after call, in numpy: torch's CPU
    mt19937 (numpy's legacy MT19937 seeded the same way), its 16-wide Box-Muller fill for n >= 16 and its scalar
    double-precision Box-Muller (with the cached second value) below. Equal to torch's to float32 rounding."""

    def __init__(self, seed: int):
        self.engine = np.random.RandomState(int(seed) & 0xFFFFFFFF)
        self.cached: float | None = None

    def _words(self, n: int) -> np.ndarray:
        return self.engine.randint(0, 2 ** 32, size=n, dtype=np.uint64)

    def _floats(self, n: int) -> np.ndarray:
        """uniform_real_distribution<float>: 24 random bits of one 32-bit word."""
        return (self._words(n) & np.uint64(0xFFFFFF)).astype(np.float32) * np.float32(2.0 ** -24)

    def _double(self) -> float:
        """uniform_real_distribution<double>: 53 bits of a 64-bit draw made of two words (high first)."""
        high, low = (int(w) for w in self._words(2))
        return (((high << 32) | low) & ((1 << 53) - 1)) * 2.0 ** -53

    @staticmethod
    def _fill16(u: np.ndarray) -> np.ndarray:
        radius = np.sqrt(np.float32(-2.0) * np.log(np.float32(1.0) - u[:8]))
        theta = np.float32(2.0 * math.pi) * u[8:]
        return np.concatenate([radius * np.cos(theta), radius * np.sin(theta)])

    def randn(self, n: int) -> np.ndarray:
        if n >= 16:
            data = self._floats(n)
            for i in range(0, n - 15, 16):
                data[i:i + 16] = self._fill16(data[i:i + 16])
            if n % 16:  # torch redraws the last 16 values
                data[n - 16:] = self._fill16(self._floats(16))
            return data
        out = np.empty(n, np.float32)
        for i in range(n):
            if self.cached is not None:
                out[i], self.cached = self.cached, None
                continue
            u1, u2 = self._double(), self._double()
            radius, theta = math.sqrt(-2.0 * math.log1p(-u2)), 2.0 * math.pi * u1
            out[i], self.cached = radius * math.cos(theta), radius * math.sin(theta)
        return out
