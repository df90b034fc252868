#!/usr/bin/env bash
# Regenerates the built-in default model, models/default/xia_quick.dlord, with dlord's own pipeline:
# the Xia subset (41 BVH clips; ../shared/data/xia_subset, or the folder given as $1) -> cache -> `--preset quick`
# (seed 0; deterministic on CPU) -> a float16 bundle (about 14 MB). About 3-4 minutes on 2 CPU cores.
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-../shared/data/xia_subset}
DLORD=${DLORD:-.venv/bin/dlord}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
"$DLORD" preprocess "$DATA" -o "$WORK/xia.h5" --layout xia --seed 0 --quiet
"$DLORD" train "$WORK/xia.h5" -o "$WORK/run" --preset quick --seed 0 --device cpu --half --quiet
mkdir -p models/default
cp "$WORK/run/model.dlord" models/default/xia_quick.dlord.part
mv models/default/xia_quick.dlord.part models/default/xia_quick.dlord
ls -l models/default/xia_quick.dlord
