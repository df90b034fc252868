"""What Blender sees of a file dlord wrote, against dlord's own reading: run by hand, in two steps, since bpy is no
dependency of dlord.

    BPY_PYTHON benchmarks/blender_check.py IN.(bvh|glb|fbx) SEEN.npz [--fps N] [--scale S] [--keep-fps] [--up Z]
        [--export-bvh X.bvh] [--export-fbx X.fbx]                      # with a Python that has `bpy` (Blender 4.2)
    python benchmarks/blender_check.py --compare SEEN.npz REF.(bvh|fbx) [--scale S]        # in dlord's venv

The first imports IN into an empty scene with Blender's import defaults (BVH: Forward -Z, Up Y, Scale --scale, one
BVH frame per scene frame from frame 1, the scene left at 24 fps unless --keep-fps ticks "Update Scene FPS" and
"Update Scene Duration"; `--up Z`: Up Z, Forward Y, for a Z-up file; glTF / FBX: as Blender places them) and saves what an animator looks at: the bones (names,
parents, rest heads, tails and axes, world space), the scene fps, the action's frame range, each bone's world head
and tail at each whole frame. `--fps` sets the scene fps first (glTF keys land at seconds x scene fps).
`--export-*` then writes the imported armature with Blender's exporters (defaults), an animator's round trip.
The second reads REF with dlord and prints the joints, frames and fps either side and the largest joint position
error in cm: REF is the BVH Blender imported (its default axes: (x, y, z) -> (x, -z, y), times --scale), or for
a .glb the BVH of the same stylize call (metres, Z up by dlord's up axis; times resampled at the scene fps), or
the .fbx Blender imported itself (read by dlord with ufbx; Blender places it in metres, Z up by its UpAxis), or a
file Blender exported (--export-*: a BVH holds Blender's world as it is, an FBX the scene's metres, Y up).
"""
import sys
from pathlib import Path

import numpy as np


def _options(argv: list[str], flags: dict) -> tuple[list[str], dict]:
    paths, it = [], iter(argv)
    for a in it:
        if a.startswith("--"):
            flags[a[2:]] = True if isinstance(flags.get(a[2:]), bool) else next(it)
        else:
            paths.append(a)
    return paths, flags


def seen_by_blender(argv: list[str]) -> None:
    import bpy

    (src, out), opts = _options(argv, {"fps": None, "scale": 1.0, "keep-fps": False, "up": "Y", "export-bvh": None,
                                       "export-fbx": None})
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    if opts["fps"]:
        scene.render.fps, scene.render.fps_base = int(round(float(opts["fps"]))), 1.0
    ext = src.rsplit(".", 1)[-1].lower()
    if ext == "bvh":
        bpy.ops.import_anim.bvh(filepath=src, global_scale=float(opts["scale"]), update_scene_fps=opts["keep-fps"],
                                update_scene_duration=opts["keep-fps"], axis_up=opts["up"],
                                axis_forward="Y" if opts["up"] == "Z" else "-Z")
    elif ext == "glb":
        bpy.ops.import_scene.gltf(filepath=src)
    elif ext == "fbx":
        bpy.ops.import_scene.fbx(filepath=src)
    else:
        raise SystemExit(f"{src}: not a .bvh, .glb or .fbx")
    arm = next(o for o in scene.objects if o.type == "ARMATURE")
    bones = list(arm.data.bones)
    names = [b.name for b in bones]
    mw = arm.matrix_world
    action = arm.animation_data.action if arm.animation_data else None
    start, end = action.frame_range if action else (scene.frame_start, scene.frame_start)
    frames = np.arange(int(round(start)), int(round(end)) + 1)
    pose = [arm.pose.bones[n] for n in names]
    heads, tails = np.empty((2, len(frames), len(bones), 3))
    for i, f in enumerate(frames):
        scene.frame_set(int(f))
        heads[i] = [list(mw @ p.head) for p in pose]
        tails[i] = [list(mw @ p.tail) for p in pose]
    np.savez(out, names=np.array(names), parents=np.array([names.index(b.parent.name) if b.parent else -1
                                                           for b in bones]),
             rest_heads=np.array([list(mw @ b.head_local) for b in bones]),
             rest_tails=np.array([list(mw @ b.tail_local) for b in bones]),
             rest_axes=np.array([[list(r) for r in mw.to_3x3() @ b.matrix_local.to_3x3()] for b in bones]),
             fps=scene.render.fps / scene.render.fps_base, frame_range=np.array([start, end]), frames=frames,
             positions=heads, tails=tails, source=str(Path(src).resolve()), up=opts["up"])
    print(f"{src}: {len(bones)} bones, frames {start:g}-{end:g} at scene fps {float(np.load(out)['fps']):g}")
    bpy.ops.object.select_all(action="DESELECT")
    arm.select_set(True)
    bpy.context.view_layer.objects.active = arm
    if opts["export-bvh"]:
        bpy.ops.export_anim.bvh(filepath=opts["export-bvh"], frame_start=int(frames[0]), frame_end=int(frames[-1]))
    if opts["export-fbx"]:
        bpy.ops.export_scene.fbx(filepath=opts["export-fbx"], use_selection=True)


