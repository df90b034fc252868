"""Files -> Motion -> normalized clips -> Cache, reading in worker processes.

Each file is read, labelled by the layout, gap-filled and canonicalized in a worker (one bad file is a skip
reason, never the end of the batch; a worker that dies is retried alone to find the culprit). Clips of several
skeletons (rigs, units, up axes) read on their own joints are read again onto the canonical body (--body auto). The
main process then keeps one skeleton (`_skeleton`: joint set, units and up axis), splits, fits the scaling on the
train clips, applies it and assembles the `Cache`.
"""
from __future__ import annotations

import functools
import hashlib
import multiprocessing
import os
import warnings
from collections import Counter
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from dlord.formats.datasets.cache import Cache
from dlord.formats.errors import FormatError, FormatWarning, JointMismatch, duplicate_names
from dlord.formats.datasets.layouts import ClipLabels, FolderLayout, Layout, MixedLayout, detect_layout, make_layout
from dlord.formats.body.normalize import ClipTransform, Normalizer, NormStats
from dlord.formats.body.humanoid import PITCH, map_joints_of_run, median_shape, onto_body, without_pitch
from dlord.formats.body.skeleton import drop_static_roots
from dlord.formats.body.take import the_take
from dlord.formats.files.read_options import ReadOptions
from dlord.formats.motion import metres_per_unit, too_short
from dlord.formats.workers import start_helpers, stop, usable_cores, worker_start


@dataclass
class PreprocessOptions:
    layout: str = "auto"
    frames: int = 256
    joints: Sequence[str] | None = None  # None = the layout's default subset (all for most); [] = all joints
    hips: tuple[str, str] | None = None
    root: str | None = None
    source: str = "skeletal"  # MHAD: skeletal or optical
    max_gap: int = 30  # frames; longer marker gaps make a clip a skip
    workers: int | None = None  # None = all cores
    seed: int = 0
    method: str = "paper"
    layout_options: dict = field(default_factory=dict)  # e.g. test_subjects, test_takes, pattern, manifest
    read_options: ReadOptions = ReadOptions()  # --allow-truncated, --markers, --units, --up
    body: str = "auto"  # "rig": the files' own joints; "canonical": the humanoid body; auto: canonical for several
    # datasets (a mixed layout), a joint map or clips of several rigs, units or up axes, else rig
    joint_map: dict | None = None  # canonical -> rig joint name (`read_joint_map`), for rigs the mapping cannot place


@dataclass
class ClipResult:
    """What a worker sends back for one file."""

    path: str
    ok: bool
    reason: str = ""
    array: np.ndarray | None = None
    transform: ClipTransform | None = None
    joint_names: list[str] | None = None  # a skip for a joint the file lacks (`JointMismatch`): the file's own
    parents: np.ndarray | None = None
    bvh_template: dict | None = None
    size: int = 0
    sha256: str = ""
    gaps_filled: int = 0
    leg_metres: float | None = None  # canonical body: the clip's leg length in metres (when its units are known)
    body_shape: np.ndarray | None = None  # canonical body: the rig's body shape (`humanoid.body_shape`)


@dataclass
class PreprocessResult:
    cache: Cache
    layout_reason: str
    layout: Layout
    ignored: list[tuple[str, str]]  # files found in folders whose names are not part of the layout
    gaps_filled: dict[str, int]  # source -> filled gap count, for clips that had gaps
    styles_merged: dict[str, str]  # a class name -> the synonym it was given (`Layout.style_names`)
    body_note: str = ""  # why --body auto put the clips of one layout on the canonical body (or did not), for stderr


def motion_extensions() -> set[str]:
    from dlord.formats.registry import formats

    return {ext for spec in formats().values() if spec.reader is not None for ext in spec.extensions}


def collect_paths(sources: Iterable[str | os.PathLike], stdin_lines: Iterable[str] | None = None
                  ) -> list[tuple[Path, Path | None, bool]]:
    """(file, root it was found under, explicitly named) for each SRC: folders recursively (motion-file
    extensions only, hidden files skipped), files as given, '-' = one path per line from `stdin_lines`."""
    extensions = motion_extensions()
    found: list[tuple[Path, Path | None, bool]] = []
    for src in sources:
        if str(src) == "-":
            for line in stdin_lines or []:
                if line.strip():
                    p = Path(line.strip())
                    found.append((p, p.parent, True))
            continue
        src = Path(src)
        if src.is_dir():
            for p in sorted(src.rglob("*")):
                rel = p.relative_to(src).parts
                if p.is_file() and not any(part.startswith(".") for part in rel) \
                        and p.suffix.lower().lstrip(".") in extensions:
                    found.append((p, src, False))
        elif src.exists():
            found.append((src, src.parent, True))
        else:
            raise FormatError(src, "no such file or folder")
    unique, seen = [], set()
    for item in found:
        key = item[0].resolve()
        if key not in seen:
            seen.add(key)
            unique.append(item)
    return unique


