#!/usr/bin/env bash
# Regenerates the built-in default model, models/default/humanoid.dlord, with dlord's own pipeline: every styled
# clip of ../shared/data on the canonical humanoid body -- Bandai-Namco dataset-2 takes 001-002 + 009-020 (the
# xz archive), dataset-1, and the Xia subset -- one cache of three datasets (`--layout auto` gives each folder its
# own layout and unifies the style names), Bandai-2 takes 003-004 held out as the test split (Xia keeps its own
# 80/20 split; dataset-1 has no take 003-004, so all of it trains). Then the default preset (seed 0, one torch
# thread, deterministic on CPU; stage 2a with its realism term) and a float16 bundle; preprocess puts every clip on
# the cache's median body (`onto_body`). 49 min on 2 CPU cores next to a second training. Runs of this recipe differ a
# lot (FID 24 and 71 for caches 0.001 apart); the shipped file is the best measured run (docs/RESULTS.md (m)), its
# duration model refitted from its checkpoint with a term per dataset (q) and its training body given the feet's
# pitch (r), both of which this script's preprocess and train now do themselves.
#   $1: ../shared/data (default)
set -euo pipefail
cd "$(dirname "$0")/.."
DATA=${1:-../shared/data}
DLORD=${DLORD:-.venv/bin/dlord}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
BANDAI="$DATA/bandai_namco"
mkdir -p "$WORK/bandai-2"
tar xJf "$BANDAI/dataset-2-takes-009-020.tar.xz" -C "$WORK"
ln -s "$WORK"/Bandai-Namco-Research-Motiondataset-2-takes-009-020/*.bvh "$WORK/bandai-2/"
ln -s "$(cd "$BANDAI/Bandai-Namco-Research-Motiondataset-2/data" && pwd)"/*.bvh "$WORK/bandai-2/"
"$DLORD" preprocess "$WORK/bandai-2" "$BANDAI/Bandai-Namco-Research-Motiondataset-1/data" "$DATA/xia_subset" \
    -o "$WORK/humanoid.h5" --test-takes 003,004 --seed 0 --quiet
OMP_NUM_THREADS=1 "$DLORD" train "$WORK/humanoid.h5" -o "$WORK/run" --seed 0 --device cpu --threads 1 --half --quiet
mkdir -p models/default
cp "$WORK/run/model.dlord" models/default/humanoid.dlord.part
mv models/default/humanoid.dlord.part models/default/humanoid.dlord
ls -l models/default/humanoid.dlord
