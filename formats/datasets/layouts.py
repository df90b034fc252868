"""Dataset layouts: where a clip's labels (class, content, take) and its split come from.

A layout is one small class: `detect(paths)` scores how well a set of files fits it, `labels(path, root)`
gives a clip's `ClipLabels` (or a one-line reason why the file does not fit), and `split(labels, seed)`
assigns train / val / test. `detect_layout(paths)` ("auto") tries every layout and says which it chose and why.
"""
from __future__ import annotations

import csv
import json
import os
import re
from collections import Counter, defaultdict
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from dlord.formats.body.joints import XIA_JOINTS
from dlord.formats.errors import FormatError, refuse_unless_regular

# DESIGN.md §8: the 28 Xia content names, 1-based NN in file names; the coarse action is the prefix before '_'.
XIA_CONTENT_NAMES = [
    "walk_s1", "walk_s2", "walk_lturn_s1", "walk_rturn_s1", "walk_lturn_l1", "walk_lturn_l2", "walk_l1", "walk_l2",
    "walk_rturn_s2", "walk_lturn_s2", "walk_rturn_l1", "walk_lturn_l3", "run", "run_lturn", "run_rturn", "jump_1",
    "jump_2", "punch_r", "punch_l", "punch_qr", "punch_ql", "kick_l", "kick_r", "trans_jump2walk", "trans_walk2jump",
    "trans_punch2kick", "trans_walk2punch", "trans_run2jump",
]
XIA_STYLES = ("angry", "childlike", "depressed", "neutral", "old", "proud", "sexy", "strutting")
# Metres per Xia BVH unit. The Xia CMU BVH has no unit; ../shared/data/synthetic_rris is the same motion replayed
# in mm on body S01 (bone scale 1.00, "stands about 1.68 m"): every inter-joint distance of S01/walk_04.c3d is
# 68.94 x the matching distance in xia_subset/neutral_01_000.bvh (spread < 1e-5), so one Xia unit is 0.06894 m
# (frame-0 height 24.37 units = 1.680 m).
XIA_METRES_PER_UNIT = 0.06894
MHAD_ACTIONS = {
    "a01": "jumping in place", "a02": "jumping jacks", "a03": "bending", "a04": "punching",
    "a05": "waving two hands", "a06": "waving one hand", "a07": "clapping", "a08": "throwing",
    "a09": "sit down then stand up", "a10": "sit down", "a11": "stand up",
}
SPLITS = ("train", "val", "test")


@dataclass(frozen=True)
class ClipLabels:
    """One clip's labels. `group` is what splits are drawn over when not clips (the subject); `split` is set
    when the layout fixes it (a manifest column, a test-subject list)."""

    cls: str
    content: str
    take: str = ""
    group: str = ""
    split: str | None = None
    dataset: str = ""  # the source folder a mixed layout found the clip under (`MixedLayout`)


# ----------------------------------------------------------------------------------------------------- splitting

def stratified_split(labels: Sequence[ClipLabels], seed: int, test_fraction: float = 0.2) -> list[str]:
    """Per (class, content) cell, about `test_fraction` of the clips go to test, the rest to train.

    Whole clips per cell are taken first (floor of the quota); the fractional remainders are then handed out,
    largest first with seeded ties, until the total is round(N * fraction) — so a grid of one clip per cell still
    gets ~20 % test clips. A remainder pick is refused when it would take the last train clip of a class or a
    content, so every label keeps a learned code.
    """
    rng = np.random.default_rng(seed)
    cells: dict[tuple[str, str], list[int]] = defaultdict(list)
    for i, lab in enumerate(labels):
        cells[(lab.cls, lab.content)].append(i)
    split = ["train"] * len(labels)
    extras = []
    for key in sorted(cells):
        members = [cells[key][j] for j in rng.permutation(len(cells[key]))]
        quota = len(members) * test_fraction
        whole = int(np.floor(quota))
        for i in members[:whole]:
            split[i] = "test"
        if whole < len(members):
            extras.append((quota - whole, rng.random(), members[whole]))
    target = int(round(len(labels) * test_fraction))
    train_classes = Counter(lab.cls for lab, s in zip(labels, split) if s == "train")
    train_contents = Counter(lab.content for lab, s in zip(labels, split) if s == "train")
    taken = split.count("test")
    for _, _, i in sorted(extras, key=lambda e: (-e[0], e[1])):
        if taken >= target:
            break
        lab = labels[i]
        if train_classes[lab.cls] <= 1 or train_contents[lab.content] <= 1:
            continue
        split[i] = "test"
        train_classes[lab.cls] -= 1
        train_contents[lab.content] -= 1
        taken += 1
    return split


