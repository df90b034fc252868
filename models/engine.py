"""A loaded model for inference: user clips in (mapped onto the model's joints: by name, or for a model of the
canonical humanoid body by `map_joints` from any rig; normalized with the statistics stored in the bundle), codes
out and back, and the inverse that puts generated clips into a clip's place, heading, duration and frame rate. The
pipeline around it is dlord.models.stylizer."""
from __future__ import annotations

import os
import re
import warnings
from dataclasses import dataclass, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from dlord.formats.body.humanoid import (CANONICAL_NAMES, PITCH, SHAPE_SIZE, CanonicalFrame, JointMapping,
                                        canonical_body, from_canonical, in_body_space, map_joints_of_run,
                                        onto_body, without_pitch)
from dlord.formats.body.geometry import body_hierarchy, body_lengths, clip_slices, median
from dlord.formats.body.markersets import MarkerAttachment, attach_markers, attach_points
from dlord.formats.body.joints import find_joint
from dlord.formats.body.normalize import ClipTransform, Normalizer, NormStats
from dlord.formats.body.take import frames_of, the_take
from dlord.formats.errors import FormatError
from dlord.formats.motion import Motion, metres_per_unit, too_short_to_label

from .bundle import BUNDLE, Bundle, load_bundle
from .codes import Codes
from .runtime import make_backend

DEFAULT_MODEL = Path(__file__).resolve().parent / "default" / "humanoid.dlord"
AU_MODES = ("sample", "content", "zero")
# A content clip longer than LONG_TAKE[1] x this percentile of the training clips' lengths is restyled in pieces of
# at most the percentile's length (`Engine.pieces`; the built-in model's: 12.7 s, so 15.9: its own 15.5-s elderly
# walk restyled whole keeps 9.6 of its 10.1 m, a 22.9-s CMU take 9.6 of 13.6, an 18.6-s walk 6 of 20)
LONG_TAKE = (99, 1.25)
SAME_LENGTH = 1e-12  # log seconds within which two read-outs of the duration model are one length (`predict_seconds`
# and `duration_in_class` agree to 2e-15 on the built-in model's cells): `grounded_seconds` leaves such a length as is
SHORT_CELL = 1 / 3  # of an action's median length over the class table: a cell shorter is read as that median
# where it measures a content clip's own length (`output_seconds`)
TYPICAL, UNLIKE = 1.5, 3.0  # a content clip this many times longer than the model's duration for its own class and
# content is a take of the usual length / one whose own length sets the output's, up to UNLIKE x the model's
# duration (`output_seconds`)


def label_key(name: str) -> str:
    """A label as users type it: in lower case, a run of spaces, hyphens or underscores as one hyphen."""
    return re.sub(r"[\s_-]+", "-", name.strip().lower()).strip("-")


def resolve_model(path: str | os.PathLike | None = None) -> Path:
    """--model, else $DLORD_MODEL, else the default model shipped in the package; a run folder (`train -o RUN`)
    stands for the model it wrote, RUN/model.dlord."""
    chosen = path or os.environ.get("DLORD_MODEL") or DEFAULT_MODEL
    chosen = Path(chosen)
    where = "--model" if path else ("DLORD_MODEL" if os.environ.get("DLORD_MODEL") else "the default model")
    if chosen.is_dir():
        if not (chosen / BUNDLE).is_file():
            raise FormatError(chosen, f"a folder without a {BUNDLE} (from {where}): give the model file, or a "
                                      "run folder whose training has finished")
        return chosen / BUNDLE
    if not chosen.exists():
        raise FormatError(chosen, f"model file not found (from {where})")
    return chosen


@dataclass
class Clip:
    """A user clip prepared for the model: the motion as read, its normalized [T, J, 3] and the inverse.
    `joints`: the rig's joint name of each model joint (None where the rig has none, e.g. a canonical toe);
    `body`: the model's joints' bone lengths [J] in the clip's units (time medians over the hierarchy `body_parents`
    gives: what --skeleton content / style put an output on); `frame`: for a model of the canonical body, what puts
    canonical positions back into the clip's units, axes, place and heading; `markers`: a lab marker file's markers
    on the body's segments, which its position outputs carry (`markers_motion`)."""

    motion: Motion
    normalized: np.ndarray
    transform: ClipTransform
    unit_scale: float  # model units per clip unit (1 when they agree)
    joints: list[str | None]
    body: np.ndarray
    frame: CanonicalFrame | None = None
    mapping: JointMapping | None = None
    markers: MarkerAttachment | None = None

    @property
    def name(self) -> str:
        return Path(self.motion.source).stem if self.motion.source else "clip"


