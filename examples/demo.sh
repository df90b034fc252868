#!/usr/bin/env bash
# The README's main job (run by `make demo`): the class (style) of a neutral jump, the content of a proud walk,
# with the built-in default model, written as a BVH on the walk's own skeleton and drawn as style | content |
# output (docs/example.gif is a copy of that GIF), then a summary of the BVH.
set -euo pipefail
cd "$(dirname "$0")/.."
DLORD=${DLORD:-.venv/bin/dlord}
mkdir -p out
"$DLORD" stylize --style examples/data/neutral_jump.bvh --content examples/data/proud_walk.bvh \
    -o out/proud_walk_as_neutral_jump.bvh --render out/proud_walk_as_neutral_jump.gif
"$DLORD" info out/proud_walk_as_neutral_jump.bvh