def group_split(labels: Sequence[ClipLabels], seed: int, fractions: dict[str, float]) -> list[str]:
    """Whole groups (subjects) to splits in proportion to `fractions` (largest remainder, seeded; train >= 1, and
    test >= 1 where there are two groups or more: four RRIS subjects were 3 train / 1 val / no test, which
    `evaluate` then had nothing to measure on)."""
    groups = sorted({lab.group for lab in labels})
    order = [groups[i] for i in np.random.default_rng(seed).permutation(len(groups))]
    names = list(fractions)
    total = sum(fractions.values())
    quotas = [len(groups) * fractions[n] / total for n in names]
    counts = [int(np.floor(q)) for q in quotas]
    for k in sorted(range(len(names)), key=lambda k: -(quotas[k] - counts[k]))[: len(groups) - sum(counts)]:
        counts[k] += 1
    for needed, at_least in (("train", 1), ("test", 2)):  # (from val first: nothing trains or measures on it)
        if needed in names and len(groups) >= at_least and counts[names.index(needed)] == 0:
            donor = max((k for k in range(len(names)) if names[k] != "train" or counts[k] > 1),
                        key=lambda k: (names[k] == "val" and counts[k] > 0, counts[k]))
            counts[donor] -= 1
            counts[names.index(needed)] += 1
    assignment, start = {}, 0
    for name, count in zip(names, counts):
        for g in order[start:start + count]:
            assignment[g] = name
        start += count
    return [assignment[lab.group] for lab in labels]


# ------------------------------------------------------------------------------------------------------- layouts

class Layout:
    """Base class. Subclasses set `name`, and may set default `joints`, `hips`, `units` / `metres_per_unit`."""

    name = ""
    description = ""
    extensions: tuple[str, ...] | None = None  # motion-file extensions this layout uses; None = any
    joints: tuple[str, ...] | None = None  # default joint subset (None = all)
    hips: tuple[str, str] | None = None  # (left, right) hip joint names; None = the normalizer's search list
    units: str | None = None  # overrides the reader's units when the dataset's unit is known but unstated
    metres_per_unit: float | None = None

    def labels(self, path: Path, root: Path | None = None) -> ClipLabels | str:
        raise NotImplementedError

    def units_of(self, root: Path | None) -> str | None:
        """The units of the files found under `root` when the dataset knows them (`units`)."""
        return self.units

    def uses(self, option: str) -> bool:
        """Whether this layout takes the layout option `option` (`make_layout` drops the ones it does not)."""
        return option in _options_of(type(self))

    def split(self, labels: Sequence[ClipLabels], seed: int = 0) -> list[str]:
        return stratified_split(labels, seed)

    def style_names(self, classes: Iterable[str]) -> dict[str, str]:
        """The class names of a run that become another (`STYLE_SYNONYMS`): synonyms that meet in one run
        (old_walk.bvh and elderly_run.bvh in one folder) are one label, by the name the table gives them; a name
        alone keeps the dataset's own word (a Xia cache says old)."""
        classes = set(classes)
        return {name: to for name, to in STYLE_SYNONYMS.items() if name in classes and to in classes}

    def detect(self, paths: Sequence[tuple[Path, Path | None]]) -> tuple[float, str]:
        """Fraction of files whose names fit this layout, and a sentence saying so."""
        if not paths:
            return 0.0, "no files"
        fits = sum(isinstance(self.labels(p, r), ClipLabels) for p, r in paths)
        return fits / len(paths), f"{fits} of {len(paths)} file names fit the {self.name} layout"

    def _extension_reason(self, path: Path) -> str | None:
        ext = path.suffix.lower().lstrip(".")
        if self.extensions is not None and ext not in self.extensions:
            return f"'.{ext}' files are not part of the {self.name} layout ({', '.join(self.extensions)})"
        return None