def bvh_template(skeleton) -> dict:
    """A BvhSkeleton as a JSON-able dict (names, parents, offsets, channels, end_sites)."""
    return {"names": list(skeleton.names), "parents": [int(p) for p in skeleton.parents],
            "offsets": np.asarray(skeleton.offsets, float).tolist(), "channels": [list(c) for c in skeleton.channels],
            "end_sites": [None if e is None else np.asarray(e, float).tolist() for e in skeleton.end_sites]}


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def process_file(path: str, normalizer: Normalizer, max_gap: int, units: str | dict | None,
                 read_options: ReadOptions = ReadOptions(), body: str = "rig", static_roots: bool = True,
                 joint_map: dict | None = None) -> ClipResult:
    """Read, gap-fill and canonicalize one file; every failure (a pose of a frame or two, `too_short`, too) becomes
    a one-line reason. `units`: the files' units when the dataset knows them (one for all, or per path); body
    "canonical" maps the rig onto the humanoid body first (formats/body/humanoid.py; `joint_map` as
    `map_joints_of_run` takes it). static_roots False: a root that marks a place (`static_root_markers`:
    Bandai-Namco's joint_Root) is left out, or a model's root would be a point that never moves."""
    from dlord.formats.body.gaps import GapError, fill_gaps
    from dlord.formats.body.humanoid import canonical_body

    if isinstance(units, dict):
        units = units.get(path)

    try:
        with warnings.catch_warnings():  # what a warning says is a skip reason here
            warnings.simplefilter("ignore", FormatWarning)
            motion = the_take(read_options.read(path))  # (as `Engine.prepare` reads a clip)
        rig = motion.joint_names
        if short := too_short(motion):
            raise FormatError(path, f"{short}: no style or action to learn")
        repeated = duplicate_names(motion.joint_names)
        if repeated:
            raise FormatError(path, f"joint names occur twice or more ({', '.join(repeated[:5])}); the joint "
                                    "subset and the facing joints are chosen by name")
        template = bvh_template(motion.skeleton) if motion.skeleton is not None else None  # before the subset
        motion = normalizer.select(motion) if static_roots else drop_static_roots(normalizer.select(motion))
        gaps = 0
        if np.isnan(motion.positions).any():
            filled, report = fill_gaps(motion.positions, max_gap, motion.joint_names)
            motion.positions, gaps = filled.astype(np.float32), report.total_gaps
        if units is not None:
            motion.units = units
        leg_metres = shape = None
        if body == "canonical":
            motion, frame = canonical_body(motion, map_joints_of_run(motion, joint_map))
            template, shape = None, frame.body_shape
            leg_metres = frame.leg_length * metres_per_unit(frame.units) if metres_per_unit(frame.units) else None
        array, transform = normalizer.canonicalize(motion)
        return ClipResult(path, True, array=array, transform=transform, joint_names=motion.joint_names,
                          parents=motion.parents, bvh_template=template, size=os.path.getsize(path),
                          sha256=_sha256(Path(path)), gaps_filled=gaps, leg_metres=leg_metres,
                          body_shape=shape)
    except JointMismatch as exc:  # (another rig's clip: --body auto reads it onto the canonical body)
        return ClipResult(path, False, reason=exc.reason, joint_names=rig)
    except FormatError as exc:
        return ClipResult(path, False, reason=exc.reason)
    except GapError as exc:
        return ClipResult(path, False, reason=f"gap too long to fill: {exc}")
    except MemoryError:
        return ClipResult(path, False, reason="out of memory while reading")
    except Exception as exc:  # a reader bug on odd input must not end the batch
        return ClipResult(path, False, reason=" ".join(f"{type(exc).__name__}: {exc}".split()))


def process_chunk(paths: list[str], func: Callable[[str], ClipResult]) -> list[ClipResult]:
    """Several files per task, so that small files do not pay one round trip each."""
    return [func(p) for p in paths]


