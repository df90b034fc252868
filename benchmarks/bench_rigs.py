"""Style transfer across skeletons: the same content clips on other rigs, stylized by the plain command's pipeline,
judged on the canonical body by every judge of `dlord evaluate`.

    python benchmarks/bench_rigs.py CACHE [--model M] [--judges DIR] [--json OUT] [--transfer T] [--au A]

CACHE is the canonical cache the model was trained on (its train clips train the judges, as evaluate does;
e.g. the one examples/train_default_model.sh builds). Content clips:
  * bandai: Bandai-Namco dataset-2 test clips (take 003) of walk and run, on their own rig;
  * the same clips put on the rigs of ../shared/data/external_bvh (Mixamo, LAFAN1, HumanIK Z-up, CMU, MotionBuilder
    mocapbank): mapped onto the canonical body, scaled to the rig's leg length, units and up axis, solved onto its
    HIERARCHY by IK (its bone lengths kept) and written as BVH -- what a user of that rig would bring;
  * xia: the Xia subset's test clips of walk and run (CMU rig, other actors; real).
Each clip is stylized with every other Bandai-2 style, given by name (the class table) and by a style clip (take
004 of the same action), as `dlord stylize` does (--skeleton auto = the content rig). The written BVH is read back,
mapped again and judged. Reported per rig: style / content accuracy of every judge and where all agree, IK fit
error, foot skate (cm per contact frame, output vs the content clip) and frame-to-frame acceleration ratio (to the
content clip's, and to the real take 004 of the target style and action played at the content clip's rate); and for
each external rig, the style accuracy of the Bandai row's outputs (by name) moved onto it the same way, with no model
in between, and its real content clips judged by their own labels: what that rig's mapping and the judges lose on
their own.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.contacts import detect_contacts, skate_per_contact_frame
from dlord.formats.body.geometry import body_hierarchy
from dlord.formats.body.humanoid import CanonicalFrame, canonical_body, from_canonical, map_joints, onto_body
from dlord.formats.body.ik import solve_ik
from dlord.formats.body.joints import foot_indices
from dlord.formats.body.normalize import resample
from dlord.formats.datasets.cache import load_cache
from dlord.formats.motion import metres_per_unit
from dlord.models.engine import Engine
from dlord.models.evaluate import protocol
from dlord.models.evaluate.judges import get_judges
from dlord.models.evaluate.model import canonical
from dlord.models.evaluate.neighbours import NearestJudge
from dlord.models.stylizer import Stylizer, mean_acceleration

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"
RIGS = {"mixamo": "bvhpython_test_freebvh.bvh", "lafan1": "lafan1_gmr_walk1_subject1_cut8.bvh",
        "humanik_zup": "pybvh_test1.bvh", "cmu": "fairmotion_pfnn_hierarchy.bvh",
        "mocapbank": "bvhpython_test_mocapbank.bvh"}
ACTIONS = ("walk", "run")


def onto_rig(motion, rig):
    """`motion` performed by `rig`'s skeleton: canonical joints on the rig's body (`onto_body`: the motion's
    directions on the rig's lengths and torso, the path in leg lengths) in its units and up axis,
    solved onto its hierarchy (the rig's offsets kept; joints outside the canonical body at rest). On the motion's
    own bone lengths the rig could not reach them: its neck missed by 12 cm on the Mixamo rig and the head came out
    below it, a bent neck the judges read as another style."""
    body, _ = canonical_body(motion)
    rig_mapping = map_joints(rig)
    _, rig_frame = canonical_body(rig, rig_mapping)
    frame = CanonicalFrame(rig.units, rig_frame.up_axis, rig_frame.leg_length, 0.0)
    positions = from_canonical(onto_body(body.positions, rig_frame.body_shape), frame)
    names = list(rig_mapping.indices)
    columns = [list(body.joint_names).index(c) for c in names]
    solved = solve_ik(positions[:, columns], [rig.joint_names[rig_mapping.indices[c]] for c in names],
                      rig.skeleton, None, "skeleton", fps=motion.fps, units=rig.units, up_axis=rig.up_axis)
    solved.source = motion.source
    return solved


def judged(engine: Engine, paths: list[Path]) -> np.ndarray:
    """Canonical clips [N, T, J, 3] as the model reads these files, its own normalization undone (a cache made by
    another preprocess has other offsets: the feet's pitch moves its mean height 4 cm)."""
    normalized = np.stack([engine.prepare(formats.read(p)).normalized for p in paths])
    return canonical(normalized, engine.stats.to_dict())


def canonical_metres(engine: Engine, path: Path) -> tuple:
    """(the prepared clip, its canonical joints in the rig's frame, in metres [T, 19, 3]) of a file."""
    clip = engine.prepare(formats.read(path))
    mpu = metres_per_unit(clip.motion.units) or 1.0
    return clip, from_canonical(canonical_body(clip.motion, clip.mapping)[0].positions, clip.frame) * mpu


def motion_quality(engine: Engine, path: Path) -> tuple[float, float]:
    """(foot skate in cm per contact frame, mean acceleration in m / frame^2) of a file's canonical joints."""
    clip, p = canonical_metres(engine, path)
    feet = foot_indices(engine.bundle.joint_names)
    contacts = detect_contacts(p, feet, clip.motion.fps, clip.motion.up_axis, metres_per_unit=1.0)
    return (100 * skate_per_contact_frame(p, contacts, feet, clip.motion.up_axis),
            mean_acceleration(p[None]) or 0.0)


def played_at(engine: Engine, path: Path, fps: float) -> float:
    """Mean acceleration (m / frame^2) of a file's canonical joints played at `fps` (linear resampling over its
    duration): a real take of the target style at the content clip's rate, the reference an output's jitter is
    read against when the style itself moves faster than the content clip."""
    clip, p = canonical_metres(engine, path)
    frames = max(3, int(round((len(p) - 1) / clip.motion.fps * fps)) + 1)
    return mean_acceleration(resample(p, frames)[None]) or 0.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cache")
    ap.add_argument("--model", default=None)
    ap.add_argument("--judges", type=Path, default=None, help="folder to keep the trained judges in")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--rigs", default=",".join(["bandai", *RIGS, "xia"]), help="comma-separated rows to run")
    ap.add_argument("--transfer", default="auto", choices=["auto", "decode", "residual"], help="as stylize's")
    ap.add_argument("--guidance", type=float, default=1.0, help="as stylize's")
    ap.add_argument("--smooth", default="auto", help="as stylize's: a sigma in generator frames, or auto")
    ap.add_argument("--au", default="sample", choices=["sample", "content", "zero"], help="as stylize's --au")
    ap.add_argument("--reader", default=None, help="the model whose input reading (Engine.prepare) the judges read "
                                                    "every file through (default: --model), to compare models that "
                                                    "read their inputs differently on one instrument")
    args = ap.parse_args()
    rows = args.rigs.split(",")
    started = time.time()
    cache = load_cache(args.cache)
    engine = Engine.load(args.model)
    reader = Engine.load(args.reader) if args.reader else engine
    stylizer = Stylizer(engine, transfer=args.transfer, smooth=args.smooth, guidance=args.guidance)
    canon = canonical(cache.positions, cache.norm)
    train, test = cache.indices("train"), cache.indices("test")
    parents, feet = body_hierarchy(cache.joint_names, cache.parents, cache.bones), foot_indices(cache.joint_names)
    reference = np.union1d(train, test)
    nearest = NearestJudge.fit(canon[reference], cache.class_labels[reference], cache.content_labels[reference],
                               reference, parents, feet)
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        folder = args.judges or scratch / "judges"
        folder.mkdir(parents=True, exist_ok=True)
        judges, _ = get_judges(folder, canon[train], cache.content_labels[train], cache.class_labels[train],
                               cache.content_names, cache.class_names, parents, feet)
        b2 = DATA / "bandai_namco" / "Bandai-Namco-Research-Motiondataset-2" / "data"
        styles = sorted({p.stem.split("_")[2] for p in b2.glob("dataset-2_walk_*_003.bvh")})
        sources = {(a, s): b2 / f"dataset-2_{a}_{s}_003.bvh" for a in ACTIONS for s in styles}
        contents = {"bandai": {key: path for key, path in sources.items()}}
        rigs = {}
        for rig_name, rig_file in RIGS.items():
            if rig_name not in rows:
                continue
            rig = rigs[rig_name] = formats.read(DATA / "external_bvh" / rig_file)
            contents[rig_name] = {}
            for key, path in sources.items():
                out = scratch / rig_name / path.name
                out.parent.mkdir(exist_ok=True)
                formats.write(onto_rig(formats.read(path), rig), out)
                contents[rig_name][key] = out
        contents["xia"] = {(cache.content_names[cache.content_labels[i]], cache.class_names[cache.class_labels[i]]):
                           Path(cache.sources[i]) for i in test if "xia" in cache.sources[i]
                           and cache.content_names[cache.content_labels[i]] in ACTIONS}
        index_of = {Path(source).name: i for i, source in enumerate(cache.sources)}

        def judge(paths: list[Path], want: np.ndarray, exclude: np.ndarray | None = None) -> dict:
            verdict = protocol.verdicts(judged(reader, paths), judges, nearest, want[:, 0].astype(int),
                                        exclude)
            return protocol.panel_scores(verdict, want[:, 0].astype(int), want[:, 1].astype(int))

        results, bandai_outputs = {}, None
        for rig_name, clips in contents.items():
            if rig_name not in rows:
                continue
            wanted = {"name": [], "file": []}
            outputs = {"name": [], "file": []}
            quality = []
            for (action, own_style), path in clips.items():
                content_clip = engine.prepare(formats.read(path))
                for target in styles:
                    if target == own_style:
                        continue
                    for how in ("name", "file"):
                        style = target if how == "name" else engine.prepare(
                            formats.read(b2 / f"dataset-2_{action}_{target}_004.bvh"))
                        result = stylizer.stylize([([style], None, content_clip)], au=args.au)[0][0]
                        out = scratch / "out" / rig_name / f"{path.stem}_as_{target}_{how}.bvh"
                        out.parent.mkdir(parents=True, exist_ok=True)
                        info, _ = stylizer.write(result, str(out))
                        outputs[how].append(out)
                        wanted[how].append((cache.content_names.index(action), cache.class_names.index(target),
                                          info.get("ik_error_mean_cm", float("nan"))))
                        if how == "name":
                            target_take = b2 / f"dataset-2_{action}_{target}_004.bvh"
                            quality.append((*motion_quality(engine, out), *motion_quality(engine, path),
                                            played_at(engine, target_take, content_clip.motion.fps)))
            report = {}
            for how in ("name", "file"):
                want = np.array(wanted[how])
                panel = judge(outputs[how], want)
                report[how] = {"judges": panel["judges"], "agreed": panel["agreed"], "outputs": len(want),
                               "ik_error_cm": float(np.nanmean(want[:, 2]))}
            if rig_name == "bandai":
                bandai_outputs = outputs["name"], np.array(wanted["name"])
            elif rig_name in rigs and bandai_outputs is not None:  # the instrument on this rig, without the model
                moved = []
                for path in bandai_outputs[0]:
                    moved.append(scratch / "moved" / rig_name / path.name)
                    moved[-1].parent.mkdir(parents=True, exist_ok=True)
                    formats.write(onto_rig(formats.read(path), rigs[rig_name]), moved[-1])
                panel = judge(moved, bandai_outputs[1])
                report["bandai_outputs_moved"] = {"judges": panel["judges"], "agreed": panel["agreed"]}
            # the instrument on this rig with real motion: the content clips themselves, judged by their own labels
            real = [(cache.content_names.index(action), cache.class_names.index(own)) for action, own in clips]
            panel = judge(list(clips.values()), np.array(real),  # the nearest judge: leave-one-out (its own take)
                          np.array([index_of.get(path.name, -1) for path in clips.values()]))
            report["real_content"] = {"judges": panel["judges"], "agreed": panel["agreed"]}
            q = np.array(quality)
            report["skate_cm"] = {"output": float(q[:, 0].mean()), "content": float(q[:, 2].mean())}
            report["accel_ratio"] = float(q[:, 1].mean() / max(q[:, 3].mean(), 1e-12))
            report["accel_ratio_target_take"] = float(q[:, 1].mean() / max(q[:, 4].mean(), 1e-12))
            results[rig_name] = report
            line = " | ".join(f"{how}: " + " ".join(f"{j} {v['class_acc']:.2f}/{v['content_acc']:.2f}"
                                                    for j, v in report[how]["judges"].items())
                              + f" agreed {report[how]['agreed']['class_acc']:.2f}" for how in ("name", "file"))
            line += " | its real content clips: " + " ".join(
                f"{j} {v['class_acc']:.2f}/{v['content_acc']:.2f}" for j, v in report["real_content"]["judges"].items())
            if "bandai_outputs_moved" in report:
                line += " | Bandai's outputs moved here: " + " ".join(
                    f"{j} {v['class_acc']:.2f}" for j, v in report["bandai_outputs_moved"]["judges"].items())
            print(f"{rig_name:12s} {line} | IK {report['name']['ik_error_cm']:.2f} cm | skate "
                  f"{report['skate_cm']['output']:.2f} vs {report['skate_cm']['content']:.2f} cm | accel "
                  f"{report['accel_ratio']:.2f}x the content's, {report['accel_ratio_target_take']:.2f}x a real take "
                  "of the style at its rate", flush=True)
    results["seconds"] = round(time.time() - started, 1)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