class XiaLayout(Layout):
    """`<style>_<NN>_<take>.bvh` (NN 1-based into the 28 Xia content names), `<style>_<action>[_<take>].bvh`.

    Class = style, content = coarse action (walk, run, jump, punch, kick; transitions are excluded as in the
    paper unless `include_transitions`). Default joints: the paper's 21 CMU joints. Split: 80/20 by cell.
    """

    name = "xia"
    description = "Xia et al. style dataset (CMU skeleton): <style>_<NN>_<take>.bvh"
    extensions = ("bvh",)
    joints = XIA_JOINTS
    hips = ("LeftUpLeg", "RightUpLeg")
    units = "xia"
    metres_per_unit = XIA_METRES_PER_UNIT
    _indexed = re.compile(r"^(?P<style>[a-z]+)_(?P<nn>\d{2})(?:_(?P<take>\d+))?$")
    _named = re.compile(r"^(?P<style>[a-z]+)_(?P<action>[a-z][a-z0-9]*(?:_[a-z][a-z0-9]*)*)(?:_(?P<take>\d+))?$")

    def __init__(self, include_transitions: bool = False, test_fraction: float = 0.2):
        self.include_transitions = include_transitions
        self.test_fraction = test_fraction

    def labels(self, path, root=None):
        if reason := self._extension_reason(path):
            return reason
        stem = path.stem
        if m := self._indexed.match(stem):
            nn = int(m["nn"])
            if not 1 <= nn <= len(XIA_CONTENT_NAMES):
                return f"Xia content index {m['nn']} is outside 01..{len(XIA_CONTENT_NAMES)}"
            full = XIA_CONTENT_NAMES[nn - 1]
        elif m := self._named.match(stem):
            full = m["action"]
        else:
            return "name is not <style>_<NN>_<take> or <style>_<action>[_<take>] (Xia layout)"
        if m["style"] not in XIA_STYLES:
            return f"'{m['style']}' is not a Xia style ({', '.join(XIA_STYLES)})"
        action = full.split("_")[0]
        if action == "trans" and not self.include_transitions:
            return f"transition clip ({full}), excluded as in the paper"
        return ClipLabels(cls=m["style"], content=action, take=m["take"] or "")

    def split(self, labels, seed=0):
        return stratified_split(labels, seed, self.test_fraction)


class MhadLayout(Layout):
    """Berkeley MHAD: `skl_sSS_aAA_rRR.(bvh|csv)` (SkeletalData; CSV exports end in `_pos`) or
    `moc_sSS_aAA_rRR.txt` (OpticalData), one `source` per cache so marker sets never mix.

    Class = subject (s01..s12), content = action name, take = repetition. Split: `test_subjects` (default the
    last two, s11 and s12) are test, the other ten train.
    """

    name = "mhad"
    description = "Berkeley MHAD: skl_sSS_aAA_rRR.bvh|csv or moc_sSS_aAA_rRR.txt"
    hips = ("LeftUpLeg", "RightUpLeg")
    _skeletal = re.compile(r"^skl_s(?P<s>\d\d)_a(?P<a>\d\d)_r(?P<r>\d\d)(?:_pos)?\.(?:bvh|csv)$", re.I)
    _optical = re.compile(r"^moc_s(?P<s>\d\d)_a(?P<a>\d\d)_r(?P<r>\d\d)\.txt$", re.I)

    def __init__(self, source: str = "skeletal", test_subjects: Iterable[str] = ("s11", "s12")):
        if source not in ("skeletal", "optical"):
            raise FormatError(None, f"MHAD source must be 'skeletal' or 'optical', not '{source}'")
        self.source = source
        self.test_subjects = {self._subject_id(s) for s in test_subjects}
        self.extensions = ("bvh", "csv") if source == "skeletal" else ("txt",)
        if source == "optical":
            self.hips = None  # the optical files name no markers: give --hips, or the normalizer's search list

    @staticmethod
    def _subject_id(subject: str | int) -> str:
        text = str(subject).lower().lstrip("s")
        return f"s{int(text):02d}" if text.isdigit() else str(subject)

    def labels(self, path, root=None):
        wanted, other = (self._skeletal, self._optical) if self.source == "skeletal" else (self._optical, self._skeletal)
        m = wanted.match(path.name)
        if not m:
            if other.match(path.name):
                return f"MHAD {'optical' if self.source == 'skeletal' else 'skeletal'} file, but source={self.source}"
            return f"name is not an MHAD {self.source} file name"
        action = f"a{m['a']}"
        if action not in MHAD_ACTIONS:
            return f"MHAD action {action} is outside a01..a11"
        subject = f"s{m['s']}"
        split = "test" if subject in self.test_subjects else "train"
        return ClipLabels(cls=subject, content=MHAD_ACTIONS[action], take=f"r{m['r']}", group=subject, split=split)

    def split(self, labels, seed=0):
        return [lab.split or "train" for lab in labels]

    def detect(self, paths):
        """Skeletal and optical names are both MHAD evidence, whichever `source` is chosen."""
        if not paths:
            return 0.0, "no files"
        fits = sum(bool(self._skeletal.match(p.name) or self._optical.match(p.name)) for p, _ in paths)
        return fits / len(paths), f"{fits} of {len(paths)} file names fit the mhad layout (skl_/moc_sSS_aAA_rRR)"