def _run_pool(paths: list[str], workers: int, chunk: int, task: Callable,
              on_done: Callable[[ClipResult], None]) -> list[str]:
    """Run `task` over `paths` in chunks; returns the paths left unfinished (in order) when a worker died."""
    if "forkserver" in multiprocessing.get_all_start_methods():
        context = multiprocessing.get_context("forkserver")  # no fork of a threaded parent (rich's refresh thread)
        context.set_forkserver_preload(["dlord.formats.datasets.preprocess", "dlord.formats.body.normalize"])
    else:
        context = multiprocessing.get_context("spawn")
    unfinished = set(paths)
    start_helpers(context)
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context, initializer=worker_start,
                               initargs=(os.getpid(),))
    try:
        futures = [pool.submit(task, paths[i:i + chunk]) for i in range(0, len(paths), chunk)]
        for future in as_completed(futures):
            for result in future.result():
                unfinished.discard(result.path)
                on_done(result)
    except BrokenProcessPool:
        pool.shutdown(wait=True)
        return [p for p in paths if p in unfinished]
    except BaseException:
        stop(pool)
        raise
    pool.shutdown(wait=True)
    return []


def run_isolated(paths: list[str], func: Callable[[str], ClipResult], workers: int,
                 on_done: Callable[[ClipResult], None]) -> None:
    """Run `func` (picklable) over every path in worker processes, calling `on_done` once per path, also for a
    file that kills its worker process.

    After a worker dies, the first unfinished chunks (the ones that were in flight: the pool hands out work in
    order) are retried one file per process, so only the culprit fails; the rest go back to a fresh pool.
    """
    task = functools.partial(process_chunk, func=func)
    workers = max(1, min(workers, len(paths)))
    chunk = max(1, min(8, len(paths) // (4 * workers)))
    left = list(paths)
    while left:
        left = _run_pool(left, workers, chunk, task, on_done)
        suspects, left = left[: workers * chunk + 1], left[workers * chunk + 1:]
        for p in suspects:
            if _run_pool([p], 1, 1, task, on_done):
                on_done(ClipResult(p, False, reason="the reader crashed (its worker process died)"))


# A hierarchy link whose length varies more than this within a clip (std / mean over its frames, the median over the
# training clips) is not a bone: e.g. a root that stays put while a child's position channels carry the motion.
# Mocap bones vary by < 0.1 %. Within a clip, not across clips: the clips of a cache may be of different bodies.
NON_RIGID = 0.01


def rigid_bones(arrays: Sequence[np.ndarray], bones: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """The (parent, child) links of `bones` that keep their length over the clips [T, J, 3], and those that do not
    (left out of the skeleton-consistency loss, Eq. 2)."""
    if len(bones) == 0:
        return bones, []
    clips = np.stack([np.asarray(a, np.float64) for a in arrays])
    lengths = np.linalg.norm(clips[:, :, bones[:, 1]] - clips[:, :, bones[:, 0]], axis=-1)  # [N, T, B]
    spread = np.median(lengths.std(1) / np.maximum(lengths.mean(1), 1e-12), axis=0)
    keep = spread <= NON_RIGID
    return bones[keep], [(int(a), int(b)) for a, b in bones[~keep]]


def derive_bones(arrays: Sequence[np.ndarray]) -> np.ndarray:
    """Bones for markers without a hierarchy: the minimum spanning tree of the markers, weighted by how much each
    pair's distance varies over time (markers on one rigid segment keep their distance). [B, 2] pairs."""
    n_joints = arrays[0].shape[1]
    if n_joints < 2:
        return np.zeros((0, 2), np.int64)
    spread = np.zeros((n_joints, n_joints))
    mean = np.zeros((n_joints, n_joints))
    for clip in arrays:  # one clip at a time: [T, J, J] distances
        clip = np.asarray(clip, np.float64)
        dist = np.linalg.norm(clip[:, :, None] - clip[:, None, :], axis=-1)
        spread += dist.std(axis=0) / len(arrays)
        mean += dist.mean(axis=0) / len(arrays)
    weight = spread + 1e-6 * mean  # ties (perfectly rigid pairs) -> the nearer marker
    in_tree, edges = [0], []
    best = weight[0].copy()
    parent = np.zeros(n_joints, np.int64)
    best[0] = np.inf
    for _ in range(n_joints - 1):
        j = int(np.argmin(np.where(np.isin(np.arange(n_joints), in_tree), np.inf, best)))
        edges.append((int(parent[j]), j))
        in_tree.append(j)
        closer = weight[j] < best
        best = np.where(closer, weight[j], best)
        parent = np.where(closer, j, parent)
    return np.array(edges, dtype=np.int64)


def _label_files(layout: Layout, files: list[tuple[Path, Path | None, bool]]):
    labelled, skipped, ignored = [], [], []
    for path, root, explicit in files:
        labels = layout.labels(path, root)
        if isinstance(labels, ClipLabels):
            labelled.append((str(path), labels))
        elif explicit:
            skipped.append((str(path), labels))
        else:
            ignored.append((str(path), labels))
    return labelled, skipped, ignored


def _choose_layout(files: list[tuple[Path, Path | None, bool]], options: PreprocessOptions
                   ) -> tuple[Layout, str, list[tuple[Path, Path | None, bool]]]:
    """The layout, why, and `files` with the root each is labelled under. Files named one by one (a piped list,
    file arguments) are labelled as if the folder holding them all had been given, so that a path's folders mean
    what they mean in a folder run (an RRIS subject is the folder below that one, the folder layout counts its
    levels from it); but with --layout auto, named files whose own folders are datasets of different layouts
    (a list of Xia and Bandai-Namco files) keep their own folders, as several SRC folders do (`detect_layout`)."""
    layout_opts = {"source": options.source, **options.layout_options}
    named = [p for p, _, explicit in files if explicit]
    rooted = files
    if named:
        common = Path(os.path.commonpath([os.path.abspath(p.parent) for p in named]))
        rooted = [(p, common if explicit else r, explicit) for p, r, explicit in files]
    if options.layout != "auto":
        return make_layout(options.layout, **layout_opts), f"{options.layout} (given)", rooted
    if named:
        try:
            layout, reason = detect_layout([(p, r) for p, r, _ in files], **layout_opts)
            if isinstance(layout, MixedLayout):
                return layout, f"auto: {layout.name} ({reason})", files
        except FormatError:  # (a folder that fits no layout by itself: an RRIS subject's)
            pass
    layout, reason = detect_layout([(p, r) for p, r, _ in rooted], **layout_opts)
    return layout, f"auto: {layout.name} ({reason})", rooted


def _skeleton(r: ClipResult) -> tuple[tuple[str, ...], str | None, str | None]:
    """(joint names, units, up axis): what one cache holds one of. A clip skipped for a joint its file lacks
    (`JointMismatch`) is its file's joints, in no units: another rig."""
    return tuple(r.joint_names), *((r.transform.units, r.transform.up_axis) if r.ok else (None, None))


def _mix(skeletons: Counter) -> str:
    """The skeletons of a mix, the most clips first: '3 rigs: 2 clips of 21 joints, 2 of 31, 1 of 55', 'one rig in 2
    units/up axes: 3 clips in cm, Y up, 1 in m, Y up' (units and up axes said where a rig is read in several)."""
    rigs = len({names for names, _, _ in skeletons})
    read = [skeleton for skeleton in skeletons if skeleton[1] is not None]
    several = len(read) > len({names for names, _, _ in read})  # (a rig in several units / up axes)

    def group(k: int, skeleton: tuple, count: int) -> str:
        names, units, up = skeleton
        said = [f"{count}" + (f" clip{'s' * (count != 1)}" if k == 0 else "")]
        if rigs > 1:
            said.append(f"of {len(names)}" + (" joints" if k == 0 else ""))
        if several and units is not None:
            said.append(f"in {units}, {up.upper()} up")
        return " ".join(said)

    head = f"{rigs} rigs" if rigs > 1 else f"one rig in {len(read)} units/up axes"
    return f"{head}: " + ", ".join(group(k, *item) for k, item in enumerate(skeletons.most_common()))


def _keep_one_skeleton(results: list[ClipResult]) -> tuple[list[ClipResult], list[tuple[str, str]]]:
    """One cache = one skeleton: keep the most common (`_skeleton`); skip the others."""
    common = Counter(_skeleton(r) for r in results).most_common(1)[0][0]
    kept, skipped = [], []
    for r in results:
        k = _skeleton(r)
        if k == common:
            kept.append(r)
        elif k[0] != common[0]:
            ours, theirs = next(((a, b) for a, b in zip(k[0], common[0]) if a != b), (None, None))
            how = (f"joint '{ours}' where they have '{theirs}'" if len(k[0]) == len(common[0])
                   else f"{len(k[0])} joints vs {len(common[0])}")
            skipped.append((r.path, f"joint set differs from the other clips ({how}; one cache holds one skeleton: "
                                    "--body canonical puts every rig on one body)"))
        else:
            skipped.append((r.path, f"units/up axis {k[1]}/{k[2]} differ from the other clips' {common[1]}/"
                                    f"{common[2]} (one cache never mixes them: --body canonical measures every clip "
                                    "in leg lengths)"))
    return kept, skipped


def _read_clips(labelled: list[tuple[str, ClipLabels]], layout: Layout, options: PreprocessOptions, units: dict,
                on_progress: Callable[[ClipResult], None] | None, on_start: Callable[[int], None] | None, body: str
                ) -> tuple[Normalizer, list[ClipResult], list[ClipResult]]:
    """Read every labelled file onto `body` ("rig" or "canonical"): the normalizer, the clips read and the files
    that failed (in order). `on_start` is told the count again for a second read."""
    if body == "canonical":  # the humanoid body's own joints, hips and root
        normalizer = Normalizer(options.frames, hips=("left_hip", "right_hip"), root="pelvis", method=options.method)
    else:
        normalizer = Normalizer(options.frames, joints=layout.joints if options.joints is None else options.joints,
                                hips=options.hips or layout.hips, root=options.root, method=options.method)
    results: dict[str, ClipResult] = {}

    def done(result: ClipResult) -> None:
        results[result.path] = result
        if on_progress:
            on_progress(result)

    if on_start:
        on_start(len(labelled))
    # a layout that names no joints (the folder layout) keeps every joint that is a body part
    keep_roots = body == "canonical" or options.joints is not None or layout.joints is not None
    reader = functools.partial(process_file, normalizer=normalizer, max_gap=options.max_gap, units=units,
                               read_options=options.read_options, body=body, static_roots=keep_roots,
                               joint_map=options.joint_map)
    run_isolated([p for p, _ in labelled], reader, options.workers or usable_cores(), done)
    return (normalizer, [results[p] for p, _ in labelled if results[p].ok],
            [results[p] for p, _ in labelled if not results[p].ok])


def preprocess(files: list[tuple[Path, Path | None, bool]], options: PreprocessOptions,
               on_progress: Callable[[ClipResult], None] | None = None,
               on_start: Callable[[int], None] | None = None) -> PreprocessResult:
    """Build a Cache from `files` (as from `collect_paths`). Raises FormatError when no clip could be read."""
    if not files:
        raise FormatError(None, "no motion files found")
    layout, reason, files = _choose_layout(files, options)
    if isinstance(layout, FolderLayout) and layout.manifest_path is not None:  # (a .csv beside the clips)
        files = [f for f in files if f[0].resolve() != layout.manifest_path]
    labelled, skipped, ignored = _label_files(layout, files)
    renamed = layout.style_names({labels.cls for _, labels in labelled})
    labelled = [(path, replace(labels, cls=renamed.get(labels.cls, labels.cls))) for path, labels in labelled]
    if isinstance(layout, FolderLayout) and layout.manifest is not None:  # a typo in a manifest line is a bad file
        skipped += [(str(path), "listed in the labels manifest, but no such file") for path in layout.manifest
                    if not path.exists()]
    if not labelled:
        why = (skipped or ignored)[0][1] if (skipped or ignored) else "no files"
        raise FormatError(None, f"no file fits the {layout.name} layout (e.g. {why})")
    body = options.body if options.body != "auto" else \
        "canonical" if isinstance(layout, MixedLayout) or options.joint_map else "rig"
    if body == "rig" and options.joint_map:
        raise FormatError(getattr(options.joint_map, "path", None), "a joint map puts a rig on the canonical body, "
                                                                    "which --body rig does not: give --body canonical")
    units = {str(p): options.read_options.units or layout.units_of(r) for p, r, _ in files}
    read = functools.partial(_read_clips, labelled, layout, options, units, on_progress, on_start)
    normalizer, good, failed = read(body)
    body_note = ""
    skeletons = Counter(_skeleton(r) for r in good + failed if r.joint_names)
    # Several skeletons in one layout's folder (rigs, a file lacking a joint the rig read asks for, units, up axes):
    # one body in leg lengths holds them all. Told by what the rig read found, for every format; what it costs is a
    # second read, of such a folder only.
    if options.body == "auto" and body == "rig" and len(skeletons) > 1:
        canonical = read("canonical")
        on_body, on_rig = (len(_keep_one_skeleton(clips)[0]) if clips else 0 for clips in (canonical[1], good))
        if on_body >= max(on_rig, 1):
            body, (normalizer, good, failed) = "canonical", canonical
            body_note = (f"--body auto: the clips are of {_mix(skeletons)}; each is put on the canonical humanoid "
                         "body (--body rig keeps one rig's clips)")
        elif on_rig:  # (rigs the mapping cannot place: give --joint-map)
            body_note = (f"--body auto: the clips are of {_mix(skeletons)}; the canonical humanoid body holds fewer "
                         f"of them ({on_body} vs {on_rig}), so one rig's clips are kept")
    skipped += [(r.path, r.reason) for r in failed]
    if not good:
        raise FormatError(None, f"none of the {len(labelled)} files could be read (e.g. {skipped[0][0]}: "
                                f"{skipped[0][1]})")
    label_of = dict(labelled)
    good, mismatched = _keep_one_skeleton(good)
    skipped += mismatched
    labels = [label_of[r.path] for r in good]
    split = layout.split(labels, options.seed)
    if body == "canonical":  # every clip on one body, the one a model of this cache reads every rig onto
        shape = median_shape([r.body_shape for r, s in zip(good, split) if s == "train"])
        for r in good:  # (a rig without toes: its guessed ones as they are, as Engine.prepare reads them)
            r.array = onto_body(r.array, shape if np.isfinite(r.body_shape[PITCH]) else without_pitch(shape))
    train = [r.array for r, s in zip(good, split) if s == "train"]
    if not train:
        raise FormatError(None, "no clip landed in the train split (check the split options)")
    stats: NormStats = normalizer.fit(train)
    if layout.metres_per_unit is not None:
        stats.extra["metres_per_unit"] = layout.metres_per_unit
    if body == "canonical":  # lengths are leg lengths; metres: the median training clip's leg
        stats.extra["body"] = "canonical"
        legs = [r.leg_metres for r, s in zip(good, split) if s == "train" and r.leg_metres]
        if legs:
            stats.extra["metres_per_unit"] = float(np.median(legs))
        # the body a model of this cache knows: every user rig's input is put on it (Engine.prepare)
        stats.extra["body_shape"] = shape.tolist()
    # Inference must normalize user clips exactly like these: keep the facing / origin joints that were given.
    if normalizer.hips:
        stats.extra["hips"] = list(normalizer.hips)
    if normalizer.root:
        stats.extra["root"] = normalizer.root
    first_train = next(r for r, s in zip(good, split) if s == "train")
    parents = np.asarray(first_train.parents, np.int64)
    if len(parents):
        child = np.nonzero(parents >= 0)[0]
        bones = np.stack([parents[child], child], axis=1) if len(child) else np.zeros((0, 2), np.int64)
        bones, loose = rigid_bones(train, bones)
        if loose:
            stats.extra["non_rigid_links"] = [[first_train.joint_names[a], first_train.joint_names[b]]
                                              for a, b in loose]
    else:
        bones = derive_bones(train[:64])
    class_names = sorted({lab.cls for lab in labels})
    content_names = sorted({lab.content for lab in labels})
    cache = Cache(
        positions=np.stack([normalizer.apply(r.array, stats) for r in good]),
        class_labels=np.array([class_names.index(lab.cls) for lab in labels], np.int64),
        content_labels=np.array([content_names.index(lab.content) for lab in labels], np.int64),
        class_names=class_names, content_names=content_names,
        takes=[lab.take for lab in labels], split=list(split),
        joint_names=list(first_train.joint_names), parents=parents, bones=bones,
        norm=stats.to_dict(),
        root_offset=np.stack([r.transform.root_offset for r in good]),
        yaw=np.array([r.transform.yaw for r in good]),
        n_frames=np.array([r.transform.n_frames for r in good], np.int64),
        fps=np.array([r.transform.fps for r in good]),
        units=first_train.transform.units, up_axis=first_train.transform.up_axis,
        sources=[r.path for r in good], sizes=np.array([r.size for r in good], np.int64),
        sha256=[r.sha256 for r in good], skipped=skipped, layout=layout.name,
        bvh_template=first_train.bvh_template,
        datasets=[lab.dataset for lab in labels] if any(lab.dataset for lab in labels) else [],
    )
    gaps = {r.path: r.gaps_filled for r in good if r.gaps_filled}
    return PreprocessResult(cache, reason, layout, ignored, gaps, renamed, body_note)


def transforms(cache: Cache) -> list[ClipTransform]:
    """The per-clip ClipTransforms stored in a cache (for `Normalizer.invert`)."""
    return [ClipTransform(cache.root_offset[i], float(cache.yaw[i]), int(cache.n_frames[i]), float(cache.fps[i]),
                          cache.units, cache.up_axis) for i in range(cache.n_clips)]
