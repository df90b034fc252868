"""The one stylize pipeline: codes -> timing -> generator -> smoothing -> back to the source frame -> body shape ->
feet -> a Motion to write. `dlord stylize`, `dlord sample` and `dlord evaluate` all run it (Eq. 8 of the paper, and
what turns its output into a clip a user can open)."""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np

from dlord.formats.body.contacts import (both_feet_down, floor_axes, floor_height, grounded_share, knees_forward,
                                         out_of_the_floor, support_joints)
from dlord.formats.body.geometry import (body_lengths, convert_space, gaussian_kernel, leg_ratio, occurrences,
                                         period, root_joint, smoothed_clips, vector_lengths)
from dlord.formats.body.joints import FOOT_JOINTS, ankle_indices, body_side, foot_indices, hip_pair
from dlord.formats.body.markersets import MarkerAttachment
from dlord.formats.body.normalize import ClipTransform
from dlord.formats.errors import FormatError
from dlord.formats.motion import MAX_FPS, MIN_FPS, Motion, metres_per_unit  # (MAX_FPS, MIN_FPS: an output's rate,
# as --fps takes it)

from .codes import Codes
from dlord.formats.body.humanoid import (CANONICAL_NAMES, CanonicalFrame, JointMapping, canonical_body,
                                         from_canonical)

from .engine import LONG_TAKE, UNLIKE, Clip, Engine, piece_bounds
from .output import (SKELETONS, Gait, OutputFile, PriorCache, body_parents, fix_feet, output_body, shape_body,
                     content_gaits, gaits_of, write_outputs)
from .timewarp import timing_of, warp

DURATIONS = ("predicted", "content")
TRANSFERS = ("decode", "residual")
# Row for row: the content clips' normalized clips [N, T, J, 3] and their own codes (for --transfer residual).
Sources = tuple[np.ndarray, Codes]
# A job: the styles (clips, or class labels of the model: their class codes mixed by the weights; None = equal) and
# the content clip.
Job = tuple["list[Clip | str]", "list[float] | None", Clip]


@dataclass
class Placement:
    """Where an output goes: the place, heading, length and rate to undo into (`transform`, in the clip's units:
    `unit_scale` model units per clip unit), and the clip whose rig, units and axes the file takes (None for
    label-only samples: the model's own; what their feet may do is then `gait`, `Stylizer.label_gait`)."""

    transform: ClipTransform
    unit_scale: float = 1.0
    motion: Motion | None = None
    frame: CanonicalFrame | None = None  # canonical-body models: into the clip's units, axes, place and heading
    joints: list[str | None] | None = None  # the rig's name of each model joint (`Clip.joints`)
    markers: MarkerAttachment | None = None  # a lab marker clip's markers on the body (`Clip.markers`)
    mapping: JointMapping | None = None  # how the clip's joints or markers make the canonical body (`Clip.mapping`)
    gait: Gait | None = None  # a label-only sample's content label's (`Stylizer.label_gait`); None: `motion`'s own

    @classmethod
    def of(cls, clip: Clip) -> "Placement":
        return cls(clip.transform, clip.unit_scale, clip.motion, clip.frame, clip.joints, clip.markers, clip.mapping)

    def travels(self, engine: Engine) -> bool:
        """Whether the content clip goes somewhere (its root at least `TRAVELLING` m/s over the floor, first frame
        to last: `retarget.root_travel`): a walk, a run or a forward jump, which a cut at the style's tempo keeps,
        not a punch or a kick on the spot, whose action a cut would lose."""
        path = self.root_path(engine)
        if path is None or len(path) < 2:  # (a marker file's pelvis centre, which is no marker, counts: `root_path`)
            return False
        return net_travel(path[:, None], 0, self.motion.units, self.motion.up_axis,
                          engine.bundle.norm) / self.motion.duration >= TRAVELLING

    def root_path(self, engine: Engine) -> np.ndarray | None:
        """[T, 3] (float64) the path of the content take's joint that is the model's root (a lab marker file's: its
        pelvis centre, `MarkerRules.centres`), in its units and axes; None where it has none."""
        motion, root = self.motion, root_joint(engine.bundle.parents)
        if motion is None:
            return None
        if self.mapping is not None and self.mapping.markers is not None:
            return self.mapping.markers.centres(motion.positions)[:, CANONICAL_NAMES.index(
                engine.bundle.joint_names[root])]
        name = self.joints[root] if self.joints is not None else None
        if name not in motion.joint_names:
            return None
        return motion.positions[:, motion.joint_names.index(name)].astype(np.float64)

    def space(self, engine: Engine) -> tuple[str, str]:
        """(units, up axis) the output is in: the clip's, a label sample's frame, else the model's own."""
        if self.motion is not None:
            return self.motion.units, self.motion.up_axis
        if self.frame is not None:
            return self.frame.units, self.frame.up_axis
        return engine.bundle.units, engine.bundle.up_axis


@dataclass
class Stylized:
    """One generated clip in its source frame, with the body it is written on, ready for `Stylizer.write`."""

    positions: np.ndarray  # [T, J, 3] the model's joints, in `units` / `up_axis`
    fps: float
    units: str
    up_axis: str
    content: Motion | None  # the content clip as read (its rig, for BVH), None for label-only samples
    style: Motion | None  # the (first) style clip, for --skeleton style
    body: np.ndarray | None  # bone lengths [J] in `units` (`output_body`), None: the generated bones, rigid
    feet: dict | None = None  # skate before / after when the feet were locked; the content's stance slide
    content_joints: list[str | None] | None = None  # the content rig's name of each model joint
    style_joints: list[str | None] | None = None  # the style rig's
    shaped: bool = False  # positions already on `body` (locking the feet keeps every bone): not shaped again
    markers: MarkerAttachment | None = None  # the content's lab markers, which a position file carries
    pieces: int = 1  # the long take's pieces it was restyled in (`Stylizer.take_pieces`)
    repeated: bool = False  # those pieces are its take's repetitions, each restyled as a take (`repeated_takes`)
    content_reach: float | None = None  # metres its content clip's root goes from where it starts (`root_path`)
    content_travels: bool = False  # its content clip goes somewhere (`Placement.travels`): a short walk's reach


