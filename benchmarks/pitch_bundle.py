"""A model bundle of an older dlord (a training body of 24 values, no foot pitch) given the foot pitch its training
cache's preprocess would give it now: the median over its train clips of their rigs' own pitch, each clip read as
preprocess reads it (`canonical_body`) and the clips' shapes taken together by preprocess's `median_shape`.

    python benchmarks/pitch_bundle.py CACHE BUNDLE -o OUT [--root DIR]

CACHE is the cache the bundle was trained on (its `train` split's `sources` are the original files; a relative
source is looked for under --root, else the cache's folder and the folder above it). The bundle is copied with
`norm["body_shape"]` given its 25th value and nothing else changed; the other 24 values, recomputed from the same
files, are printed against the bundle's as a check that the files are read as preprocess read them.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from dlord import formats
from dlord.formats.body.humanoid import PITCH, canonical_body, median_shape
from dlord.formats.datasets.cache import load_cache


def source_path(source: str, roots: list[Path]) -> Path:
    """A cache's source file: as it is when absolute, else under the first root that holds it."""
    if Path(source).is_absolute():
        return Path(source)
    found = next((root / source for root in roots if (root / source).exists()), None)
    if found is None:
        raise FileNotFoundError(f"{source} is under none of {', '.join(map(str, roots))} (pass --root)")
    return found


def training_shape(cache_path: Path, roots: list[Path]) -> tuple[np.ndarray, int]:
    """(the body shape preprocess gives `cache_path` now [SHAPE_SIZE], the number of train clips read)."""
    cache = load_cache(cache_path)
    paths = [source_path(cache.sources[i], roots) for i in cache.indices("train")]
    return median_shape([canonical_body(formats.read(path))[1].body_shape for path in paths]), len(paths)


def write_with_pitch(bundle: Path, out: Path, pitch: float) -> None:
    """`bundle` copied to `out` with its training body's foot pitch (radians) appended to its 24 values."""
    import torch

    payload = torch.load(bundle, map_location="cpu", weights_only=True)
    meta = json.loads(payload["meta_json"])
    shape = meta["norm"]["body_shape"]
    if len(shape) != PITCH:
        raise ValueError(f"{bundle}: its training body has {len(shape)} values, not an older dlord's {PITCH}")
    meta["norm"]["body_shape"] = [*shape, float(pitch)]
    payload["meta_json"] = json.dumps(meta)
    out.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, out)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("cache", type=Path)
    parser.add_argument("bundle", type=Path)
    parser.add_argument("-o", "--output", type=Path, required=True)
    parser.add_argument("--root", type=Path, action="append", help="where relative sources are (repeatable)")
    args = parser.parse_args()
    roots = args.root or [args.cache.parent, args.cache.parent.parent]
    shape, n = training_shape(args.cache, roots)
    from dlord.models.bundle import load_bundle

    shipped = np.asarray(load_bundle(args.bundle).norm["body_shape"])
    print(f"{n} train clips: foot pitch {shape[PITCH]:.6f} rad ({np.degrees(shape[PITCH]):.2f} deg); the other "
          f"{PITCH} values differ from the bundle's by at most {np.abs(shape[:PITCH] - shipped[:PITCH]).max():.2e}")
    write_with_pitch(args.bundle, args.output, shape[PITCH])
    print(f"wrote {args.output}")


if __name__ == "__main__":
    main()