class RrisLayout(Layout):
    """`<root>/<subject>/<task>_<trial>.(c3d|csv)`: class = subject, content = task, take = trial.

    Split: by default whole subjects in proportion 150 / 30 / 20 (train / val / test, the paper's RRIS split),
    seeded. `test_subjects` (e.g. ("S04",)) puts those subjects in test and every other one in train (leave
    subjects out: an unseen body); `test_trials` (e.g. ("07", "08")) puts those trials of EVERY subject in test
    and the rest in train (seen bodies, unseen repetitions). An entry "SUBJECT:TRIAL" (e.g. "S01:01") holds out
    that trial of that subject only: rotating the held-out trials over the subjects keeps every trial in training
    on the other bodies, so a test clip is a known motion on a known body that was never seen together (the
    retargeting test). Both options may be given: a test subject is test whole. Trials compare as numbers when
    they are digits ("7" = "07"); subjects compare without case.
    """

    name = "rris"
    description = "RRIS Ability: <subject>/<task>_<trial>.c3d|csv"
    extensions = ("c3d", "csv")
    _stem = re.compile(r"^(?P<task>[A-Za-z][A-Za-z0-9-]*)_(?P<trial>\d+)$")

    def __init__(self, fractions: dict[str, float] | None = None, test_subjects: Iterable[str] | None = None,
                 test_trials: Iterable[str] | None = None):
        self.fractions = fractions or {"train": 150, "val": 30, "test": 20}
        self.test_subjects = {str(s).lower() for s in test_subjects} if test_subjects else set()
        self.test_trials, self.test_cells = set(), set()
        for entry in test_trials or ():
            subject, _, trial = str(entry).rpartition(":")
            if subject:
                self.test_cells.add((subject.strip().lower(), self._trial_id(trial)))
            else:
                self.test_trials.add(self._trial_id(trial))

    @staticmethod
    def _trial_id(trial: str | int) -> str:
        text = str(trial).strip()
        return str(int(text)) if text.isdigit() else text

    def labels(self, path, root=None):
        if reason := self._extension_reason(path):
            return reason
        m = self._stem.match(path.stem)
        if not m:
            return "name is not <task>_<trial> (RRIS layout)"
        if root is not None and path.parent.resolve() == Path(root).resolve():
            return ("file is not inside a <subject> folder below the root (RRIS layout: <root>/<subject>/"
                    "<task>_<trial>; files piped or named one by one: the root is the folder holding them all)")
        subject = path.parent.name
        split = None
        if self._held_out_given:
            trial = self._trial_id(m["trial"])
            held_out = (subject.lower() in self.test_subjects or trial in self.test_trials
                        or (subject.lower(), trial) in self.test_cells)
            split = "test" if held_out else "train"
        return ClipLabels(cls=subject, content=m["task"], take=m["trial"], group=subject, split=split)

    @property
    def _held_out_given(self) -> bool:
        return bool(self.test_subjects or self.test_trials or self.test_cells)

    def split(self, labels, seed=0):
        if self._held_out_given:
            return [lab.split for lab in labels]
        return group_split(labels, seed, self.fractions)

    def detect(self, paths):
        score, reason = super().detect(paths)
        subjects = {p.parent for p, root in paths  # (a file beside the subject folders is in none: SOURCE.txt)
                    if root is None or p.parent.resolve() != Path(root).resolve()}
        if len(subjects) < 2:  # one folder of task_trial files is more likely something else
            return score * 0.5, reason + ", but in a single folder"
        return score, reason + f" in {len(subjects)} subject folders"