class Stylizer:
    """A model's outputs as `dlord stylize` writes them. Settings are the command's: --smooth, --skeleton,
    --duration / --frames / --fps, --fix-feet (None = auto: when the model has foot joints); `max_frames` refuses
    an output longer than that (a typo in --fps or --frames must not take all the memory)."""

    def __init__(self, engine: Engine, *, smooth: float | str = "auto", skeleton: str = "auto",
                 duration: str = "auto", frames: int | None = None, fps: float | None = None,
                 fix_feet: bool | None = None, max_frames: int | None = None, transfer: str = "auto",
                 strength: float = 1.0, guidance: float = 1.0, examples: tuple[str, ...] = ("style", "content")):
        if skeleton not in (*SKELETONS, "auto"):
            raise ValueError(f"unknown skeleton choice '{skeleton}' (choose from {', '.join(SKELETONS)})")
        if duration not in (*DURATIONS, "auto"):
            raise ValueError(f"unknown duration choice '{duration}' (choose from {', '.join(DURATIONS)}, auto)")
        if duration == "auto":  # a person's retargeted take keeps B's timing; a style changes the tempo
            duration = "content" if engine.class_is_identity else "predicted"
        if fix_feet is None:  # auto: lock the feet wherever the model knows them (generated feet slide ~3x real)
            fix_feet = bool(foot_indices(engine.bundle.joint_names))
        if fix_feet and not foot_indices(engine.bundle.joint_names):
            raise FormatError(None, "--fix-feet: the model's skeleton has no known foot joints "
                                    f"(looked for {', '.join(n for pair in FOOT_JOINTS for n in pair)})")
        self.engine, self.skeleton, self.duration = engine, resolve_skeleton(engine, skeleton, examples), duration
        self.transfer, self.transfer_why = resolve_transfer(engine, transfer)
        if not np.isfinite(strength) or strength < 0:
            raise ValueError(f"style strength must be a finite number >= 0, not {strength}")
        self.strength = float(strength)
        if not np.isfinite(guidance) or guidance < 0:
            raise ValueError(f"class guidance must be a finite number >= 0, not {guidance}")
        self.guidance = float(guidance)
        self.skeleton_asked = skeleton
        self.frames, self.fps, self.fix_feet, self.max_frames = frames, fps, fix_feet, max_frames
        self.smooth_asked, self.sigma = smooth, smoothing_sigma(engine, smooth)
        self.sigma_seconds = smoothing_seconds(engine) if smooth == "auto" else None
        # the residual transfer keeps B's timing where the output keeps B's duration (a person's take, or
        # --duration content), and takes the generated steps where the style sets the tempo (`timewarp`)
        self.style_timing = self.transfer == "residual" and duration == "predicted" and frames is None
        # --duration content on a decoded output the style makes much longer: the style's tempo, cut to the clip's
        # length (played in it, the model's 12-s elderly walk made the 2.7-s Xia walk's feet skate 0.4-0.8 m/s)
        self.cuts = self.transfer == "decode" and duration == "content" and frames is None
        self.priors = PriorCache()  # outputs onto one content rig share its resampled prior (`write`)

    # ------------------------------------------------------------------------------------------- codes
    def job_codes(self, jobs: list[Job], chunk: int = 256) -> Codes:
        """Per job: the weighted mix of the style clips' class codes and the content clip's content and AU codes,
        one encoder pass over the distinct clips."""
        return self.encode_jobs(jobs, chunk)[0]

    def encode_jobs(self, jobs: list[Job], chunk: int = 256) -> tuple[Codes, Codes]:
        """(`job_codes`, each job's content clip's own codes: what the residual transfer subtracts)."""
        distinct: dict[int, int] = {}
        clips: list[Clip] = []
        for styles, _, content in jobs:
            for clip in [*styles, content]:
                if isinstance(clip, Clip) and id(clip) not in distinct:
                    distinct[id(clip)] = len(clips)
                    clips.append(clip)
        codes = Codes.concat([self.engine.encode(clips[s:s + chunk]) for s in range(0, len(clips), chunk)])
        class_rows, content_rows = [], []
        for styles, weights, content in jobs:
            w = np.full(len(styles), 1.0 / len(styles)) if weights is None else np.asarray(weights, np.float64)
            if len(w) != len(styles):
                raise ValueError(f"{len(w)} weights for {len(styles)} style clips")
            w = w / w.sum()
            style_codes = np.stack([codes.class_[distinct[id(c)]] if isinstance(c, Clip)
                                    else self.engine.label_code(c, "class") for c in styles])
            class_rows.append((w[:, None] * style_codes).sum(0))
            content_rows.append(distinct[id(content)])
        rows = codes[content_rows]
        return Codes(np.stack(class_rows), rows.content, rows.au), rows

    def with_au(self, codes: Codes, au: str = "sample", samples: int = 1, seed: int = 0,
                repetition: np.ndarray | None = None) -> Codes:
        """Each row `samples` times with its AU codes: the same K draws for every row (so a pair draws the same
        codes alone or in a batch; its output differs from alone by the batch's float sums, ~1e-5 of the body's
        size), the content clip's own ("content"), or zeros. `repetition`: each row's
        repetition of its take (`repeated_takes`; 0 for the rest), which draws r K + k give, so that a take's
        kicks vary as a real take's do rather than play one clip again."""
        repeated = codes.repeat(samples)
        if au == "content":
            return repeated
        rounds = 1 + (int(np.max(repetition)) if repetition is not None and len(repetition) else 0)
        draws = self.engine.au_codes(au, samples * rounds, seed)
        offsets = np.zeros(len(codes), np.int64) if repetition is None else np.asarray(repetition, np.int64)
        return repeated.with_au(draws[(offsets[:, None] * samples + np.arange(samples)[None]).ravel()])

    # -------------------------------------------------------------------------------------- generation
    def generate(self, codes: Codes, chunk: int = 256, sources: Sources | None = None,
                 seconds: np.ndarray | None = None) -> np.ndarray:
        """Codes -> the generator's normalized clips [N, T, J, 3], smoothed over time (--smooth; `seconds`: each
        output's length as written, which the auto smoothing is measured in, `sigmas`). With `sources`
        (row for row: the content clip and its own codes), the output is a base plus `strength` x what the codes
        change, G(codes) - G(B's own codes): the base is B itself for --transfer residual (B's detail, and the pose
        and path the generator does not reproduce exactly, stay B's; for a model whose class is a person its steps
        follow its legs), G(B's own codes) for decode (strength 1: the generator's output as it is). Where the style
        sets the tempo (`style_timing`) B is first put on the generated clip's steps, so that B's detail and the
        difference line up. Either way the output stands on B's floor (`grounded`). The generator is given the
        class code guided away from B's own (`guided`, --guidance)."""
        out = self._decode(codes if sources is None else guided(codes, sources[1], self.guidance), chunk)
        sigma = self.sigmas(seconds, len(out))
        if sources is None:
            return smooth(out, sigma)
        clips, own = sources
        if self.transfer == "decode" and self.strength == 1.0:
            return grounded(smooth(out, sigma), clips)
        reconstructed = self._decode_distinct(own, chunk)
        if self.transfer == "decode":
            base = smooth(reconstructed, sigma)
            return grounded(base + self.strength * smooth(out - reconstructed, sigma), clips)
        base = clips
        if self.style_timing:  # B (and its reconstruction) on the generated clip's steps, so the two line up
            frames = timing_of(out, reconstructed, root_joint(body_parents(self.engine)), self.strength)
            base, reconstructed = warp(clips, frames), warp(reconstructed, frames)
        moved = grounded(base + self.strength * smooth(out - reconstructed, sigma), clips)
        if self.engine.class_is_identity:  # the class is a body: B's steps, as long as the new legs make them
            moved = steps_follow_legs(moved, clips, body_parents(self.engine),
                                      foot_indices(self.engine.bundle.joint_names))
        return moved

    def sigmas(self, seconds: np.ndarray | None, count: int) -> np.ndarray:
        """[count] smoothing sigmas in generator frames: for --smooth auto on a bundle that measured its smoothing
        in seconds, that width for each output over its `seconds` (a clip's T frames span its whole length, so a
        2-s output's generator frames are 2.5x closer in time than a 5-s one's: at one sigma in frames its jitter
        had 6x the acceleration, Xia's 1-2-s takes restyled 1.85x their own); else the one sigma, in frames."""
        if self.sigma_seconds is None or seconds is None:
            return np.full(count, self.sigma)
        seconds = np.asarray(seconds, np.float64)
        frames = self.engine.bundle.config.frames - 1
        sigma = self.sigma_seconds * frames / np.maximum(seconds, 1e-9)
        return np.where(seconds > 0, np.minimum(sigma, frames / 4), self.sigma)  # (a quarter of the clip: a line)

    def _decode_distinct(self, codes: Codes, chunk: int) -> np.ndarray:
        """`_decode` with each distinct row decoded once: a content clip's own codes repeat for each of its
        --samples and for every pair that shares it."""
        rows = np.concatenate([codes.class_, codes.content, codes.au], axis=1)
        if len(rows) == 0:
            return self._decode(codes, chunk)
        _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
        return self._decode(codes[first], chunk)[inverse.reshape(-1)]

    def _decode(self, codes: Codes, chunk: int) -> np.ndarray:
        e = self.engine
        out = [e.decode(codes.class_[s:s + chunk], codes.content[s:s + chunk], codes.au[s:s + chunk])
               for s in range(0, len(codes), chunk)]
        if not out:
            b = e.bundle
            return np.zeros((0, b.config.frames, len(b.joint_names), 3), np.float32)
        return np.concatenate(out)

    # ------------------------------------------------------------------------------------------ placing
    def timing(self, transform: ClipTransform, class_code: np.ndarray, content_code: np.ndarray,
               own_class: np.ndarray | None = None, travels: bool = False, piece: bool = False,
               asked: int | None = None) -> tuple[int, float]:
        """(frames, fps) of an output: --frames (`asked`) wins (at --fps, else the content clip's rate); else with
        --duration predicted the model's duration for these codes (when it has a duration model; given the content
        clip's own class code, as far as the clip is unusually long its length at the style's tempo,
        `Engine.output_seconds`) at the content clip's rate (or --fps); else the clip's timing, and with --duration
        content a clip that `travels`, which the style makes much longer, at the style's length, to be cut to the
        clip's (`cuts`)."""
        frames, fps = None, None
        if asked is None and (self.duration == "predicted" or self.cuts and travels):
            rate = float(self.fps) if self.fps is not None else transform.fps
            seconds = (transform.n_frames - 1) / transform.fps if transform.n_frames > 1 else 0.0
            predicted = self.engine.predicted_frames(class_code, content_code, rate, own_class, seconds, piece)
            if predicted is not None and (self.duration == "predicted"
                                          or predicted > CUT_BEYOND * transform.timing(None, self.fps)[0]):
                frames, fps = predicted, rate
        if frames is None:
            frames, fps = transform.timing(asked, self.fps)
        self.check_length(frames, fps)
        if not MIN_FPS <= fps <= MAX_FPS:  # (a content clip's own rate: a BVH Frame Time may be up to an hour)
            raise FormatError(None, f"{frames} output frames at {fps:.6g} fps: a file plays {MIN_FPS:g} to "
                                    f"{MAX_FPS:g} fps (give --fps)")
        return frames, fps

    def body(self, class_code: np.ndarray, units: str, styles: list = (), content_clip: Clip | None = None,
             weights: list[float] | None = None, frame: CanonicalFrame | None = None) -> np.ndarray | None:
        """The bone lengths [J] in `units` an output carries (--skeleton; `output_body`)."""
        return output_body(self.engine, self.skeleton, class_code, units, styles, content_clip, weights, frame)

    def timings(self, where: list[Placement], class_code: np.ndarray, content_code: np.ndarray,
                own_class: np.ndarray | None = None, pieces: np.ndarray | None = None,
                joined: list[list[int]] = ()) -> list[tuple[int, float]]:
        """(frames, fps) of each output (`timing`): per output its place, class and content codes (rows of [N, C]),
        content clip's own class code (`own_class`) and whether that clip is a piece of a longer take (`pieces`).
        `joined`: the outputs played one after another as one (a long take's pieces, a take's repetitions), over
        which --frames N is shared as their lengths without it are (`shared_frames`)."""
        travels: dict = {}  # (once per content clip; a walk in place goes as far as its steps: `walks_in_place`)
        for w in where:
            if self.cuts and id(w.motion) not in travels:
                travels[id(w.motion)] = w.travels(self.engine) or walks_in_place(
                    self.content_reach(w), content_gaits(self.engine, [w.motion], [w.joints])[0])

        def of(n: int, asked: int | None) -> tuple[int, float]:
            return self.timing(where[n].transform, class_code[n], content_code[n],
                               own_class[n] if own_class is not None else None,
                               travels.get(id(where[n].motion), False), bool(pieces is not None and pieces[n]), asked)

        timings = [of(n, self.frames) for n in range(len(where))]
        for group in joined if self.frames is not None else ():
            if len(group) > 1:
                natural = [of(n, None) for n in group]
                for n, frames in zip(group, shared_frames(self.frames, [f for f, _ in natural])):
                    timings[n] = (frames, natural[0][1])
        for group in joined:  # (a take's parts played one after another: a frame count of the whole)
            self.check_length(sum(timings[n][0] for n in group), timings[group[0]][1])
        return timings

    def check_length(self, frames: int, fps: float) -> None:
        """An output of more frames than `max_frames` refused in one line."""
        if self.max_frames is not None and frames > self.max_frames:
            raise FormatError(None, f"{frames} output frames asked for (at {fps:g} fps); at most {self.max_frames}")

    def place(self, normalized: np.ndarray, where: list[Placement], timings: list[tuple[int, float]], body: list,
              style: list, joined: tuple[list[list[int]], list[Placement]] | None = None) -> list[Stylized]:
        """Generated clips [N, T, J, 3] each into its `where`'s place, heading and (frames, fps) (`timings`), in its
        units; feet locked (--fix-feet) on the output's body, the clips' together. Per clip: its body and style
        clip (or None). `joined`: the outputs as (per output, its clips: a long take's pieces in order, `stitched`;
        per output, the whole take's place)."""
        frames = [w.frame for w in where]
        if self.skeleton == "style":  # onto the style rig's shape, the rig it is written on (IK onto a LAFAN1 style
            # clip's rig from a CMU content clip's shape: 5.7 cm mean fit error; on its own shape 0.2); a style clip
            # of markers or joint positions has no rig: a content rig carries its bones, on its own shape (on the
            # style's, a Xia CSV's bones onto a HumanIK rig: 6.2 cm mean fit error, 19.6 at most)
            frames = [f if f is None or s is None or s.frame is None or on_the_content_rig(s, w)
                      else replace(f, body_shape=s.frame.body_shape) for f, s, w in zip(frames, style, where)]
        positions = self.engine.to_source(normalized, [w.transform for w in where], [w.unit_scale for w in where],
                                          timings, frames)
        if self.cuts:  # (`cuts`: the clip's own length, from the start of the style's longer one)
            positions = [p[:w.transform.timing(None, self.fps)[0]] for p, w in zip(positions, where)]
        hips = hip_pair(self.engine.bundle.joint_names)
        if joined is not None and any(len(clips) > 1 for clips in joined[0]):  # (a long take's pieces, as one)
            groups = joined[0]
            positions = [positions[ks[0]] if len(ks) == 1 else
                         self.along_the_take([positions[k] for k in ks], joined[1][n], timings[ks[0]][1], hips)
                         for n, ks in enumerate(groups)]
            timings = [(len(p), timings[ks[0]][1]) for p, ks in zip(positions, groups)]
            body, style, where = [body[ks[0]] for ks in groups], [style[ks[0]] for ks in groups], joined[1]
        spaces = [w.space(self.engine) for w in where]
        feet = [None] * len(positions)
        counts = [len(ks) for ks in joined[0]] if joined is not None else [1] * len(positions)
        if positions:  # on B's body first (the floor is B's on its own bones), feet locked or not
            ups = [up for _, up in spaces]
            positions = shape_body(self.engine, positions, body, ups)
            contents = {id(w.motion): w for w in where if w.gait is None}  # (once per content clip)
            read = dict(zip(contents, content_gaits(self.engine, [w.motion for w in contents.values()],
                                                    [w.joints for w in contents.values()])))
            gaits = [w.gait if w.gait is not None else read[id(w.motion)] for w in where]
            if self.fix_feet:
                positions, feet = zip(*fix_feet(self.engine, positions, [fps for _, fps in timings],
                                                [units for units, _ in spaces], ups, gaits))
            else:  # (the written file's slide is printed beside its content's all the same)
                feet = [None if g.slide is None else {"content_stance_slide": g.slide} for g in gaits]
            parents, names, norm = body_parents(self.engine), self.engine.bundle.joint_names, self.engine.bundle.norm
            stands = [self.stands_on(w, s) for w, s in zip(where, style)]
            floors_of: dict = {}  # (once per clip stood on: a marker file's ankles are read from its whole clip)
            for w, (units, _) in zip(stands, spaces):
                if (id(w.motion), units) not in floors_of:
                    floors_of[id(w.motion), units] = clip_floors(w, names, units, self.fix_feet, norm)

            def floored(outputs: list[int], clips) -> list[np.ndarray]:  # (--no-fix-feet: 2.6 cm into a Mixamo
                # floor, 9.5 cm into mocapbank's)
                return [on_floor_of(p, stands[k], names, spaces[k][1], feet_out_of_it=self.fix_feet, parents=parents,
                                    fps=timings[k][1], metres=metres_per_unit(spaces[k][0], norm) or 1.0,
                                    floors=floors_of[id(stands[k].motion), spaces[k][0]])
                        for k, p in zip(outputs, clips)]

            positions = floored(range(len(positions)), positions)
            if self.fix_feet:
                positions, feet = self.locked_on_the_floor(list(positions), list(feet), gaits, timings, spaces,
                                                           floored)
            if hips is not None:  # (frame by frame: the clips end to end, in one call)
                mended = knees_forward(np.concatenate(positions), foot_indices(names), parents, hips)
                positions = np.split(mended, np.cumsum([len(p) for p in positions])[:-1])
            positions = [self.on_its_way(p, w, fps, pieces=n) for p, w, n, (_, fps) in zip(positions, where, counts,
                                                                                             timings)]
        contents = {id(w.motion): w for w in where}  # (each content clip once, however many outputs it has)
        reaches = {key: self.content_reach(w) for key, w in contents.items()}
        travels = {key: w.travels(self.engine) for key, w in contents.items()}
        if positions:
            positions, feet = self.in_place(list(positions), list(feet), where, gaits, reaches, timings, spaces)
        return [Stylized(p, fps, units, up, w.motion, s.motion if s is not None else None, b, f, w.joints,
                         s.joints if s is not None else None, shaped=True, markers=w.markers, pieces=n,
                         content_reach=reaches[id(w.motion)], content_travels=travels[id(w.motion)])
                for p, (_, fps), (units, up), w, b, s, f, n in zip(positions, timings, spaces, where, body, style,
                                                                   feet, counts)]

    def content_reach(self, where: Placement) -> float | None:
        """The farthest a content clip's root (a marker file's pelvis centre) goes over the floor from where it
        starts (`reach`), metres; None without a clip or a root."""
        path = where.root_path(self.engine)
        if path is None or len(path) < 2:
            return None
        return reach(path[:, None], 0, where.motion.units, where.motion.up_axis, self.engine.bundle.norm)

    def along_the_take(self, pieces: list[np.ndarray], take: Placement, fps: float,
                       hips: tuple[int, int] | None) -> np.ndarray:
        """A long take's outputs, piece after piece, as one clip (`stitched`) that goes the take's way at each
        piece's end (`on_the_route`: the take's root, `root_path`, over the second to the end of each of its pieces,
        `Engine.pieces`)."""
        units, up = take.space(self.engine)
        root = root_joint(self.engine.bundle.parents)
        out = stitched(pieces, root, up, fps, hips)
        path = take.root_path(self.engine)
        if path is None:
            return out
        _, floor = floor_axes(up)
        path = path[:, list(floor)]

        def spans(ends: np.ndarray, rate: float) -> list[tuple[int, int]]:  # (the way it sets off, each piece's end)
            window = max(1, int(round(HEADING_WINDOW * rate)))
            return [(0, min(int(round(START_WINDOW * rate)), int(ends[0])))] + [(max(0, b - window), b) for b in ends]

        ways = [path[b] - path[a] for a, b in spans(piece_bounds(take.motion.n_frames, len(pieces))[1:] - 1,
                                                      take.motion.fps)]
        return on_the_route(out, spans(np.cumsum([len(p) for p in pieces]) - 1, fps), ways, root, floor,
                            metres_per_unit(units, self.engine.bundle.norm) or 1.0)

    def on_its_way(self, output: np.ndarray, take: Placement, fps: float, pieces: int = 1) -> np.ndarray:
        """An output [T, J, 3] of one piece, its feet locked, turned about the vertical little by little so that it
        sets off the way its content take does (over `START_WINDOW` seconds, where it goes at `WAY_SPEED` of the
        take's speed or more there: a slow style's first shuffle has no way) and goes the take's way over the last
        half of each (`on_the_route`), turning on its planted feet; a take that turns, as it turns (`its_turns`),
        not to its last way. The generated walk drifts off its content's way: the 266 outputs of
        `bench_rotations.py`, straight walks, 2-9 degrees at the median (Xia's, up to 18). An output of a long
        take's `pieces` (more than one) went the take's way at each piece's end before its feet were locked
        (`along_the_take`): it is turned only as the take turns in between."""
        path = take.root_path(self.engine)
        if path is None:
            return output
        units, up = take.space(self.engine)
        _, floor = floor_axes(up)
        root = root_joint(self.engine.bundle.parents)
        metres = metres_per_unit(units, self.engine.bundle.norm) or 1.0
        follow = self.its_turns(output, path[:, list(floor)], take.motion.fps, fps, up, metres)

        def spans(frames: int, rate: float) -> list[tuple[int, int]]:
            last = frames - 1
            return [(0, min(int(round(START_WINDOW * rate)), last)),
                    (max(0, last - max(int(round(HEADING_WINDOW * rate)), last // 2)), last)]

        kept, ways = [], []
        for start, (a, b), (c, d) in zip((True, False) if pieces == 1 else (), spans(len(output), fps),
                                         spans(len(path), take.motion.fps)):
            way = (path[d] - path[c])[list(floor)]
            went = np.linalg.norm((output[b, root] - output[a, root])[list(floor)]) * fps / max(b - a, 1)
            if (start and went >= WAY_SPEED * np.linalg.norm(way) * take.motion.fps / max(d - c, 1)
                    or not start and follow is None):  # (a take that turns: its turns, not its last way)
                kept.append((a, b))
                ways.append(way)
        return on_the_route(output, kept, ways, root, floor, metres, np.radians(ROUTE_TURNS) / fps,
                            support_joints(output, foot_indices(self.engine.bundle.joint_names), root, up, metres),
                            follow)

    def its_turns(self, output: np.ndarray, path: np.ndarray, take_fps: float, fps: float, up: str,
                  metres: float) -> np.ndarray | None:
        """[T] radians an output [T, J, 3] of a content take that turns (`TAKE_TURNS` or more after `START_WINDOW`
        seconds, at its end or on the way: a walk there and back; its root `path` [T', 2] on the floor plane) is
        turned by at each frame beyond what `on_the_route`'s knots give, after `START_WINDOW` seconds: the take's
        turn since then less the output's own (its hips' facing, which a slowed walk keeps where its way is lost),
        the nearer way round. Styles whose walks the model learnt straight drop a walk-turn's turn (a Bandai take's
        100 degrees restyled proud: 12). None for a take that does not turn so, or stands."""
        hips = hip_pair(self.engine.bundle.joint_names)
        _, floor = floor_axes(up)
        travel = travel_headings(path, take_fps, metres)
        if hips is None or travel is None or len(output) < 3:
            return None
        headings, going = travel
        began = min(int(round(START_WINDOW * take_fps)), len(path) - 1)
        if np.abs(headings[began:] - headings[began]).max() < np.radians(TAKE_TURNS) or going.mean() < TAKE_GOES:
            return None  # (a punch's step: its way is any way)
        frames = np.arange(len(output))
        take = np.interp(np.linspace(0, len(path) - 1, len(output)), np.arange(len(path)), headings)
        own = smoothed_clips(np.unwrap(facing(output, hips, floor).astype(np.float64))[:, None],
                             HEADING_WINDOW * fps / 4)[:, 0]
        start = min(int(round(START_WINDOW * fps)), len(output) - 1)
        wanted = np.where(frames > start, (take - take[start]) - (own - own[start]), 0.0)
        # a frame's turn is at most what the take and the output's own facing turn in it and `ROUTE_TURNS` more, and
        # it comes where a foot is free to turn (the reach of frames in double support held for the next free ones:
        # turned there too, a walk there and back restyled slid 0.13 m/s), never faster than `FASTEST_TURN`, and on
        # both feet too where the output is `BEHIND` (an elderly walk in double support 85 % of its frames walked
        # 2 m off its take's way back before it had turned)
        names = self.engine.bundle.joint_names
        sides = [[j for j in foot_indices(names) if body_side(names[j]) == side] for side in ("left", "right")]
        free = ~both_feet_down(output, *sides, up, metres)
        reach = (np.radians(ROUTE_TURNS) / fps + np.abs(np.diff(take, prepend=take[0])) +
                 np.abs(np.diff(own, prepend=own[0])))
        fastest = np.radians(FASTEST_TURN) / fps
        follow, held = np.zeros(len(output)), 0.0
        for t in range(start + 1, len(output)):  # (the nearer way round: an output that turned back the other
            # way faces where the take does, and a walk there and back again needs no full turn more)
            held += reach[t]
            off = (wanted[t] - follow[t - 1] + np.pi) % (2 * np.pi) - np.pi
            if free[t] or abs(off) > np.radians(BEHIND):
                turn = np.clip(off, -min(held, fastest), min(held, fastest))
                follow[t], held = follow[t - 1] + turn, held - abs(turn) if abs(off) > abs(turn) else 0.0
            else:
                follow[t] = follow[t - 1]
        return follow

    def in_place(self, positions: list, feet: list, where: list[Placement], gaits: list[Gait], reaches: dict,
                 timings: list, spaces: list) -> tuple[list, list]:
        """Outputs whose content walks in place (`walks_in_place`) held where they start (`held_in_place`), their
        stance foot's slide read again on the model's joints (what a marker file's line says; a rig's is read on
        the written file)."""
        held = [k for k, (w, g) in enumerate(zip(where, gaits)) if walks_in_place(reaches[id(w.motion)], g)]
        if not held:
            return positions, feet
        root, names = root_joint(self.engine.bundle.parents), self.engine.bundle.joint_names
        for k in held:
            positions[k] = held_in_place(positions[k], root, spaces[k][1])
        slides = gaits_of(self.engine, [Motion(positions[k], list(names), self.engine.bundle.parents, timings[k][1],
                                               *spaces[k]) for k in held],
                          [[names[f] for f in foot_indices(names)]] * len(held), grounded=False)
        for k, gait in zip(held, slides):
            if feet[k] is not None and gait.slide is not None:
                feet[k] = {**feet[k], "stance_slide": gait.slide}
        return positions, feet

    def locked_on_the_floor(self, positions: list, feet: list, gaits: list, timings: list, spaces: list,
                            floored) -> tuple[list, list]:
        """Outputs on their floor whose stance foot slides faster than their content's allows (`Gait.allowed`)
        locked again there (`fix_feet`) and put on the floor again (`floored`), each kept so where its foot then
        slides less: the floor raises a foot that went through it, its leg bent, after the feet were locked (a Xia
        run restyled proud: 0.02 m/s locked, 0.52 on the floor; 0.21 once locked there)."""
        from dlord.formats.body.contacts import support_speed

        joints, norm = foot_indices(self.engine.bundle.joint_names), self.engine.bundle.norm

        def slides(outputs: list[int], clips: list) -> np.ndarray:  # (the clips of one up axis at once, end to end)
            out = np.zeros(len(outputs))
            for up in dict.fromkeys(spaces[k][1] for k in outputs):
                members = [n for n, k in enumerate(outputs) if spaces[k][1] == up]
                out[members] = support_speed(
                    np.concatenate([clips[n] for n in members]), joints, [timings[outputs[n]][1] for n in members],
                    up, metres_per_unit=[metres_per_unit(spaces[outputs[n]][0], norm) or 1.0 for n in members],
                    lengths=[len(clips[n]) for n in members])
            return out

        before = slides(list(range(len(positions))), positions)
        sliding = [k for k in range(len(positions)) if before[k] > gaits[k].allowed]
        if not sliding:
            return positions, feet
        again = fix_feet(self.engine, [positions[k] for k in sliding], [timings[k][1] for k in sliding],
                         [spaces[k][0] for k in sliding], [spaces[k][1] for k in sliding], [gaits[k] for k in sliding])
        relocked = floored(sliding, [p for p, _ in again])
        for k, clip, after, (_, info) in zip(sliding, relocked, slides(sliding, relocked), again):
            if after < before[k]:
                positions[k], feet[k] = clip, info
        return positions, feet

    def stands_on(self, where: Placement, style: Clip | None) -> Placement:
        """The clip whose floor an output stands on as that clip's own takes do: for --skeleton style on a BVH style
        clip, whose HIERARCHY the file is written on, the style clip (rigs put their foot joints at their own
        heights over the floor: Bandai-Namco's toes 4.25 cm, CMU's at 0; on the content's floor a Bandai-rig output's
        toes stood 0.6 cm under its own); else, and for a lab marker content clip (whose own markers its output,
        a .trc by default, carries), its place's content clip."""
        if self.skeleton == "style" and style is not None and style.motion.skeleton is not None \
                and where.markers is None:
            return Placement.of(style)
        return where

    def shape(self, positions: np.ndarray, body: np.ndarray | None, up_axis: str = "z") -> np.ndarray:
        """Positions [T, J, 3] on `body` (bones at those lengths, the root stepping with the legs), or without
        one rigid at the generated bones' time-median lengths (`shape_body`)."""
        return shape_body(self.engine, [positions], [body], [up_axis])[0]

    # ---------------------------------------------------------------------------------- the whole path
    def stylize(self, jobs: list[Job], au: str = "sample", samples: int = 1, seed: int = 0) -> list[list[Stylized]]:
        """Class from each job's style clip(s), content from its content clip: `samples` outputs per job, placed
        like the content clip (one encoder pass and batched decoding for all jobs)."""
        if not jobs:
            return []
        pieces, repeated, parts, codes, own = self.parts_of(jobs)
        sources = (np.repeat(np.stack([piece.normalized for _, _, piece in parts]), samples, 0),
                   own.repeat(samples))
        rows = np.repeat(np.arange(len(parts)), samples)  # each generated clip's part
        where = [Placement.of(parts[p][2]) for p in rows]
        in_pieces = np.array([len(clips) > 1 and j not in repeated for j, clips in enumerate(pieces) for _ in clips],
                             bool)  # (per part: a long take's piece, at the style's tempo; a repetition is a take)
        # per output (job j, sample k, in that order): its generated clips, the pieces of its take in order (job j's
        # parts are parts[starts[j]:starts[j + 1]], part p's sample k generated clip p * samples + k)
        starts = np.cumsum([0] + [len(clips) for clips in pieces])
        outputs = [[p * samples + k for p in range(starts[j], starts[j + 1])]
                   for j in range(len(jobs)) for k in range(samples)]
        timings = self.timings(where, codes.class_[rows], codes.content[rows], own.class_[rows], in_pieces[rows],
                               outputs)
        repetition = np.concatenate([np.arange(len(clips)) if j in repeated else np.zeros(len(clips), np.int64)
                                     for j, clips in enumerate(pieces)])  # (per part)
        generated = self.generate(self.with_au(codes, au, samples, seed, repetition), sources=sources,
                                  seconds=seconds_of(timings))
        job_of = np.repeat(np.arange(len(jobs)), np.diff(starts))
        bodies = [self.body(codes.class_[starts[j]], content.motion.units, styles, content, weights)
                  for j, (styles, weights, content) in enumerate(jobs)]
        firsts = [next((c for c in styles if isinstance(c, Clip)), None) for styles, _, _ in jobs]
        placed = self.place(generated, where, timings, [bodies[job_of[p]] for p in rows],
                            [firsts[job_of[p]] for p in rows],
                            joined=(outputs, [Placement.of(jobs[n // samples][2]) for n in range(len(outputs))]))
        for j in repeated:
            for out in placed[j * samples:(j + 1) * samples]:
                out.repeated = True
        return [placed[j * samples:(j + 1) * samples] for j in range(len(jobs))]

    def parts_of(self, jobs: list[Job]) -> tuple[list[list[Clip]], dict[int, int], list[Job], Codes, Codes]:
        """How each job's content take is restyled: (per job its content's parts in order: a long take's pieces,
        `take_pieces`, a repeated action's take once a repetition, `repeated_takes`, else the take; the jobs
        repeated, {job: repetitions}; the parts as jobs of their own, in order; their codes and own codes,
        `encode_jobs`). --frames N asks for N frames of the whole, shared over its parts (`timings`), and a take it
        squeezes stays whole (`squeezed`)."""
        def encoded(pieces: list[list[Clip]]) -> tuple[list[Job], Codes, Codes]:
            parts = [(styles, weights, piece) for (styles, weights, _), clips in zip(jobs, pieces) for piece in clips]
            return (parts, *self.encode_jobs(parts))

        pieces = self.take_pieces([content for _, _, content in jobs])
        parts, codes, own = encoded(pieces)
        found = self.repeated_takes(jobs, pieces, codes, own)
        repeated = {j: count for j, (_, count) in found.items()}
        for j, (clip, count) in found.items():
            pieces[j] = [clip] * count
        whole = [j for j, clips in enumerate(pieces) if len(clips) > 1 and self.squeezed(jobs[j][2])]
        for j in whole:
            pieces[j] = [jobs[j][2]]
            repeated.pop(j, None)
        if repeated or whole:
            parts, codes, own = encoded(pieces)
        return pieces, repeated, parts, codes, own

    def squeezed(self, take: Clip) -> bool:
        """Whether --frames N asks for a take's output much faster than the take plays (N under 1/`UNLIKE` of its
        frames at the output's rate): one clip of the model's kind in N frames, not its pieces each a few frames
        long (a 650-s walk in 176 frames, 2 a piece: 194 m in 5.9 s; whole, a 5.8-s walk)."""
        if self.frames is None:
            return False
        return self.frames * UNLIKE < take.transform.timing(None, self.fps)[0]

    def repeated_takes(self, jobs: list[Job], pieces: list[list[Clip]], codes: Codes,
                       own: Codes) -> dict[int, tuple[Clip, int]]:
        """{job: (the clip of its take restyled, repetitions)} for the content takes whose output is the style's
        clip of the action played once a repetition: an action repeated on the spot (`repetitions`) whose output as
        one clip (the duration model's, `Engine.output_seconds`) would last less than one of its repetitions. One
        generated clip is one take of the style, and the style's takes may hold fewer repetitions than the user's:
        Bandai-Namco's take of three kicks restyled childish, a style learnt from Xia's single kicks, was one kick
        in 1.9 s; now three. A take longer than the model's clips is read by its first repetitions as long as the
        model's clips (`section`): cut in pieces, a take of 60 kicks came out with 8. (Each repetition cut from the
        take and restyled on its own read as another action: its 4-s kicks as runs. A style whose one clip lasts
        longer is left alone: the generator's clips of punches hold 1-4 punches, which a take of punches played
        once a punch multiplied up to 3x.) Only with --duration predicted (with `content` the output keeps the
        take's length), the decode transfer (the residual keeps the take's own repetitions, its base the take: each
        copy carried the whole take's path, three kicks on the spot went 1.9 m) and a duration model."""
        if self.duration != "predicted" or self.transfer != "decode" or not self.engine.bundle.duration:
            return {}
        found: dict[int, tuple[Clip, int, float]] = {}  # (once per content clip)
        firsts, candidates = np.cumsum([0] + [len(clips) for clips in pieces])[:-1], []
        lengths = np.array([content.motion.duration for _, _, content in jobs])
        whole = self.engine.output_seconds(codes.class_[firsts], codes.content[firsts], own.class_[firsts], lengths)
        for j, (_, _, content) in enumerate(jobs):  # (`whole`: a duration model's, which the check above ensures)
            if len(pieces[j]) == 1 and whole[j] * (2 - LAST_PART) >= lengths[j]:
                continue  # (its output outlasts any repetition: a take of two is 2 - LAST_PART of one at least)
            if id(content) not in found:
                found[id(content)] = self.repeats_of(content)
            if found[id(content)][1] > 1:
                candidates.append(j)
        lasting = {j: whole[j] for j in candidates if found[id(jobs[j][2])][0] is jobs[j][2]}  # (the take itself)
        cut = [j for j in candidates if j not in lasting]  # (a long take's section: its own codes)
        if cut:
            sections = [found[id(jobs[j][2])][0] for j in cut]
            own_sections = self.engine.encode(list({id(c): c for c in sections}.values()))
            row = {id_: k for k, id_ in enumerate(dict.fromkeys(id(c) for c in sections))}
            at = np.array([row[id(c)] for c in sections])
            lasting.update(zip(cut, self.engine.output_seconds(
                codes.class_[firsts[cut]], own_sections.content[at], own_sections.class_[at],
                np.array([c.motion.duration for c in sections]))))
        return {j: found[id(jobs[j][2])][:2] for j in candidates if lasting[j] < found[id(jobs[j][2])][2]}

    def repeats_of(self, clip: Clip) -> tuple[Clip, int, float]:
        """(the clip of a take the model reads its action from, `section`; its repetitions, `repetitions`; the
        seconds of one). A section holding repetitions of its own counts them too: a take laid end to end repeats
        as a whole most exactly, each lap of it three kicks."""
        count, seconds = self.repetitions(clip)
        section = self.section(clip, seconds) if count > 1 else clip
        if section is not clip and section.motion.duration < 2 * seconds:  # (one repetition: a lap of its own)
            within, each = self.repetitions(section)
            if within > 1:
                count, seconds = count * within, each
        return section, count, seconds

    def section(self, clip: Clip, seconds: float) -> Clip:
        """What of a take of repetitions of `seconds` the model reads its action from: the take, or for a take
        longer than the model's clips (`Engine.pieces` would cut it) its first repetitions from its first frame, as
        many as fit in the model's usual longest clip (`LONG_TAKE`'s percentile), one at least. (From the first
        move instead, the kick take's laps read as runs: the content encoder reads takes that start standing.)"""
        longest = self.engine.longest_motion()
        if longest is None or clip.motion.duration <= longest:
            return clip
        usual = longest / LONG_TAKE[1]
        frames = int(round(max(1, int(usual // seconds)) * seconds * clip.motion.fps))
        return self.engine.frames_of(clip, 0, min(max(frames, 4), clip.motion.n_frames))

    def repetitions(self, clip: Clip) -> tuple[int, float]:
        """(how many times a content clip repeats its action on the spot, the seconds of one repetition); (1, its
        length) where it does not. Its joints (metres, Z up, about `REPEAT_RATE` frames a second; the root's place
        on the floor taken out), from its first move to its last (`STILL`), repeat (`period`: a correlation of at
        least `REPEATS`; as many times as the first repetition recurs, `occurrences`), the root comes back (it goes
        less than `TRAVELLING` m/s over a repetition; a walk's strides repeat but go on), and a repetition is no
        longer than the model's usual longest clip."""
        motion, where = clip.motion, Placement.of(clip)
        once = (1, motion.duration)
        path = where.root_path(self.engine)
        joints = self.joint_paths(where)
        if path is None or joints is None or motion.n_frames < 4:
            return once
        step = max(1, int(motion.fps // REPEAT_RATE))
        norm = self.engine.bundle.norm
        poses = convert_space(joints[::step], motion.units, motion.up_axis, "m", "z", norm)
        root = convert_space(path[::step, None], motion.units, motion.up_axis, "m", "z", norm)[:, 0]
        poses[..., :2] -= root[:, None, :2]
        poses = np.nan_to_num(poses - np.nanmean(poses, axis=0))
        speed = vector_lengths(np.diff(poses, axis=0)).mean(axis=1)
        moving = np.flatnonzero(speed > STILL * np.percentile(speed, 90)) if len(speed) else np.zeros(0, int)
        if len(moving) < 4:
            return once
        active = poses[moving[0]:moving[-1] + 2]  # (the take from its first move to its last: an actor standing
        # still before and after does not repeat)
        lag, r = period(active)
        if r < REPEATS:  # (or the whole take: two kicks need a lag past two thirds of their moves)
            active = poses
            lag, r = period(active)
        if r < REPEATS:
            return once
        count = max(occurrences(active, 0, lag, REPEATS),  # (its first repetition's matches: pauses too)
                    int(np.ceil(len(active) / lag - LAST_PART)))  # (the last needs no pause after it)
        if count < 2:
            return once
        away = vector_lengths(root[lag:, :2] - root[:-lag, :2])
        seconds = lag * step / motion.fps
        longest = self.engine.longest_motion()  # (a repetition longer than the model's clips is no one action)
        if longest is not None and seconds > longest / LONG_TAKE[1]:
            return once
        if float(np.median(away)) >= TRAVELLING * seconds:
            return once
        return count, min(seconds, motion.duration / count)  # (the shorter: a style's clip of two kicks in 4.3 s
        # is no clip of one kick of the take's 4.4)

    def joint_paths(self, where: Placement) -> np.ndarray | None:
        """[T, J', 3] (float64) the content clip's joints the model reads, those it has (a lab marker file's: their
        centres), in its units and axes; None where it has none."""
        motion = where.motion
        if motion is None:
            return None
        if where.mapping is not None and where.mapping.markers is not None:
            centres = where.mapping.markers.centres(motion.positions)
            return centres[:, np.isfinite(centres).all(axis=(0, 2))]
        if where.joints is None:
            return None
        index = [motion.joint_names.index(n) for n in where.joints if n is not None and n in motion.joint_names]
        return motion.positions[:, index].astype(np.float64) if index else None

    def take_pieces(self, contents: list[Clip]) -> list[list[Clip]]:
        """Each content clip as it is restyled: a take longer than the model's clips in pieces (`Engine.pieces`) of
        about the model's duration for it (its pieces' own class and content codes, the median), so that each piece
        holds as many steps as a generated clip makes."""
        pieces = [self.engine.pieces(content) for content in contents]
        long = [k for k, clips in enumerate(pieces) if len(clips) > 1]
        if long:
            codes = self.engine.encode([piece for k in long for piece in pieces[k]])
            seconds = self.engine.predict_duration(codes.class_, codes.content)
            starts = np.cumsum([0] + [len(pieces[k]) for k in long])
            for k, a, b in zip(long, starts[:-1], starts[1:]) if seconds is not None else ():
                usual = max(float(np.median(seconds[a:b])), SHORTEST_PIECE)
                count = int(round(contents[k].motion.duration / usual))
                if count > len(pieces[k]):
                    pieces[k] = self.engine.pieces(contents[k], count)
        return pieces

    def label_gait(self, content: str) -> Gait:
        """What the feet of a content label's takes do (`Gait`: the share of frames a foot is on the floor), which
        a label-only sample has no content clip to read from: read from the model's own reconstructions of its
        training takes of that label (their stage-1 codes, at their own lengths, at the origin), at most
        `LABEL_TAKES` of them spread over the training set. With none (`Gait()`) no sample was put on its feet:
        the styles learnt from a few short takes floated (a proud walk had a foot within 3 cm of the floor on 39 %
        of frames, real walks on 100 %)."""
        bundle = self.engine.bundle
        if content not in bundle.content_names or not len(bundle.train_n_frames) or bundle.mode == "lord":
            return Gait()  # (a LORD model's content codes are its training clips', one each: no takes of a label)
        takes = np.flatnonzero(bundle.train_content_labels == bundle.content_names.index(content))
        if not len(takes):
            return Gait()
        takes = takes[np.unique(np.linspace(0, len(takes) - 1, min(len(takes), LABEL_TAKES)).round().astype(int))]
        codes = Codes(bundle.table("class")[bundle.train_class_labels[takes]],
                      bundle.table("content")[bundle.train_content_labels[takes]], bundle.table("au")[takes])
        timings = [(int(bundle.train_n_frames[k]), float(bundle.train_fps[k])) for k in takes]
        transform, frame = self.engine.default_transform(content), self.engine.sample_frame()
        positions = self.engine.to_source(self.generate(codes, seconds=seconds_of(timings)), [transform] * len(takes),
                                          [1.0] * len(takes), timings, [frame] * len(takes))
        units, up = Placement(transform, frame=frame).space(self.engine)
        share = grounded_share(np.concatenate(positions), foot_indices(bundle.joint_names), up,
                               metres_per_unit=metres_per_unit(units, bundle.norm) or 1.0,
                               lengths=[len(p) for p in positions])
        share = float(np.mean(share))
        return Gait(grounded=share) if share > STANDING else Gait()

    def sample(self, class_code: np.ndarray, content: str, count: int, seed: int = 0,
               style_clip: Clip | None = None) -> list[Stylized]:
        """`count` clips of one class code and the model's `content` label with distinct AU samples (`dlord sample`):
        at the origin, at the label's training timing, their feet doing what the label's takes do (`label_gait`).
        A content clip is restyled by `stylize`, a long take in pieces."""
        content_code = self.engine.label_code(content, "content")
        codes = self.with_au(Codes(class_code[None], content_code[None], np.zeros((1, 0))), "sample", count, seed)
        where = Placement(self.engine.default_transform(content), frame=self.engine.sample_frame(),
                          gait=self.label_gait(content))
        units, _ = where.space(self.engine)
        body = self.body(class_code, units, [style_clip] if style_clip else [], frame=where.frame)
        timings = self.timings([where] * count, np.repeat(class_code[None], count, 0),
                               np.repeat(content_code[None], count, 0))
        return self.place(self.generate(codes, seconds=seconds_of(timings)), [where] * count, timings,
                          [body] * count, [style_clip] * count)

    def write(self, out: Stylized, path: str, source: str = "") -> tuple[dict, Motion]:
        """Write an output by the extension of `path` ('-' = CSV on stdout): BVH on a real rig by inverse
        kinematics, positions otherwise. Returns what was written and the Motion."""
        (written,) = self.write_many([out], [path], [source])
        if isinstance(written, FormatError):
            raise written
        return written

    def write_many(self, outputs: list[Stylized], paths: list[str],
                   sources: list[str] | None = None) -> list[tuple[dict, Motion] | FormatError]:
        """`write` for many outputs at once (outputs onto one rig share their inverse kinematics, `write_outputs`):
        for each, what was written and the Motion, or the FormatError that kept it from being written."""
        files = [OutputFile(out.positions, path, out.fps, out.units, out.up_axis, out.content, source, out.style,
                            out.body, out.content_joints, out.style_joints, out.shaped, out.markers)
                 for out, path, source in zip(outputs, paths, sources or [""] * len(outputs), strict=True)]
        results = write_outputs(self.engine, files, self.skeleton, self.priors)
        for out, result in zip(outputs, results):
            if isinstance(result, FormatError):
                continue
            info = result[0]
            info["skeleton_why"] = skeleton_reason(self.engine, self.skeleton_asked, self.skeleton)
            if out.content is not None:  # label-only samples have no content clip to transfer onto
                info["transfer"], info["transfer_why"] = self.transfer, self.transfer_why
                info["guidance"] = self.guidance
                info["seconds"] = result[1].duration
                info["content_seconds"] = out.content.duration
                info["duration"] = "predicted" if self.frames is None and self.duration == "predicted" else "given"
                info["pieces"] = out.pieces
                if out.repeated:
                    info["repetitions"] = out.pieces
                info["reach_m"] = reach(out.positions, root_joint(self.engine.bundle.parents), out.units,
                                        out.up_axis, self.engine.bundle.norm)
                if out.content_reach is not None:
                    info["content_reach_m"] = out.content_reach
                    info["leaves_the_spot"] = (out.content_reach < ON_THE_SPOT <= info["reach_m"] / 2
                                               and info["reach_m"] >= TRAVELLING * info["seconds"]
                                               and not out.content_travels)
            if out.feet:  # (what the file says, `_written`'s, where it was read there)
                info.update({key: value for key, value in out.feet.items() if key not in info})
        return results


def on_the_content_rig(style: Clip, where: Placement) -> bool:
    """Whether --skeleton style writes the style's body on the content clip's rig: a style clip of markers or joint
    positions (no rig of its own) and a content clip with one (a BVH, an FBX)."""
    return style.motion.skeleton is None and where.motion is not None and where.motion.skeleton is not None


def walks_in_place(content_reach: float | None, gait: Gait) -> bool:
    """Whether a content clip walks (or runs) in place, as a game's locomotion clip is exported (Mixamo's "In
    Place") or a treadmill trial is captured: its root stays on the spot (`ON_THE_SPOT`) while the foot bearing its
    weight slides back at a travelling speed (`TRAVELLING`). Its output stays where it starts too (`held_in_place`):
    it walked away, 10 m from an in-place CMU walk, warned of as an action the model does not know."""
    return (content_reach is not None and content_reach < ON_THE_SPOT and gait.slide is not None
            and gait.slide >= TRAVELLING)


def held_in_place(positions: np.ndarray, root: int, up_axis: str) -> np.ndarray:
    """An output [T, J, 3] with its `root` joint's way over the floor from its first frame taken off every joint:
    it steps where it starts, its stance foot sliding back as its in-place content's does (`walks_in_place`)."""
    away = positions[:, root] - positions[:1, root]
    away[:, "xyz".index(up_axis.lower())] = 0
    return positions - away[:, None]


CUT_BEYOND = 1.5  # --duration content: a style's length this many times the clip's is cut to it, not squeezed
REPEAT_RATE = 30.0  # frames a second about which `repetitions` reads a take at (every k-th frame of a faster one)
LAST_PART = 0.25  # of a repetition: a take's last one that ends sooner, with no pause after it, still counts
STILL = 0.2  # of a take's 90th-percentile pose speed: below it the actor stands still (`repetitions` reads a take
# from its first move to its last)
REPEATS = 0.8  # the correlation of a take's pose with itself one repetition later above which it repeats an action
# (`repetitions`: Bandai-Namco's takes of kicks 0.90, of punches 0.90; its waves 0.12-0.52, a bow none)
ON_THE_SPOT = 1.0  # metres: a content clip whose root never goes this far from where it starts is on the spot, and
# an output of it that goes twice as far, at `TRAVELLING` m/s at least, leaves it (`reach`): an action the model
# does not know read as one that travels (a Mixamo turn on the spot, its root 0.9 m from its start at most, read as
# walk-turn-left: outputs 3.3-7.5 m; Bandai-Namco's bows restyled 0.2-1.1 m; a walk there and back is no spot, nor
# a walk under a second long, which goes less far, but at a walk's speed: `Placement.travels`)
TRAVELLING = 0.3  # m/s of a content clip's root, first frame to last: it goes somewhere (the Xia subset's walks
# 0.9-1.4, runs 1.4-2.3, forward jumps 0.6-0.9; its punches and kicks 0.02-0.10)

LABEL_TAKES = 32  # training takes of a content label its label samples' gait is read from (`Stylizer.label_gait`)
# ... and the share of their frames with a foot on the floor above which its samples are held to it: a walk's, a
# kick's, a bow's (the built-in model's takes 0.64-1.00); not a take that leaves the floor, whose flight putting
# the sample on its feet pulls down (`on_the_ground`: runs 0.495, jumps 0.42, dashes 0.38; its jumps' 15-76 cm
# flights fell to 3-65 cm with the jump's gait). Midway between its runs and its kicks, so a retrained model's runs
# do not land on the other side of it.
STANDING = 0.57

TOE_DIP = 0.01  # metres a foot may dip into the floor, as a toe rolling at push-off does, before its leg bends


class Floors(NamedTuple):
    """Where an output's clip stands (`clip_floors`): the model's joints its rig has (`shared`), their floor, its
    feet's floor (those of them that are foot joints; NaN without any), and its ankles' floor (NaN where not asked
    for or not known)."""

    shared: list[int]
    floor: float
    feet: float
    ankles: float


def clip_floors(where: Placement, joint_names: list[str], units: str | None = None, ankles: bool = False,
                norm: dict | None = None) -> Floors:
    """`Floors` of the clip an output stands on (`Stylizer.stands_on`; a label-only sample: every joint, height 0),
    read along its own up axis, in `units` (the output's; None: the clip's own), with its ankles' floor when `ankles`
    (a lab marker file's, where no marker is an ankle, as its mapping makes them)."""
    if where.motion is None:
        return Floors(list(range(len(joint_names))), 0.0, 0.0, float("nan"))
    axis = "xyz".index(where.motion.up_axis.lower())
    index = {name: j for j, name in enumerate(where.motion.joint_names)}
    shared = [i for i in range(len(joint_names)) if where.joints is not None and where.joints[i] in index]
    floor = floor_height(where.motion.positions, [index[where.joints[i]] for i in shared], axis) if shared else 0.0
    feet = [index[where.joints[i]] for i in foot_indices(joint_names) if i in shared]
    feet_floor = floor_height(where.motion.positions, feet, axis) if feet else float("nan")
    ankle_floor, own = float("nan"), ankle_indices(joint_names)
    if ankles and own and all(i in shared for i in own):
        ankle_floor = floor_height(where.motion.positions, [index[where.joints[i]] for i in own], axis)
    elif ankles and own and where.mapping is not None and where.frame is not None:
        canonical = from_canonical(canonical_body(where.motion, where.mapping)[0].positions, where.frame)
        ankle_floor = floor_height(canonical, own, axis)
    units = units or where.motion.units
    src, dst = metres_per_unit(where.motion.units, norm), metres_per_unit(units, norm)
    scale = src / dst if src and dst and where.motion.units != units else 1.0  # (another up axis keeps heights)
    return Floors(shared, floor * scale, feet_floor * scale, ankle_floor * scale)


def on_floor_of(positions: np.ndarray, where: Placement, joint_names: list[str], up: str, *,
                feet_out_of_it: bool = False, parents=None, fps: float | None = None,
                metres: float = 1.0, floors: Floors | None = None) -> np.ndarray:
    """An output [T, J, 3] (the model's joints, in the content clip's units and axes, on its final body) moved
    along `up` to stand on the floor of the clip `where` holds (the content clip; for an output on the style clip's
    rig the style clip, `Stylizer.stands_on`) (`floor_height` of the joints both have: whatever touches the
    floor, the feet of a walk, the knee of a kneel, whose ankles stand off it: MotionBuilder's kneeling take
    floated 7 cm with the feet alone). `grounded` did this before the output took the content rig's bone lengths,
    which move its feet again (a Mixamo walk's stance foot 1 cm into the floor, a toe 4 cm). A label-only sample
    (no content clip) stands on its frame's ground plane, height 0: its root was put at the origin, the feet a leg
    length under the floor. Without shared foot joints (or the content rig's names of the model's joints), as it
    is. `feet_out_of_it` (--fix-feet): no higher than its ankles stand on that clip's ankles' floor either (the
    lowest point of a walk is a toe at push-off, which a rig's feet's pitch moves, `onto_body`: the stance foot of an
    output on a flatter-footed rig than the training body's floated over it, Mixamo ankles 1.0-2.7 cm, a lab walk's
    heel markers 4 cm), and no foot sinks into the floor by more than `TOE_DIP` (`out_of_the_floor`: a leg that
    goes through it bends to stand on it, by the model's `parents`, at `fps`, `metres` per unit). `floors`: that
    clip's in the output's units (`clip_floors`; None: read here, in the clip's own), once for all the outputs on it."""
    if not len(positions) or (where.motion is not None and where.joints is None):
        return positions
    axis = "xyz".index(up.lower())
    shared, floor, feet_floor, ankle_floor = floors or clip_floors(where, joint_names, ankles=feet_out_of_it)
    feet = [i for i in foot_indices(joint_names) if i in shared]
    if not feet:
        return positions
    lift = floor - floor_height(positions, shared, axis)
    ankles = ankle_indices(joint_names)
    if feet_out_of_it and where.motion is not None and ankles:  # and no higher than its ankles stand on the clip's
        lift = np.fmin(lift, ankle_floor - floor_height(positions, ankles, axis))
    if not np.isfinite(lift):
        return positions
    out = np.array(positions, np.float32)
    out[..., axis] += lift
    if not feet_out_of_it:
        return out
    if parents is None or fps is None:
        raise ValueError("feet kept out of the floor need the model's parents and the output's fps")
    # (its feet's floor: a kneel's floor is its knee's, and on a rig without toes the ankles stand 10 cm over it; an
    # output's ankle that went 8 cm under its others' stand was kept above the knee's, MotionBuilder's toe tips 16 cm
    # into the floor)
    return out_of_the_floor(out, feet, parents, np.fmax(floor, feet_floor), fps, up, metres,
                            tolerance=TOE_DIP).astype(np.float32)


TRANSITION = 0.5  # seconds over which a long take's piece eases from where the one before it ended (`stitched`)


def net_travel(positions: np.ndarray, root: int, units: str, up_axis: str, norm: dict | None = None) -> float:
    """Metres a clip's [T, J, 3] `root` joint goes over the floor, first frame to last."""
    from .retarget import root_travel

    ends = np.asarray(positions)[[0, -1]][:, [root]].astype(np.float64)
    return float(root_travel(convert_space(ends, units, up_axis, "m", "z", norm))[0])


def reach(positions: np.ndarray, root: int, units: str, up_axis: str, norm: dict | None = None) -> float:
    """The farthest a clip's [T, J, 3] `root` joint goes over the floor from where it starts, metres."""
    metres = convert_space(np.asarray(positions)[:, [root]].astype(np.float64), units, up_axis, "m", "z", norm)
    return float(vector_lengths(metres[:, 0, :2] - metres[:1, 0, :2]).max())


def shared_frames(total: int, lengths: list[int]) -> list[int]:
    """`total` frames shared over clips played one after another in proportion to their `lengths` (largest
    remainders; 2 at least each, so that a clip has a length): --frames N of a long take restyled in pieces, which
    held the take whole, one generated clip slowed over its length."""
    lengths = np.maximum(np.asarray(lengths, np.float64), 1.0)
    share = total * lengths / lengths.sum()
    frames = np.maximum(np.floor(share).astype(np.int64), 2)
    for k in np.argsort(frames - share)[:max(0, total - int(frames.sum()))]:
        frames[k] += 1
    while frames.sum() > total and (frames > 2).any():
        frames[np.argmax(frames)] -= 1
    return [int(f) for f in frames]


def stitched(clips: list[np.ndarray], root: int, up: str, fps: float,
             hips: tuple[int, int] | None = None) -> np.ndarray:
    """A long take's outputs, piece after piece [T_k, J, 3], as one clip: each piece turned about the vertical to
    face as the one before it ended (by the `hips` joints' line; each was placed in its piece of the take's heading,
    and turns as its own steps take it: a CMU climb's second piece started half a turn from where the first ended,
    its joints at 16 m/s through the seam) and moved along the floor to go on one step from where that one ended,
    and its first `TRANSITION` seconds eased from the pose the one before would have reached (the difference
    between them decaying to nothing, an inertialized transition), so no joint jumps."""
    _, floor = floor_axes(up)
    out = [np.asarray(clips[0], np.float32)]
    ease = max(1, int(round(TRANSITION * fps)))
    for clip in clips[1:]:
        before, clip = out[-1], np.array(clip, np.float32)
        velocity = before[-1] - before[-2] if len(before) > 1 else np.zeros_like(before[-1])
        if hips is not None:
            turn = facing(before[-1], hips, floor) - facing(clip[0], hips, floor)
            clip = _turned(clip, np.full(len(clip), turn), root, floor)
        clip[..., floor] += (before[-1, root] + velocity[root] - clip[0, root])[floor]
        n = min(ease, len(clip))
        weight = 0.5 * (1.0 + np.cos(np.pi * np.arange(n) / n))  # (1 at the seam, 0 after it)
        clip[:n] += weight[:, None, None] * (before[-1] + velocity - clip[0])[None]
        out.append(clip)
    return np.concatenate(out)


START_WINDOW = 2.0  # seconds from a long take's first frame over which `along_the_take` reads the way it sets off
ROUTE_TURNS = 3.0  # degrees a second an output of one piece is turned at most (`on_its_way`), on its planted feet
# (`support_joints`): at 45 a Bandai walk-turn restyled proud turns as its content (47 and 75 degrees, against 4
# and 25 here and 96 in the content), but the stance feet of a turn on the spot and of a HumanIK take slid 0.02-0.03
# m/s at the median and up to 0.17 (bench_slide: 0.013-0.014, up to 0.09 here)
WAY_SPEED = 0.4  # of its take's speed as it sets off: an output of one piece slower there has no way there
# (`on_its_way`: a CMU walk restyled sexy shuffled its first 2 s a step back and to the side, and was turned 60 degrees)
SHORTEST_PIECE = 2.0  # seconds: a long take's pieces are no shorter, whatever the duration model says (`take_pieces`)
FASTEST_TURN = 360.0  # degrees a second `its_turns` turns an output at most, a reach held over double support
# spent at this rate: spent in one free frame after a stand, CMU 01_01's jumps restyled turned 101 degrees in one
# frame, the pelvis 0.3-0.75 m (every style)
BEHIND = 45.0  # degrees an output facing this far from where its take goes turns on both feet too (`its_turns`)
TAKE_TURNS = 30.0  # degrees a content take turns after its first seconds for its output to turn as it turns,
TAKE_GOES = 0.7  # where it goes `HEADING_TRAVEL` a `HEADING_WINDOW` in this share of its frames (`Stylizer.its_turns`)
HEADING_WINDOW, HEADING_TRAVEL = 1.0, 0.2  # the seconds to a long take's piece's end over which `on_the_route`
# reads the way the take and its output go; the metres the root must go in them for it to have a way


def facing(poses: np.ndarray, hips: tuple[int, int], floor) -> float | np.ndarray:
    """The angle (radians, about the vertical) of the hip line in the floor plane: of a pose [J, 3] (a float), or
    of each of poses [..., J, 3]."""
    line = poses[..., hips[1], :] - poses[..., hips[0], :]
    angle = np.arctan2(line[..., floor[1]], line[..., floor[0]])
    return float(angle) if angle.ndim == 0 else angle


def travel_headings(path: np.ndarray, fps: float, metres_per_unit: float) -> tuple[np.ndarray, np.ndarray] | None:
    """([T] the unwrapped angle (radians) of the way a root path [T, 2] (floor plane) goes over the `HEADING_WINDOW`
    about each frame, held over the frames where it goes less than `HEADING_TRAVEL` there; [T] whether it goes that
    far), or None where it never does."""
    half = max(1, int(round(HEADING_WINDOW * fps / 2)))
    frames = np.arange(len(path))
    went = (path[np.minimum(frames + half, len(path) - 1)] - path[np.maximum(frames - half, 0)]).astype(np.float64)
    going = np.linalg.norm(went, axis=1) * metres_per_unit >= HEADING_TRAVEL
    moving = np.flatnonzero(going)
    if not len(moving):
        return None
    angles = np.unwrap(np.arctan2(went[moving, 1], went[moving, 0]))
    return angles[np.clip(np.searchsorted(moving, frames), 0, len(moving) - 1)], going


def on_the_route(clip: np.ndarray, spans: list[tuple[int, int]], ways: list[np.ndarray], root: int, floor,
                 metres_per_unit: float, fastest: float | None = None, pivots: np.ndarray | None = None,
                 follow: np.ndarray | None = None) -> np.ndarray:
    """An output [T, J, 3] (a long take's pieces `stitched`, or one clip: `Stylizer.on_its_way`) turned about the
    vertical, little by little, so that over each of its `spans` (frames a to b: the first seconds, and the
    `HEADING_WINDOW` seconds to each piece's end) it goes the way the take went over its own (`ways`: its root's
    step, in the output's floor plane): its route turns as the take's, where each piece's own drift of a few
    degrees, carried on from piece to piece, took a 73-s straight walk restyled proud 40 m off to one side. The
    angle grows linearly from 0 at the first frame from span end to span end; a span where the output or the take
    goes nowhere (less than `HEADING_TRAVEL`) sets none. `fastest`: the radians a frame the angle may change at most
    (a clip whose feet are locked: the turn slides a planted foot about the root). `follow` [T]: radians each frame
    is turned by beyond that (`Stylizer.its_turns`)."""
    knots, angles = [0], [0.0]
    for (a, b), way in zip(spans, ways):
        went = (clip[b, root] - clip[a, root])[list(floor)].astype(np.float64)
        if min(np.linalg.norm(went), np.linalg.norm(way)) * metres_per_unit >= HEADING_TRAVEL:
            knots.append(b)
            angles.append(float(np.arctan2(way[1], way[0]) - np.arctan2(went[1], went[0])))
    if len(knots) == 1 and follow is None:
        return clip
    angles = np.unwrap(np.asarray(angles))
    if fastest is not None:
        for k in range(1, len(angles)):
            reach = fastest * (knots[k] - knots[k - 1])
            angles[k] = np.clip(angles[k], angles[k - 1] - reach, angles[k - 1] + reach)
    turned = np.interp(np.arange(len(clip)), knots, angles) + (0.0 if follow is None else follow)
    return _turned(np.asarray(clip, np.float32), turned, root, floor, pivots)


def _turned(clip: np.ndarray, angles: np.ndarray, root: int, floor, pivots: np.ndarray | None = None) -> np.ndarray:
    """A clip [T, J, 3] turned about the vertical by `angles` [T] (radians) at each frame: every pose about its
    root, and the root's steps from frame to frame by the angle of the frame they go to (its first frame stays).
    `pivots` [T - 1]: the joint each step turns about (a planted foot, which then stays where it is; the root where
    none), so that a body whose feet are locked turns on them."""
    a, b = floor
    cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
    x, y = clip[..., a] - clip[:, root, None, a], clip[..., b] - clip[:, root, None, b]
    ground = clip[:, root][:, [a, b]].astype(np.float64)  # the root's way
    pivot = ground[:-1] if pivots is None else clip[np.arange(len(clip) - 1), pivots][:, [a, b]].astype(np.float64)

    def rotated(k: slice, v: np.ndarray) -> np.ndarray:
        return np.stack([cos[k, 0] * v[:, 0] - sin[k, 0] * v[:, 1], sin[k, 0] * v[:, 0] + cos[k, 0] * v[:, 1]], 1)

    # the pivot stays: its offset from the root at the step's first frame turned by that frame's angle, less its
    # offset from the root at the next frame turned by the next's (about the root: the root's step turned)
    steps = rotated(slice(0, -1), pivot - ground[:-1]) - rotated(slice(1, None), pivot - ground[1:])
    path = np.concatenate([ground[:1], ground[0] + np.cumsum(steps, axis=0)])
    out = clip.copy()
    out[..., a] = path[:, None, 0] + cos * x - sin * y
    out[..., b] = path[:, None, 1] + sin * x + cos * y
    return out


def grounded(clips: np.ndarray, on: np.ndarray) -> np.ndarray:
    """Clips [N, T, J, 3] (Z up) moved up or down so that each one's lowest point is that of `on`'s clip: a body
    the class makes longer-legged would reach below B's floor (a body no training saw: 120 mm from the truth,
    26 mm grounded), and a decoded clip floats or sinks by what the generator misses of the height."""
    lift = on[..., 2].min(axis=(1, 2)) - clips[..., 2].min(axis=(1, 2))
    out = np.array(clips, np.float32)
    out[..., 2] += lift[:, None, None]
    return out


def steps_follow_legs(clips: np.ndarray, sources: np.ndarray, parents: np.ndarray, feet: list[int]) -> np.ndarray:
    """Clips [N, T, J, 3] moved in the ground plane so that each root follows its source clip's path, scaled about
    its first frame by the legs' ratio (the clip's over the source's): the classical retargeting rule, for models
    whose class is a person. (Adding the generator's path difference instead missed the truth's stride by 3.1 %
    on seen bodies and 1.3 % on a new one, against 0.0 % this way: docs/RESULTS_RETARGETING.md.)"""
    root = root_joint(parents)
    out = np.array(clips, np.float32)
    for n in range(len(out)):
        ratio = leg_ratio(body_lengths(sources[n], parents), body_lengths(out[n], parents), parents, feet)
        path = sources[n, :, root, :2]
        out[n, ..., :2] += (path[:1] + ratio * (path - path[:1]) - out[n, :, root, :2])[:, None]
    return out


def resolve_skeleton(engine: Engine, skeleton: str, examples: tuple[str, ...] = ("style", "content")) -> str:
    """--skeleton auto: the style clip's body for a model whose class is a person (retargeting), the content
    clip's rig for a style model (a user's own character keeps its skeleton); the generated body where that role
    is a label, not a file (`examples`: the roles given as files; a label sample); other choices as given."""
    if skeleton != "auto":
        return skeleton
    chosen = "style" if engine.class_is_identity else "content"
    return chosen if chosen in examples else "generated"


def resolve_au(engine: Engine, au: str, samples: int = 1) -> tuple[str, str]:
    """(AU mode, why) for --au: auto = the content clip's own AU code for a model whose class is a person (the
    output is B's performance on A's body), a sampled one for a style model or for several --samples."""
    if au != "auto":
        return au, f"--au {au}"
    if engine.class_is_identity and samples == 1:
        return "content", "auto: the model's class is a person, so the output keeps the content clip's own AU code"
    return "sample", "auto: a sampled AU code (a new take)" + (" for each of --samples" if samples > 1 else "")


def resolve_transfer(engine: Engine, transfer: str) -> tuple[str, str]:
    """(transfer mode, why) for --transfer: auto = residual for a model whose class is a person (the output is B's
    own performance, so the generator's reconstruction error must not land in it), plain decoding for a style
    model (on other rigs and on the 19-style judges the residual keeps too much of B: docs/RESULTS.md (f))."""
    if transfer not in (*TRANSFERS, "auto"):
        raise ValueError(f"unknown transfer choice '{transfer}' (choose from {', '.join(TRANSFERS)}, auto)")
    if transfer != "auto":
        return transfer, f"--transfer {transfer}"
    if engine.class_is_identity:
        return "residual", "auto: the model's class is a person, so the output is B plus what A's class changes"
    return "decode", "auto: a style model decodes the codes"


def guided(codes: Codes, own: Codes, guidance: float) -> Codes:
    """`codes` with their class codes moved to own + guidance x (class - own), row for row (`own`: each row's
    content clip's own codes; --guidance): 1 leaves them as they are, 0 is the content clip's own class, above 1 a
    step past the style, away from the content's own, as classifier-free guidance steps (the generator keeps traces
    of B's style in B's content code). Measured in docs/RESULTS.md (ad): at 1.2-1.3 the Bandai-Namco test pairs'
    content FID 40 -> 31 and style +0.01 by every judge, but the rig rows' walks and runs lose content by the 1D-conv
    judge (0.98-1.00 -> 0.86-0.96), so 1 is the default."""
    if guidance == 1.0:
        return codes
    return Codes(own.class_ + np.float32(guidance) * (codes.class_ - own.class_), codes.content, codes.au)


def skeleton_reason(engine: Engine, asked: str, chosen: str) -> str:
    """Why an output carries the body it does, for the printed line and --json."""
    if asked != "auto":
        return f"--skeleton {asked}"
    if chosen == "style":
        return "auto: the model's class is a person, so the output takes the style clip's body"
    if chosen == "generated":
        return "auto: no example file gives the body, so the class code's"
    return "auto: a style model keeps the content clip's rig"


DEFAULT_SMOOTH = 4.0  # generator frames (of T = 256), for bundles that did not measure their own; see `smooth`


def smoothing_sigma(engine: Engine, sigma: float | str = "auto") -> float:
    """A --smooth value: a number, or "auto" = the sigma the bundle measured at training (`choose_smoothing`)."""
    if sigma != "auto":
        return float(sigma)
    return float(engine.bundle.summary.get("smoothing", {}).get("sigma", DEFAULT_SMOOTH))


def smoothing_seconds(engine: Engine) -> float | None:
    """The width in seconds of --smooth auto's Gaussian: the bundle's sigma at the length it was measured for; None
    for a bundle that does not list its training clips (its sigma stays one number of generator frames).

    `choose_smoothing` measures the sigma on training clips as a ratio of mean accelerations in generator frames,
    where a clip's real acceleration grows with the square of its length (its T frames span all of it) and the
    generator's jitter does not: the length that ratio stands for is the clips' root-mean-square length (built-in
    model: 6.0 s, median 5.3 s)."""
    seconds = engine.bundle.train_seconds()
    rms = float(np.sqrt(np.mean(seconds ** 2))) if len(seconds) else 0.0
    if not rms > 0:
        return None
    return smoothing_sigma(engine) * rms / (engine.bundle.config.frames - 1)


def seconds_of(timings: list[tuple[int, float]]) -> np.ndarray:
    """[N] each output's length in seconds from its (frames, fps)."""
    return np.array([(frames - 1) / fps if frames > 1 and fps > 0 else 0.0 for frames, fps in timings], np.float64)


def mean_acceleration(clips: np.ndarray) -> float | None:
    """Jitter: mean |x[t+1] - 2 x[t] + x[t-1]| (Euclidean, per joint) over frames, joints and clips [N, T, J, 3]."""
    if len(clips) == 0 or clips.shape[1] < 3:
        return None
    clips = np.asarray(clips, np.float64)
    return float(vector_lengths(clips[:, 2:] - 2 * clips[:, 1:-1] + clips[:, :-2]).mean())


def smooth(normalized: np.ndarray, sigma: float | np.ndarray = DEFAULT_SMOOTH) -> np.ndarray:
    """Gaussian filter along time (axis -3 of [..., T, J, 3]), sigma in generator frames; 0 leaves it as is; an
    array of sigmas [N] filters each clip of [N, T, J, 3] with its own.

    The generator's outputs carry frame-to-frame jitter (DESIGN.md §10: acceleration 30-90x real clips; measured
    ~60x on the default model). sigma = 4 of 256 frames brings walks to ~1.5x real acceleration without moving
    the pose (reconstruction error unchanged to 1 %), measured on the example clips."""
    if np.ndim(sigma):
        sigma = np.asarray(sigma, np.float64)
        if len(np.unique(sigma)) == 1:
            return smooth(normalized, float(sigma[0])) if len(sigma) else normalized
        out = np.empty(np.shape(normalized), np.float32)
        for value in np.unique(sigma):
            out[sigma == value] = smooth(normalized[sigma == value], float(value))
        return out
    if sigma <= 0:
        return normalized
    kernel = gaussian_kernel(sigma)
    radius = len(kernel) // 2
    x = np.asarray(normalized)
    axis = x.ndim - 3
    pad = [(0, 0)] * x.ndim
    pad[axis] = (radius, radius)
    padded = np.pad(x, pad, mode="edge")
    out = np.zeros_like(x, dtype=np.float64)
    length = x.shape[axis]
    window = [slice(None)] * x.ndim
    for k, w in enumerate(kernel):
        window[axis] = slice(k, k + length)
        out += w * padded[tuple(window)]
    return out.astype(np.float32)
