#!/usr/bin/env bash
# The README's main job (run by `make demo`): the style of an elderly walk (a Bandai-Namco take on its 22-joint rig,
# in cm) on the action of a proud walk (a Xia clip on the CMU 31-joint rig, another actor), with the built-in
# model: written as a BVH on the walk's own rig and drawn as style | content | output (docs/example.gif is a
# copy of that GIF), then a summary of the BVH. --force: a second `make demo` replaces the first one's files (dlord
# refuses to overwrite an earlier output unless told to).
set -euo pipefail
cd "$(dirname "$0")/.."
DLORD=${DLORD:-.venv/bin/dlord}
mkdir -p out
"$DLORD" stylize --style examples/data/elderly_walk.bvh --content examples/data/proud_walk.bvh \
    -o out/proud_walk_as_elderly_walk.bvh --render out/proud_walk_as_elderly_walk.gif --force
"$DLORD" info out/proud_walk_as_elderly_walk.bvh