class BandaiLayout(Layout):
    """Bandai-Namco research motion dataset: `dataset-K_<content>_<style>_<take>.bvh` (+ JSON labels).

    Class = style, content = action. When the JSON beside a BVH and the dataset's cfg/*_label.txt are found, the
    labels are cross-checked with them. Split: `test_takes` (e.g. ("003", "004")) when given, else 80/20 per
    (style, content) cell, seeded.
    """

    name = "bandai"
    description = "Bandai-Namco research motion dataset: dataset-K_<content>_<style>_<take>.bvh"
    extensions = ("bvh",)
    hips = ("UpperLeg_L", "UpperLeg_R")
    units = None  # the reader's (cm)
    # Every joint but `joint_Root`: in these files it is a point that stays at the origin while Hips carries the
    # root motion, so it holds no motion and its link to Hips is no bone (87 -> 512 cm over a walk, measured).
    joints = ("Hips", "Spine", "Chest", "Neck", "Head", "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
              "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
              "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R")
    _name = re.compile(r"^dataset-(?P<k>\d+)_(?P<content>[^_]+)_(?P<style>[^_]+)_(?P<take>\d+)$")

    def __init__(self, test_takes: Iterable[str] | None = None, test_fraction: float = 0.2, cross_check: bool = True):
        if bad := [t for t in test_takes or () if not str(t).strip().isdigit()]:
            raise FormatError(None, f"--test-takes: '{bad[0]}' is not a take number (Bandai-Namco takes are 001, "
                                    "002, ...)")
        self.test_takes = {f"{int(t):03d}" for t in test_takes} if test_takes else None
        self.test_fraction = test_fraction
        self.cross_check = cross_check
        self._cfg_cache: dict[Path, tuple[list[str], list[str]] | None] = {}

    def _cfg(self, folder: Path) -> tuple[list[str], list[str]] | None:
        """(content names, style names) from <dataset>/cfg beside <dataset>/data, or None."""
        if folder not in self._cfg_cache:
            found = None
            for cfg in (folder / "cfg", folder.parent / "cfg"):
                c, s = cfg / "content_label.txt", cfg / "style_label.txt"
                if c.is_file() and s.is_file():
                    found = tuple([ln.split("_", 1)[-1].strip() for ln in f.read_text().splitlines() if ln.strip()]
                                  for f in (c, s))
                    break
            self._cfg_cache[folder] = found
        return self._cfg_cache[folder]

    def labels(self, path, root=None):
        if reason := self._extension_reason(path):
            return reason
        m = self._name.match(path.stem)
        if not m:
            return "name is not dataset-K_<content>_<style>_<take> (Bandai-Namco layout)"
        if self.cross_check and (sidecar := path.with_suffix(".json")).is_file() and (cfg := self._cfg(path.parent)):
            try:
                ids = json.loads(sidecar.read_text())
                content, style = cfg[0][ids["content"]], cfg[1][ids["style"]]
            except (ValueError, KeyError, IndexError, TypeError) as exc:
                return f"label file {sidecar.name} is unreadable ({exc})"
            if (content, style) != (m["content"], m["style"]):
                return f"name says {m['content']}/{m['style']} but {sidecar.name} says {content}/{style}"
        return ClipLabels(cls=m["style"], content=m["content"], take=m["take"],
                          split=("test" if m["take"] in self.test_takes else "train") if self.test_takes else None)

    def split(self, labels, seed=0):
        if self.test_takes:
            return [lab.split for lab in labels]
        return stratified_split(labels, seed, self.test_fraction)


