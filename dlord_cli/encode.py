"""`dlord encode`: class, content and AU codes of clips, with the nearest labels ("which style is this clip?")."""
from __future__ import annotations

import json
from pathlib import Path

import click

from .ui import (JointMapUse, UserError, check_outputs, engine_options, force_option, joint_map_option, progress,
                 reading_options, stdin_paths, user_errors, warn)


@click.command()
@click.argument("files", nargs=-1, required=True)
@click.option("--model", metavar="FILE", help="Model bundle (.dlord). Default: $DLORD_MODEL or the built-in model.")
@click.option("-o", "--output", metavar="CODES", help="Write the codes to CODES.h5 or CODES.npz.")
@click.option("--json", "as_json", is_flag=True, help="Print one JSON object per clip list on stdout.")
@joint_map_option
@engine_options
@click.option("-q", "--quiet", is_flag=True, help="No progress bar.")
@force_option
@reading_options
@user_errors
def command(files, model, output, as_json, joint_map, device, threads, runtime, quiet, force, read_options):
    """Encode FILES ('-' reads paths from stdin) and name the nearest class and content label of each.

    \b
      dlord encode examples/data/*.bvh
      dlord encode clip.bvh --json
      dlord encode clips/*.c3d -o codes.h5
      dlord encode odd_rig.bvh --joint-map map.csv
    """
    from dlord.formats.errors import FormatError
    from dlord.formats.motion import too_short_to_label
    from dlord.models.engine import Engine

    paths = [path for f in files for path in (stdin_paths() if f == "-" else [f.strip()]) if path]
    if output and Path(output).suffix.lower() not in (".h5", ".hdf5", ".npz"):
        raise UserError(f"{output}: codes are written as .h5 or .npz")
    if output:
        check_outputs(paths + ([joint_map] if joint_map else []), [output], force=force)  # the map: never overwritten
    joint_map_use = JointMapUse(joint_map)  # a bad map stops the run before the model loads
    engine = Engine.load(model, device, runtime, threads)
    joint_map_use.for_model(engine)
    clips, skipped = [], []
    with progress(quiet or len(paths) < 8) as bar:
        task = bar.add_task("read", total=len(paths), info="", unit="files")
        for path in paths:
            try:
                clips.append(joint_map_use.prepare(engine, read_options.read(path, channels=False)))  # positions only
            except FormatError as exc:
                warn(f"skipped {exc}" if exc.path in (None, path) else f"skipped {path}: {exc}")  # (a --joint-map's)
                skipped.append({"file": path, "reason": exc.reason})
            bar.update(task, advance=1, info=Path(path).name)
    joint_map_use.say_if_unused()
    if not clips:
        raise UserError("no clip could be encoded")
    codes = engine.encode(clips)
    classes = engine.nearest(codes.class_, "class")
    contents = engine.nearest(codes.content, "content")
    rows = [{"file": c.motion.source, "class": cl[0], "class_confidence": round(cl[1], 4), "content": co[0],
             "content_confidence": round(co[1], 4)} for c, cl, co in zip(clips, classes, contents)]
    for clip, row in zip(clips, rows):  # a pose (1-2 frames, e.g. a T-pose) gets no confident label
        if warning := too_short_to_label(clip.motion):
            warn(warning)
            row["warning"] = warning
    if output:
        _write_codes(output, [c.motion.source for c in clips], codes, rows)
    if as_json:
        click.echo(json.dumps({"model": str(engine.bundle_path), "clips": [
            {**r, "class_code": codes.class_[i].tolist(), "content_code": codes.content[i].tolist(),
             "au_code": codes.au[i].tolist()} for i, r in enumerate(rows)], "skipped": skipped}))
    else:
        click.echo("\n".join(row_lines(rows)))
    if skipped:
        raise SystemExit(1)


def row_lines(rows: list[dict]) -> list[str]:
    """'clip.bvh  class elderly (0.49)  content walk (0.27)', one line a clip (encode, and info of its codes). Clips
    of one name in several folders (angry/walk/take1.bvh, old/walk/take1.bvh) are named by their paths."""
    names = [Path(r["file"]).name for r in rows]
    if len(set(names)) < len(names):
        names = [r["file"] for r in rows]
    width = max(map(len, names), default=0)
    return [f"{name:<{width}}  class {r['class']} ({r['class_confidence']:.2f})  content "
            f"{r['content']} ({r['content_confidence']:.2f})"
            + ("  (labels are a guess: too few frames)" if "warning" in r else "") for name, r in zip(names, rows)]


CODES_KEYS = ("source", "class", "content", "au", "nearest_class", "class_confidence", "nearest_content",
              "content_confidence")


def read_codes(path: Path) -> dict | None:
    """What a CODES file of `encode -o` holds (`dlord info` shows it): its clips, the codes' sizes and each clip's
    nearest labels; None for an HDF5 / NPZ file that is no such file (a cache, a motion archive)."""
    import numpy as np

    if path.suffix.lower() == ".npz":
        with np.load(path, allow_pickle=False) as f:
            if not set(CODES_KEYS) <= set(f.files):
                return None
            data = {k: f[k] for k in CODES_KEYS}
    else:
        import h5py

        with h5py.File(path, "r") as f:
            if not set(CODES_KEYS) <= set(f.keys()):
                return None
            data = {k: f[k].asstr()[()] if f[k].dtype.kind == "O" else f[k][()] for k in CODES_KEYS}
    rows = [{"file": str(file), "class": str(c), "class_confidence": float(cc), "content": str(n),
             "content_confidence": float(nc)}
            for file, c, cc, n, nc in zip(data["source"], data["nearest_class"], data["class_confidence"],
                                          data["nearest_content"], data["content_confidence"])]
    return {"kind": "codes", "path": str(path), "clips": len(rows),
            "code_sizes": {k: int(np.shape(data[k])[-1]) for k in ("class", "content", "au")}, "rows": rows}


def _write_codes(path: str, sources: list[str], codes, rows: list[dict]) -> None:
    import numpy as np

    from dlord.formats.atomic import atomic_path

    labels = {"nearest_class": np.array([r["class"] for r in rows]),
              "nearest_content": np.array([r["content"] for r in rows]),
              "class_confidence": np.array([r["class_confidence"] for r in rows]),
              "content_confidence": np.array([r["content_confidence"] for r in rows])}
    with atomic_path(path) as tmp:
        if Path(path).suffix.lower() == ".npz":
            with open(tmp, "wb") as f:
                np.savez(f, source=np.array(sources), **codes.as_dict(), **labels)
        else:
            import h5py

            with h5py.File(tmp, "w") as f:
                f.create_dataset("source", data=np.array(sources, dtype=object), dtype=h5py.string_dtype())
                for key, value in codes.as_dict().items():
                    f.create_dataset(key, data=value)
                for key, value in labels.items():
                    f.create_dataset(key, data=value.astype(object) if value.dtype.kind == "U" else value,
                                     dtype=h5py.string_dtype() if value.dtype.kind == "U" else None)