def compare(argv: list[str]) -> None:
    from dlord import formats
    from dlord.formats.body.normalize import up_rotation

    (seen_path, ref), opts = _options(argv, {"scale": 1.0})
    seen, motion = np.load(seen_path), formats.read(ref)
    points = motion.positions.astype(np.float64)
    scale, fps = float(opts["scale"]), float(seen["fps"])
    name = Path(ref).name
    source = str(seen["source"])
    fbx_itself = source.endswith(".fbx") and Path(source) == Path(ref).resolve()
    if source.endswith(".glb") or fbx_itself:  # metres, Z up by dlord's up axis (FBX: by its UpAxis)
        points = (motion.metres_per_unit() or 1.0) * points @ up_rotation(motion.up_axis).T
        first = seen["frame_range"][0] if fbx_itself else 0.0  # (FBX: its take's first key at the action's start)
        at = np.clip((seen["frames"] - first) / fps * motion.fps, 0, motion.n_frames - 1)  # keys at seconds x fps
        low = np.floor(at).astype(int)
        high, w = np.minimum(low + 1, motion.n_frames - 1), (at - low)[:, None, None]
        points, cm = points[low] * (1 - w) + points[high] * w, 100.0
    elif Path(source) != Path(ref).resolve():  # a file Blender exported
        if ref.endswith(".fbx"):  # Y up, the scene's metres in the file's unit
            points, cm = (motion.metres_per_unit() or 1.0) * points @ up_rotation(motion.up_axis).T, 100.0
        else:  # BVH: Blender's world as it is, in the units dlord finds
            cm = 100.0 * (motion.metres_per_unit() or 0.01)
    else:  # the BVH Blender imported, with its defaults
        points = scale * points @ up_rotation(str(seen["up"]).lower()).T  # Up Z, Forward Y: as it is
        cm = 100.0 * (motion.metres_per_unit() or 0.01) / scale
    names = list(seen["names"])
    common = [n for n in motion.joint_names if n in names]
    n = min(len(points), len(seen["positions"]))
    error = cm * np.linalg.norm(seen["positions"][:n, [names.index(c) for c in common]]
                                - points[:n, [motion.joint_names.index(c) for c in common]], axis=-1)
    worst = np.unravel_index(np.argmax(error), error.shape)
    print(f"{name}: dlord {motion.n_joints} joints, {motion.n_frames} frames at {motion.fps:.6g} fps "
          f"({motion.units}, {motion.up_axis} up) | Blender {len(names)} bones, frames {seen['frame_range'][0]:g}-"
          f"{seen['frame_range'][1]:g} at {fps:g} fps | not in Blender: {len(motion.joint_names) - len(common)} | "
          f"max error {error.max():.4f} cm (frame {worst[0]}, {common[worst[1]]}), mean {error.mean():.5f} cm")


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    compare(args[1:]) if args[:1] == ["--compare"] else seen_by_blender(args)