class FolderLayout(Layout):
    """Any tree. Labels from (in order of precedence) a CSV manifest `path,class,content[,take,split]` (paths
    relative to the manifest), a filename regex with named groups (?P<class>)(?P<content>)(?P<take>) (one with a
    '/' is matched against the path below the root: a class folder of files named by action), or folder
    levels below the root (class = level `class_level`, content = level `content_level`, take = file stem).
    Split: the manifest's split column when present, else 80/20 per (class, content) cell, seeded."""

    name = "folder"
    description = "labels from folder levels, a file-name regex or a CSV manifest"

    def __init__(self, class_level: int = 0, content_level: int = 1, pattern: str | None = None,
                 manifest: str | Path | None = None, test_fraction: float = 0.2):
        self.class_level, self.content_level = class_level, content_level
        self.test_fraction = test_fraction
        if class_level == content_level and not (pattern or manifest):  # (every clip's content was its class)
            raise FormatError(None, f"--class-level and --content-level are both folder level {class_level}: "
                                    "class and content would be one label (give --pattern for labels in file names)")
        try:
            self.pattern = re.compile(pattern) if pattern else None
        except re.error as exc:
            raise FormatError(None, f"bad --pattern regex ({exc})") from None
        if self.pattern is not None and not {"class", "content"} <= set(self.pattern.groupindex):
            raise FormatError(None, "the file-name regex needs named groups (?P<class>...) and (?P<content>...)")
        self.manifest = self._read_manifest(Path(manifest)) if manifest else None
        self.manifest_path = Path(manifest).resolve() if manifest else None  # a labels file, no clip to label

    @staticmethod
    def _read_manifest(path: Path) -> dict[Path, ClipLabels]:
        refuse_unless_regular(path, "a manifest file (.csv)")
        try:
            with open(path, newline="", encoding="utf-8") as f:
                rows = list(csv.reader(f))
        except (OSError, UnicodeDecodeError) as exc:
            raise FormatError(path, f"cannot read the labels manifest ({exc})") from None
        if rows and [c.strip().lower() for c in rows[0][:3]] == ["path", "class", "content"]:
            header = [c.strip().lower() for c in rows[0]]
            rows = rows[1:]
        else:
            header = ["path", "class", "content", "take", "split"]
        entries = {}
        for n, row in enumerate(rows, start=2):
            if not row or not "".join(row).strip():
                continue
            rec = dict(zip(header, (c.strip() for c in row)))
            if not rec.get("path") or not rec.get("class") or not rec.get("content"):
                raise FormatError(path, f"line {n}: needs path, class and content")
            split = rec.get("split") or None
            if split is not None and split not in SPLITS:
                raise FormatError(path, f"line {n}: split '{split}' is not one of {', '.join(SPLITS)}")
            entries[(path.parent / rec["path"]).resolve()] = ClipLabels(
                cls=rec["class"], content=rec["content"], take=rec.get("take", ""), split=split)
        return entries

    def labels(self, path, root=None):
        if self.manifest is not None:
            return self.manifest.get(Path(path).resolve()) or "not listed in the labels manifest"
        if self.pattern is not None:  # a pattern with a '/' reads the folders below the root too (angry/walk_01.bvh)
            below = Path(os.path.relpath(path, root) if root is not None else path).as_posix()
            m = self.pattern.search(below if "/" in self.pattern.pattern else path.name)
            if not m:
                return f"{'path' if '/' in self.pattern.pattern else 'name'} does not match the pattern " \
                       f"{self.pattern.pattern!r}"
            groups = m.groupdict()
            return ClipLabels(cls=groups["class"], content=groups["content"], take=groups.get("take") or "")
        rel = Path(os.path.relpath(path, root) if root is not None else path).parts[:-1]
        need = max(self.class_level, self.content_level) + 1
        if len(rel) < need:
            return f"needs {need} folder level(s) below the root for class and content, has {len(rel)}"
        return ClipLabels(cls=rel[self.class_level], content=rel[self.content_level], take=Path(path).stem)

    def split(self, labels, seed=0):
        if labels and all(lab.split for lab in labels):
            return [lab.split for lab in labels]
        fallback = stratified_split(labels, seed, self.test_fraction)
        return [lab.split or s for lab, s in zip(labels, fallback)]

    def detect(self, paths):
        score, reason = super().detect(paths)
        return score * 0.5, reason + " (the generic fallback)"  # any named layout that fits wins


# One style vocabulary (`Layout.style_names`: across the datasets of a mixed run, and where synonyms meet in one):
# the names the same instruction got in different datasets. Bandai-Namco dataset-2 names win (its 1117 takes are
# most of the data); merged only where the instruction given to the actors is the same word: old = elderly, tired =
# exhausted, masculinity = masculine, neutral = normal (the unstyled take), childlike = childish. Kept apart on
# purpose: Xia's depressed and Bandai's sad, youthful and childish (different instructions, other actors' readings
# of them).
STYLE_SYNONYMS = {"old": "elderly", "tired": "exhausted", "masculinity": "masculine", "neutral": "normal",
                  "childlike": "childish"}


