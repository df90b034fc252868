"""Loss terms of Eq. 1, 2, 3, 5 and 7. Every term is a per-clip quantity averaged over the batch.

Motion tensors are channels-first [N, J*3, T] in normalized units.
"""
from __future__ import annotations

import torch


def reconstruction(output: torch.Tensor, target: torch.Tensor, per_element: bool = False) -> torch.Tensor:
    """Eq. 1: squared L2 distance per clip (sum over frames, joints, axes), batch mean; with `per_element` the mean
    over frames, joints and axes instead of the sum."""
    error = (output - target).pow(2).flatten(1)
    return (error.mean(1) if per_element else error.sum(1)).mean()


def code_l2(codes: torch.Tensor) -> torch.Tensor:
    """||a||^2 per code, batch mean (the lambda term of Eq. 3 before lambda)."""
    return codes.pow(2).sum(1).mean()


def code_distance(predicted: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """||E(M) - code||^2 per clip, batch mean (the alpha terms of Eq. 5 before alpha)."""
    return (predicted - target).pow(2).sum(1).mean()


def bone_lengths(x: torch.Tensor, bones: torch.Tensor, metres_per_unit: float) -> torch.Tensor:
    """[N, J*3, T] normalized -> bone lengths [N, T, B] in metres (de-scaled by the cache's scale)."""
    n, _, t = x.shape
    joints = x.transpose(1, 2).reshape(n, t, -1, 3)
    # index_select, not fancy indexing: its backward is an index_add, much cheaper than index_put on CPU
    delta = joints.index_select(2, bones[:, 1]) - joints.index_select(2, bones[:, 0])
    return delta.pow(2).sum(3).add(1e-12).sqrt() * metres_per_unit


def skeleton_consistency(x: torch.Tensor, bones: torch.Tensor, metres_per_unit: float) -> torch.Tensor:
    """Eq. 2: temporal variance (1/(T-1)) of every bone length, summed over bones, batch mean; in m^2."""
    if len(bones) == 0:
        return x.new_zeros(())
    return bone_lengths(x, bones, metres_per_unit).var(dim=1, correction=1).sum(1).mean()