class Engine:
    """A loaded model plus the normalization it was trained with. The networks run on a backend of
    dlord.models.runtime: numpy on CPU (no torch import), torch for CUDA or when `runtime` / $DLORD_RUNTIME ask."""

    def __init__(self, bundle: Bundle, device: str = "cpu", path: Path | None = None, runtime: str | None = None,
                 threads: str | int | None = None):
        self.bundle = bundle
        self.bundle_path = path
        self.backend = make_backend(bundle, device, runtime, threads)
        self.stats = NormStats.from_dict(bundle.norm)
        self.canonical = bundle.norm.get("body") == "canonical"
        if self.canonical and bundle.norm.get("torso") is not None and bundle.norm.get("body_shape") is None:
            raise FormatError(path, "a canonical-body model of an older dlord (it knows its training rigs' torso, "
                                    "not their body shape): train it again (`dlord preprocess` + `dlord train`)")
        shape = bundle.norm.get("body_shape") if self.canonical else None
        if shape is not None and len(shape) not in (SHAPE_SIZE - 1, SHAPE_SIZE):
            raise FormatError(path, f"its training body has {len(shape)} values, where this dlord reads "
                                    f"{SHAPE_SIZE - 1} or {SHAPE_SIZE} (a model of a newer dlord? update dlord)")
        self.normalizer = Normalizer(self.stats.frames, joints=None if self.canonical else bundle.joint_names,
                                     hips=tuple(bundle.norm["hips"]) if bundle.norm.get("hips") else None,
                                     root=bundle.norm.get("root"), method=self.stats.method)

    @classmethod
    def load(cls, path: str | os.PathLike | None = None, device: str = "cpu", runtime: str | None = None,
             threads: str | int | None = None) -> "Engine":
        """The bundle at `path` (`resolve_model`) on `device` ("auto" = CUDA when present and the runtime is torch,
        "cpu", "cuda"); `runtime` "auto" | "numpy" | "torch" (None: $DLORD_RUNTIME, else auto); `threads`: torch's
        CPU threads ("auto" | N, `dlord.models.device.set_threads`) when the runtime is torch."""
        path = resolve_model(path)
        return cls(load_bundle(path), device, path, runtime, threads)

    @property
    def class_is_identity(self) -> bool:
        """The model's class is a person, not a style (`Bundle.class_kind`)."""
        return self.bundle.class_kind == "person"

    # ------------------------------------------------------------------ input
    def prepare(self, motion: Motion, joint_map=None) -> Clip:
        """Map `motion` onto the model's joints, convert units, normalize as in training. `joint_map`
        (canonical -> rig name, or a file; canonical-body models only) wins over the automatic mapping. The frames
        before and after any point is seen are no part of the clip (`in_view`), a bind pose it opens with is held at
        its first pose (`past_the_bind_pose`)."""
        check_values(motion)
        return self._prepare_in_view(the_take(motion), joint_map)

    def _prepare_in_view(self, motion: Motion, joint_map=None) -> Clip:
        """`prepare` of a checked clip as it is (a take's piece, `frames_of`: the frames its bounds cut)."""
        if self.canonical:
            return self._prepare_canonical(motion, joint_map)
        missing = [n for n in self.bundle.joint_names if find_joint(motion.joint_names, n) is None]
        if missing:
            raise FormatError(motion.source or None,
                              f"skeleton does not map onto the model: missing {', '.join(missing)} "
                              f"(the model expects {len(self.bundle.joint_names)} joints: "
                              f"{', '.join(self.bundle.joint_names)}; it was trained on one rig's own joints: "
                              "a model that takes any humanoid rig is trained on a cache of "
                              "`dlord preprocess --body canonical`)")
        scale = 1.0
        clip_m = metres_per_unit(motion.units)
        model_m = metres_per_unit(self.bundle.units, self.bundle.norm)
        if motion.units != self.bundle.units and clip_m and model_m:
            scale = clip_m / model_m
            motion_model = replace(motion, positions=motion.positions * scale, units=self.bundle.units)
        else:  # same or unknown units: take the clip as being in the model's units
            motion_model = replace(motion, units=self.bundle.units)
        canonical, transform = self.normalizer.canonicalize(motion_model)
        joints = [motion.joint_names[find_joint(motion.joint_names, n)] for n in self.bundle.joint_names]
        index = [motion.joint_names.index(n) for n in joints]
        return Clip(motion, Normalizer.apply(canonical, self.stats), transform, scale, joints,
                    body_lengths(motion.positions, body_parents(self), lambda block: block[:, index]))

    def _prepare_canonical(self, motion: Motion, joint_map=None) -> Clip:
        """Any humanoid rig: its joints mapped onto the canonical body, in leg lengths (formats/body/humanoid.py),
        by `map_joints_of_run` (`dlord stylize` says when the map names no joint of any clip it reads)."""
        mapping = map_joints_of_run(motion, joint_map)
        body, frame = canonical_body(motion, mapping)
        motion = in_body_space(motion, frame)
        # the rig's own body (its canonical joints back in its frame), before the positions are reshaped in place
        # below: a long clip is held once
        lengths = body_lengths(body.positions, body_parents(self), lambda block: from_canonical(block, frame))
        markers = None
        if mapping.markers is not None:
            markers = attach_markers(motion, from_canonical(body.positions, frame), mapping.markers)
        elif motion.skeleton is None and len(motion.joint_names) > len(CANONICAL_NAMES):  # a rig as positions:
            # its position outputs carry every point (no channels to solve onto)
            markers = attach_points(motion, from_canonical(body.positions, frame), mapping.indices)
        self.onto_training_body(body.positions, in_place=True, guessed_toes=np.isnan(frame.body_shape[PITCH]))
        canonical, transform = self.normalizer.canonicalize(body)
        return Clip(motion, Normalizer.apply(canonical, self.stats), transform, 1.0,
                    [mapping.source_name(c) for c in self.bundle.joint_names], lengths, frame, mapping, markers)

    def onto_training_body(self, positions: np.ndarray, in_place: bool = False, lengths=None,
                           guessed_toes: bool = False) -> np.ndarray:
        """Canonical positions [T, 19, 3] (clips end to end: `lengths`) as this model reads any input: onto its
        training body (`norm["body_shape"]`, `onto_body`: a style is no body), an identity model's only with the
        rig's pelvis, chest and neck where the training rigs have them; as they are for a model without one.
        guessed_toes: a rig without toes, whose guessed ones (`fill_missing`) stand as the training takes' do and
        are not turned."""
        shape = self.bundle.norm.get("body_shape") if self.canonical else None
        if shape is None:
            return positions
        if guessed_toes:
            shape = without_pitch(shape)
        return onto_body(positions, shape, in_place=in_place, lengths=lengths, keep_sizes=self.class_is_identity)

    def sample_frame(self) -> CanonicalFrame | None:
        """Where label-only samples of a canonical-body model go: metres, Z-up, at the origin (the training
        clips' median leg length); None for other models (their own units)."""
        if not self.canonical:
            return None
        return CanonicalFrame("m", "z", float(self.bundle.norm.get("metres_per_unit") or 1.0), 0.0)

    def longest_motion(self) -> float | None:
        """Seconds: the longest clip the model restyles whole (`LONG_TAKE`; None where the bundle lists no training
        lengths)."""
        lengths = self.bundle.train_seconds()
        if not len(lengths):
            return None
        percentile, times = LONG_TAKE
        return times * float(np.percentile(lengths, percentile))

    def _too_long(self, motion: Motion) -> float | None:
        """`longest_motion` where a take is longer (restyled in pieces, `pieces`), else None."""
        longest = self.longest_motion()
        return longest if longest is not None and motion.duration > longest else None

    def input_warning(self, motion: Motion, role: str) -> str | None:
        """What a user is warned of for a style or content clip (`role`): a pose or a cut too short to label
        (`too_short_to_label`: the style, or the action, it gives is a guess), a file of several subjects (the first
        one's markers are read: `first_subject`); else None."""
        if subjects := motion.meta.get("subjects"):
            return f"it holds {len(subjects)} subjects ({', '.join(subjects)}): {subjects[0]}'s markers are read"
        guess = "the style it gives is a guess" if role == "style" else "the action it gives is a guess"
        return too_short_to_label(motion, guess)

    def pieces(self, clip: Clip, count: int | None = None) -> list[Clip]:
        """A content clip as the model restyles it: itself, or a take longer than the model's clips
        (`longest_motion`) in equal pieces of at most their length, one after another, each prepared as the clip
        was (its rig's mapping): the model reads a clip as one motion in its frames (256), so a long take's steps
        came out as the model's few, slowed over its length (a Bandai-Namco walk laid end to end twice, 18.6 s
        and 20 m: restyled elderly, 19.5 s covering 6 m). Any length: the output's inverse kinematics is walked a
        window of frames at a time (`ik.WINDOW`).
        `count`: at least that many pieces (`Stylizer.take_pieces`: pieces of the model's duration for the take)."""
        motion = clip.motion
        longest = self._too_long(motion)
        if longest is None or motion.n_frames < 4:
            return [clip]
        count = max(count or 0, int(np.ceil(motion.duration / (longest / LONG_TAKE[1]))))
        bounds = piece_bounds(motion.n_frames, count)
        return [self.frames_of(clip, a, b) for a, b in zip(bounds[:-1], bounds[1:])]

    def frames_of(self, clip: Clip, start: int, end: int) -> Clip:
        """Frames [start, end) of a content clip, prepared as the clip was (a rig's joints as the whole clip's were
        mapped, a joint map's too; a marker file's by their rules)."""
        joint_map = None
        if self.canonical and clip.mapping is not None and clip.mapping.markers is None:
            joint_map = {name: rig for name, rig in zip(self.bundle.joint_names, clip.joints) if rig is not None}
        return self._prepare_in_view(frames_of(clip.motion, start, end), joint_map)

    # ---------------------------------------------------------------- codes
    def encode(self, clips: list[Clip]) -> Codes:
        """Class, content and AU codes of each clip."""
        return Codes(*self.backend.encode(np.stack([c.normalized for c in clips]).astype(np.float32)))

    def nearest(self, codes: np.ndarray, kind: str) -> list[tuple[str, float, np.ndarray]]:
        """For each code, (nearest label, confidence, distances to every label's table code).

        Confidence is a softmax over negative squared distances divided by a quarter of the median squared distance
        between the table's own codes: a code a typical label spacing closer to one label than to the others reads
        as ~e^4 more likely, so the number reads as "how much closer than the other labels"."""
        table = self.bundle.table(kind)
        names = self.bundle.label_names(kind)
        d2 = self.squared_distances(codes, kind)
        spread = ((table[:, None] - table[None]) ** 2).sum(-1)
        temperature = float(median(spread[np.triu_indices(len(table), 1)])) if len(table) > 1 else 1.0
        logits = -d2 / max(temperature, 1e-12) * 4.0
        prob = np.exp(logits - logits.max(1, keepdims=True))
        prob /= prob.sum(1, keepdims=True)
        best = d2.argmin(1)
        return [(names[b], float(prob[i, b]), np.sqrt(d2[i])) for i, b in enumerate(best)]

    def squared_distances(self, codes: np.ndarray, kind: str) -> np.ndarray:
        """[N, labels] each code's squared distance to every `kind` label's table code."""
        return ((codes[:, None, :] - self.bundle.table(kind)[None]) ** 2).sum(-1)

    def label(self, name: str, kind: str) -> str | None:
        """The model's `kind` ("class" / "content") label that a user's `name` means, or None: the label itself,
        or one that reads the same ignoring case and taking spaces, hyphens and underscores alike (`label_key`:
        'Not confident' = not-confident), or for a style a synonym the datasets' style names were unified by
        (`STYLE_SYNONYMS`: old = elderly, tired = exhausted, ...), as the README lists them. A name that two labels
        read as (walk_left and walk-left) is refused in one line naming both."""
        from dlord.formats.datasets.layouts import STYLE_SYNONYMS

        names = self.bundle.label_names(kind)
        if name in names:
            return name
        key = label_key(name)
        matches = [n for n in names if label_key(n) == key]
        if not matches and kind == "class" and key in STYLE_SYNONYMS:
            matches = [n for n in names if label_key(n) == label_key(STYLE_SYNONYMS[key])]
        if len(matches) > 1:
            raise FormatError(None, f"'{name}' could be any of the model's {kind} labels {', '.join(matches)}: "
                                    "give one of them as it is written")
        return matches[0] if matches else None

    def label_choices(self, name: str, kind: str) -> str:
        """What an error on a name the model does not know lists: the close labels first, then all of them."""
        import difflib

        names = self.bundle.label_names(kind)
        keys = {label_key(n): n for n in names}
        close = [keys[k] for k in difflib.get_close_matches(label_key(name), list(keys), n=3, cutoff=0.6)]
        return (f"did you mean {' or '.join(close)}? " if close else "") + f"{kind} labels: {', '.join(names)}"

    def label_code(self, label: str, kind: str) -> np.ndarray:
        known = self.label(label, kind)
        if known is None:
            raise FormatError(None, f"unknown {kind} label '{label}' ({self.label_choices(label, kind)})")
        return self.bundle.table(kind)[self.bundle.label_names(kind).index(known)].copy()

    def au_codes(self, mode: str, samples: int, seed: int, content_au: np.ndarray | None = None) -> np.ndarray:
        """[samples, au_dim] AU codes: VAE samples (sample k of `seed` the same whatever `samples` is,
        `sample_seed`), the content clip's own, or zeros."""
        dim = self.bundle.config.au_dim
        if dim == 0 or mode == "zero":
            return np.zeros((samples, dim), np.float32)
        if mode == "content":
            if content_au is None:
                raise ValueError("AU mode 'content' needs a content clip")
            return np.repeat(content_au[None], samples, axis=0)
        if mode != "sample":
            raise ValueError(f"unknown AU mode '{mode}' (choose from {', '.join(AU_MODES)})")
        seeds = [sample_seed(seed, k) for k in range(samples)]
        if not self.bundle.has_vae:  # no stage 2b: fall back to the spread of the stage-1 AU table
            table = self.bundle.table("au")
            return np.stack([table[np.random.default_rng(s).integers(0, len(table))] for s in seeds]).astype(np.float32)
        return np.concatenate([self.backend.sample_au(1, s) for s in seeds])

    def predict_duration(self, class_codes: np.ndarray, content_codes: np.ndarray) -> np.ndarray | None:
        """[N] seconds an output of these codes should last: the bundle's duration model, held to what its training
        cells ground (`grounded_seconds`), or None without one."""
        seconds = self.bundle.predict_seconds(class_codes, content_codes)
        if seconds is None or self.class_tempo is None:
            return seconds
        return self.grounded_seconds(seconds, np.asarray(class_codes, np.float64), content_codes)

    @cached_property
    def seen_cells(self) -> np.ndarray:
        """[N_e, N_c] whether any training clip had content label e and class label c."""
        seen = np.zeros((len(self.bundle.content_names), len(self.bundle.class_names)), bool)
        seen[self.bundle.train_content_labels, self.bundle.train_class_labels] = True
        return seen

    def class_table_log_seconds(self, content_codes: np.ndarray) -> np.ndarray:
        """[N, N_c] the duration model's log seconds of every class label's table code with each content code."""
        slope, offset = self.bundle.duration_in_class(content_codes)
        log_seconds = slope @ self.bundle.table("class").astype(np.float64).T + offset[:, None]
        return np.clip(log_seconds, self.bundle.duration.get("low", -np.inf), self.bundle.duration.get("high", np.inf))

    @cached_property
    def class_tempo(self) -> np.ndarray | None:
        """[D_c] a class code's own tempo, log seconds per unit of code: the class part of a duration model without
        the products (log seconds = class term + content term), fitted by least squares to the bundle's lengths of
        the cells its training clips had (`seen_cells`; the minimum-norm solution, which the class table's codes
        span). None without a duration model or training labels, or in LORD mode (no content labels)."""
        if not self.bundle.duration or self.bundle.mode == "lord" or not self.seen_cells.any():
            return None
        contents, classes = np.nonzero(self.seen_cells)
        class_table = self.bundle.table("class").astype(np.float64)
        content_table = self.bundle.table("content").astype(np.float64)
        cells = self.class_table_log_seconds(content_table)[contents, classes]
        x = np.concatenate([class_table[classes] - class_table.mean(0),
                            content_table[contents] - content_table.mean(0)], 1)
        solution = np.linalg.lstsq(x, cells - cells.mean(), rcond=None)[0]
        return solution[:class_table.shape[1]]

    def grounded_seconds(self, seconds: np.ndarray, class_codes: np.ndarray, content_codes: np.ndarray) -> np.ndarray:
        """[N] the duration model's `seconds` for these codes, held to what its training cells ground.

        The model's products of class and content codes (`bundle.duration_features`) are fitted only on the
        (style, action) cells the training clips had, and extrapolate on the others: the built-in model gave a dash
        restyled strutting 20.4 s where its 15 seen styles of dash last 0.84-4.62 s, a punch restyled happy 27.3 s
        (seen 1.97-5.82), an action seen with one style (respond, 4.07 s) up to 24.6 s. So each length is read
        against the content code's nearest content label and the styles seen with it, at this content code:

        - the style's additive fill, the seen styles' mean log length moved by the style's tempo (`class_tempo`,
          measured on every action it was seen with) against theirs: what a model without the products says;
        - the log length is held off that fill by no more than the products move the seen styles off theirs, and
          within the seen styles' lengths, widened to the fill (a style slower than any seen with the action is
          slower by its own tempo, not the products'); and within the model's clamp.

        A seen style's table code is one of the seen cells, so its length is unchanged, as are mixes of seen styles
        (the model and the fill are affine in the class code); an action seen with one style gets each other style's
        fill. The built-in model's unseen cells: dash 3.00-3.74 s (strutting 3.74), punch 1.97-5.82, respond
        3.20-7.33."""
        table = self.class_table_log_seconds(content_codes)
        nearest = np.sqrt(self.squared_distances(content_codes, "content")).argmin(1)  # (`nearest`'s labels: its
        # confidences, which read the table's spread, were 60 % of the time an output's duration took)
        seen = self.seen_cells[nearest]
        table_tempo = self.bundle.table("class").astype(np.float64) @ self.class_tempo
        base = np.where(seen, table - table_tempo, 0.0).sum(1) / np.maximum(seen.sum(1), 1)
        fill = base + class_codes @ self.class_tempo
        residual = table - table_tempo - base[:, None]
        low = np.maximum(fill + np.where(seen, residual, np.inf).min(1),
                         np.minimum(np.where(seen, table, np.inf).min(1), fill))
        high = np.minimum(fill + np.where(seen, residual, -np.inf).max(1),
                          np.maximum(np.where(seen, table, -np.inf).max(1), fill))
        log_seconds = np.log(seconds)
        held = np.clip(np.clip(log_seconds, low, high), self.bundle.duration.get("low", -np.inf),
                       self.bundle.duration.get("high", np.inf))
        moved = (np.abs(held - log_seconds) > SAME_LENGTH) & seen.any(1)  # (a label no clip had: as it is)
        return np.where(moved, np.exp(held), seconds)

    def output_seconds(self, class_codes: np.ndarray, content_codes: np.ndarray, own_class_codes: np.ndarray,
                       content_seconds: np.ndarray, pieces: np.ndarray | bool = False) -> np.ndarray | None:
        """[N] seconds an output lasts with --duration predicted, or None without a duration model: the model's
        duration for these codes, moved towards the content clip's own length times the style's change of tempo
        (the model's duration for the codes over that for the clip's own class) as far as the clip is longer than
        the model's duration for it (not at all within `TYPICAL` x, fully from `UNLIKE` x), and never beyond
        `UNLIKE` x the model's duration (one generated clip stretched no further: a 30-minute take is not one
        30-minute output). A take of a training set's usual length gets the model's duration; a user's 12-s take
        keeps its steps at the style's tempo instead of becoming a 6-s clip, its steps played twice as fast.
        A short take gets the model's duration too: the generator makes as many steps of the style as a usual
        take's, and played in a 1-s take's length they ran 2-3x too fast (Xia's 0.7-3 s test takes on the
        built-in model: acceleration 5.5x the content clip's, 1.8x at the linear duration model's duration, 1.95x at
        that of the model with the codes' products, `bundle.duration_features`). Bandai-2 test pairs
        (2000), the built-in model: error against the target cell's real takes 0.091 (the model's duration alone
        0.091, the content's length times the tempo ratio 0.117, the content's length 0.327). A piece of a longer
        take (`pieces`, `Stylizer.take_pieces`: cut about the model's duration for it) lasts its own length times
        the tempo ratio: each piece at the model's duration added a piece's worth of walking where its count was
        rounded up (an 18.6-s walk in three pieces restyled in its own style: 21.9 s, 27 m of its 20). The clip's
        own class's length, where it is under `SHORT_CELL` of the action's median over the class table, is that
        median: a cell learnt from a take cut short (Bandai-Namco dataset-1's normal walk-back, 1.0 s; its other
        14 styles' 6.1-13.0 s) made a 9-s walk back in that style six takes long, restyled proud 47.7 s."""
        predicted = self.predict_duration(class_codes, content_codes)
        if predicted is None:
            return None
        own = self.predict_duration(own_class_codes, content_codes)
        usual = np.exp(np.median(self.class_table_log_seconds(content_codes), axis=1))
        own = np.where(own < SHORT_CELL * usual, usual, own)
        seconds = np.asarray(content_seconds, np.float64)
        ratio = np.where(seconds > own, seconds / own, 1.0)
        unlike = np.clip((np.log(ratio) - np.log(TYPICAL)) / np.log(UNLIKE / TYPICAL), 0.0, 1.0)  # ratio >= 1
        return np.where(pieces, predicted * seconds / own, predicted * np.minimum(ratio, UNLIKE) ** unlike)

    def predicted_frames(self, class_code: np.ndarray, content_code: np.ndarray, fps: float,
                         own_class_code: np.ndarray | None = None, content_seconds: float = 0.0,
                         piece: bool = False) -> int | None:
        """Frames at `fps` of one output of these codes by the duration model (`output_seconds` given the content
        clip's own class code and length, and whether it is a piece of a longer take; the model's duration alone
        without), or None without one."""
        if own_class_code is None:
            seconds = self.predict_duration(class_code[None], content_code[None])
        else:
            seconds = self.output_seconds(class_code[None], content_code[None], own_class_code[None],
                                          np.array([content_seconds]), piece)
        return max(2, int(round(float(seconds[0]) * fps)) + 1) if seconds is not None else None

    def decode(self, class_codes: np.ndarray, content_codes: np.ndarray, au_codes: np.ndarray) -> np.ndarray:
        """Codes [N, D] -> normalized clips [N, T, J, 3]."""
        return self.backend.decode(class_codes, content_codes, au_codes)

    # --------------------------------------------------------------- output
    def to_source(self, normalized: np.ndarray, transforms: list[ClipTransform], unit_scales: list[float],
                  timings: list[tuple[int | None, float | None]], frames: list[CanonicalFrame | None]) -> list:
        """Undo the normalization of clips [N, T, J, 3]: each into its transform's place, heading, length and rate
        (`timings`: its (frames, fps), None = the transform's), in its clip's units (`unit_scales`: model units
        per clip unit; for a canonical-body model, onto its clip's rig (`onto_body`: the clips' together; the
        pelvis, chest and neck only for an identity model) and through its CanonicalFrame into its units, axes,
        place and heading)."""
        positions = [Normalizer.invert(clip, self.stats, transform, n, fps) / scale
                     for clip, transform, scale, (n, fps) in zip(normalized, transforms, unit_scales, timings,
                                                                 strict=True)]
        placed = [k for k, frame in enumerate(frames) if frame is not None and frame.body_shape is not None]
        if placed and self.bundle.norm.get("body_shape") is not None:
            lengths = [len(positions[k]) for k in placed]
            together = onto_body(np.concatenate([positions[k] for k in placed]),
                                 np.stack([frames[k].body_shape for k in placed]), in_place=True, lengths=lengths,
                                 keep_sizes=self.class_is_identity)
            for k, rows in zip(placed, clip_slices(len(together), lengths)):
                positions[k] = together[rows]
        return [p if frame is None else from_canonical(p, frame) for p, frame in zip(positions, frames)]

    def default_transform(self, content: str | None = None) -> ClipTransform:
        """Where label-only samples go: origin, no yaw, the median length and rate of matching training clips."""
        frames, fps = self.bundle.train_timing(content)
        return ClipTransform(np.zeros(3), 0.0, frames, fps, self.bundle.units, self.bundle.up_axis)