class MixedLayout(Layout):
    """Several datasets in one cache: each SRC folder keeps its own layout (labels, split, units), and the style
    names are unified by `STYLE_SYNONYMS` (`style_names`; content names are plain actions in every layout: walk,
    run, kick ...). A clip's `dataset` label is its SRC folder."""

    name = "mixed"
    description = "one layout per SRC folder (e.g. Xia + Bandai-Namco), style names unified"

    def __init__(self, parts: dict[Path, Layout]):
        self.parts = parts

    def _part(self, root: Path | None) -> Layout | None:
        return self.parts.get(Path(root)) if root is not None else None

    def uses(self, option: str) -> bool:
        return any(part.uses(option) for part in self.parts.values())

    def labels(self, path, root=None):
        layout = self._part(root)
        if layout is None:
            return "not under one of the SRC folders of a mixed layout"
        labels = layout.labels(path, root)
        return replace(labels, dataset=str(root)) if isinstance(labels, ClipLabels) else labels

    def style_names(self, classes):
        """Every synonym, the other name present or not: the datasets of a mixed cache share one vocabulary."""
        classes = set(classes)
        return {name: to for name, to in STYLE_SYNONYMS.items() if name in classes}

    def units_of(self, root: Path | None) -> str | None:
        layout = self._part(root)
        return layout.units_of(root) if layout is not None else None

    def split(self, labels, seed=0):
        out = [""] * len(labels)
        for root, layout in self.parts.items():
            mine = [i for i, lab in enumerate(labels) if lab.dataset == str(root)]
            for i, s in zip(mine, layout.split([labels[i] for i in mine], seed) if mine else []):
                out[i] = s
        return out


LAYOUTS: dict[str, type[Layout]] = {cls.name: cls for cls in (XiaLayout, MhadLayout, RrisLayout, BandaiLayout,
                                                               FolderLayout)}


def make_layout(name: str, **options) -> Layout:
    """A layout by name; options a layout does not take are dropped (so one CLI can pass all of them)."""
    try:
        cls = LAYOUTS[name]
    except KeyError:
        raise FormatError(None, f"unknown layout '{name}' (known: auto, {', '.join(LAYOUTS)})") from None
    accepted = _options_of(cls)
    return cls(**{k: v for k, v in options.items() if k in accepted and v is not None})


def _options_of(cls: type) -> set[str]:
    """The layout options a layout class takes: its constructor's parameters."""
    import inspect

    return set(inspect.signature(cls.__init__).parameters) - {"self"}


def detect_layout(paths: Sequence[tuple[Path, Path | None]], **options) -> tuple[Layout, str]:
    """The best-fitting layout for these files and a sentence saying why ("auto"). Files from several SRC folders
    whose best layouts differ (Xia + Bandai-Namco) get a `MixedLayout` of each folder's own."""
    if not paths:
        raise FormatError(None, "no motion files to detect a layout from")
    roots = sorted({r for _, r in paths if r is not None}, key=str)
    if len(roots) > 1:
        found = {root: _best_layout([(p, r) for p, r in paths if r == root], **options) for root in roots}
        if len({layout.name for layout, _ in found.values()}) > 1:
            reason = "; ".join(f"{root.name}: {layout.name}" for root, (layout, _) in found.items())
            return MixedLayout({root: layout for root, (layout, _) in found.items()}), f"one per folder ({reason})"
    return _best_layout(paths, **options)


def _best_layout(paths: Sequence[tuple[Path, Path | None]], **options) -> tuple[Layout, str]:
    scored = []
    for name in LAYOUTS:
        layout = make_layout(name, **options)
        score, reason = layout.detect(paths)
        scored.append((score, name, layout, reason))
    score, name, layout, reason = max(scored, key=lambda s: s[0])  # ties: the earlier (more specific) layout
    if score < 0.25:
        summary = "; ".join(f"{n}: {r}" for _, n, _, r in scored)
        raise FormatError(None, f"cannot tell the dataset layout ({summary}); give --layout")
    runner_up = max((s for s in scored if s[1] != name), key=lambda s: s[0])
    return layout, f"{reason} (next best: {runner_up[1]} {runner_up[0]:.0%})"
