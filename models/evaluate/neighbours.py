"""The nearest-neighbour judge of `dlord evaluate`: nothing learned, so nothing to fool but the distance itself.

A clip is recognised as the label of the real clip nearest to it. For an output of the pair (style A, content B)
the class verdict is the class of the nearest real clip of B's content (the question "which style's take of this
action does it look most like?"), the content verdict the content of the nearest real clip of any label. Accuracy
is then class / content accuracy in the learned judges' sense and sits in the same table.

The pose representation (`NearestJudge.represent`) is made blind to body proportions by construction: every clip is
put on one body (the reference clips' mean bone lengths; `judges.on_bodies`: bone directions kept, the root's path
scaled with the leg length), so two takes of one motion on different bodies coincide; the root's trajectory enters
as per-frame velocity, so where a clip ends up matters less than how it moves; the cache already resampled every
clip to the same number of frames, so frame t of two clips is the same fraction of their duration (time alignment
by resampling; taking at most `FRAMES` of them, evenly spaced, only saves time). Each channel is standardized with
the reference clips' statistics (as the learned judges' inputs are), so the root velocity weighs like a joint.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dlord.formats.body.geometry import body_lengths, root_joint
from dlord.models.evaluate.judges import channel_stats, on_bodies

FRAMES = 64


@dataclass
class NearestJudge:
    """Real reference clips in the proportion-free representation, with their labels and cache indices."""

    reference: np.ndarray   # [R, F]
    classes: np.ndarray     # [R]
    contents: np.ndarray    # [R]
    ids: np.ndarray         # [R] cache index of each reference clip (a clip is never its own neighbour)
    body: np.ndarray        # [J] the one body every clip is put on
    parents: np.ndarray
    feet: list[int]
    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def fit(cls, clips: np.ndarray, classes: np.ndarray, contents: np.ndarray, ids: np.ndarray,
            parents: np.ndarray, feet: list[int]) -> "NearestJudge":
        """The judge of canonical reference clips [R, T, J, 3]."""
        body = body_lengths(np.asarray(clips, np.float32), parents).mean(axis=0)
        judge = cls(np.zeros((0, 0), np.float32), np.asarray(classes), np.asarray(contents), np.asarray(ids), body,
                    np.asarray(parents), list(feet), np.zeros(0, np.float32), np.ones(0, np.float32))
        channels = judge.channels(clips)
        judge.mean, judge.std = channel_stats(channels.transpose(0, 2, 1))
        judge.reference = judge.represent(clips, channels)
        return judge

    def channels(self, clips: np.ndarray) -> np.ndarray:
        """[N, T', 3J]: root-relative joints of the clips put on `body`, the root's channels its velocity."""
        clips = np.asarray(clips, np.float32)
        frames = np.unique(np.linspace(0, clips.shape[1] - 1, min(FRAMES, clips.shape[1])).round().astype(int))
        x = on_bodies(clips[:, frames], self.parents, self.feet, np.repeat(self.body[None], len(clips), 0))
        root = root_joint(self.parents)
        pose = x - x[:, :, root:root + 1]
        pose[:, :, root] = np.diff(x[:, :, root], axis=1, prepend=x[:, :1, root])
        return pose.reshape(len(x), len(frames), -1)

    def represent(self, clips: np.ndarray, channels: np.ndarray | None = None, batch: int = 512) -> np.ndarray:
        """[N, F]: `channels`, standardized per channel, flattened over time (`batch` clips at a time)."""
        if channels is None:
            return np.concatenate([self.represent(clips, self.channels(clips[s:s + batch]))
                                   for s in range(0, len(clips), batch)])
        return ((channels - self.mean) / self.std).reshape(len(channels), -1).astype(np.float32)

    def judge(self, clips: np.ndarray, content: np.ndarray, exclude: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray]:
        """(content verdict [N], class verdict [N]) of canonical clips: the content of the nearest reference clip,
        the class of the nearest reference clip whose content is `content` [N] (B's action); reference clips
        whose cache index is `exclude` [N] (leave-one-out) are skipped. -1 where no reference clip qualifies."""
        if not len(clips):
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        x = self.represent(clips).astype(np.float64)
        ref = self.reference.astype(np.float64)
        dist = (x ** 2).sum(1)[:, None] + (ref ** 2).sum(1)[None] - 2 * x @ ref.T
        if exclude is not None:
            dist[np.asarray(exclude)[:, None] == self.ids[None]] = np.inf
        return (self._nearest(dist, self.contents),
                self._nearest(np.where(np.asarray(content)[:, None] == self.contents[None], dist, np.inf),
                              self.classes))

    @staticmethod
    def _nearest(dist: np.ndarray, labels: np.ndarray) -> np.ndarray:
        best = dist.argmin(axis=1)
        return np.where(np.isfinite(dist[np.arange(len(dist)), best]), labels[best], -1)