def sample_seed(seed: int, k: int) -> int:
    """The seed of AU sample k of `seed`: `seed` itself for the first, so one output is the first of several, and
    a stream of its own for each other (they were drawn from one stream, z's then noises, so `sample -n 1` and
    `-n 3` wrote different first clips and no sample of a batch could be drawn again alone)."""
    return int(seed) if k == 0 else int(np.random.SeedSequence([int(seed) & 0xFFFFFFFF, k]).generate_state(1)[0])


FARTHEST = 1e6  # body sizes a joint may be from the clip's middle (a walk of 1 km is ~600): beyond, a damaged value


def check_values(motion: Motion) -> None:
    """Refuse, in one line, a clip whose joint positions no body makes: infinite, or one value far beyond the rest
    (a BVH channel of 1e30, a glitched marker), which overflowed into NaN deep inside (a traceback) or wrote inf.
    NaN stays a gap. Without copying the clip (a long take is held once): its extremes against the body's size and
    middle, measured on at most ~2000 frames."""
    p = np.asarray(motion.positions)
    if p.size == 0:
        return
    if np.isnan(p[::max(1, len(p) // 2000)]).all() and np.isnan(p).all():  # (nothing to map a body from)
        raise FormatError(motion.source or None, "every position is missing (NaN): no joint is seen in any frame")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # (all-NaN frames of a marker clip)
        highest, lowest = np.nanmax(p, axis=(0, 1)), np.nanmin(p, axis=(0, 1))
        if np.isinf(highest).any() or np.isinf(lowest).any():  # (-inf too: a -1e300 marker value as float32)
            frame = int(np.argwhere(np.isinf(p))[0][0])
            raise FormatError(motion.source or None, f"joint positions are infinite at frame {frame}")
        some = p[::max(1, len(p) // 2000)]
        size = float(np.nanmedian((np.nanmax(some, axis=1) - np.nanmin(some, axis=1)).max(-1)))  # widest axis
        middle = np.nanmedian(some.reshape(-1, 3), axis=0)
    far = float(np.nanmax(np.maximum(highest - middle, middle - lowest)))
    if size > 0 and np.isfinite(far) and far > FARTHEST * size:  # (one point has no size to judge by)
        frame = int(np.argwhere(np.abs(p - middle) > FARTHEST * size)[0][0])
        raise FormatError(motion.source or None,
                          f"a joint is {far:.3g} {motion.units} from the clip's middle (frame {frame}), "
                          f"{far / size:.2g} times the body's size: a damaged value?")


def body_parents(engine: Engine) -> np.ndarray:
    """The model's joint hierarchy for bone lengths: its file hierarchy, or for markers without one (C3D) the
    CMU joint table / the cache's bone tree (`body_hierarchy`), so --skeleton style|content also reshapes marker
    outputs."""
    b = engine.bundle
    return body_hierarchy(b.joint_names, b.parents, b.bones)


def piece_bounds(frames: int, count: int) -> np.ndarray:
    """[count + 1] the first frame of each of `count` equal pieces of a take of `frames` frames, and its end."""
    return np.linspace(0, frames, count + 1).round().astype(np.int64)
