#!/usr/bin/env bash
# The main job on the built-in demo object. Until `vrprops build` lands (issue 9), this runs the
# most complete part that exists: build the demo sponge and box, write them as GLB (the format that
# carries a prop to Unity) and PLY, check them with `vrprops info`, and simulate 200 random
# deformations of the sponge with the FEM, align them and build the PCA blendshape model
# (demo/model.glb, demo/blendshapes.json), its palette and a synthetic dataset (demo/dataset/,
# contact sheet demo/dataset/preview.png). Output goes to demo/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$HOME/.cargo/bin:$PATH"
cargo build --release --locked --bin vrprops
bin=target/release/vrprops
mkdir -p demo
for obj in sponge box; do
    "$bin" demo-object "$obj" -o "demo/$obj.glb"
    "$bin" import "demo/$obj.glb" -o "demo/$obj.ply"
    "$bin" info "demo/$obj.glb"
    "$bin" info "demo/$obj.glb" --json > "demo/$obj.info.json"
done
# The soft sponge, deformed 200 times the way a hand handles it (FEM, random mode).
"$bin" simulate demo/sponge.glb --count 200 --seed 1 -o demo/deformations.npy --preview demo/samples --preview-count 4
# Aligned (Kabsch on the shared vertex order) and turned into PCA blendshapes (model.glb).
"$bin" align demo/deformations.npy --mesh demo/sponge.glb -o demo/aligned.npy
"$bin" blendshapes demo/aligned.npy --mesh demo/sponge.glb -o demo/model.glb
"$bin" info demo/model.glb
# Its colour classes (swatch PNG), then a synthetic training set with a contact sheet.
"$bin" palette demo/model.glb -o demo/palette.json --swatch demo/palette.png > /dev/null
rm -rf demo/dataset
"$bin" dataset demo/model.glb -o demo/dataset --count 2048 --seed 1 --preview 16
# The run time: track the prop built by the pipeline that the tests use (the soft sponge,
# tests/data/sponge.vrprop) on the synthetic source for 120 frames, one JSON line per frame
# (pose, weights, quality, latencies, errors against the ground truth) and a summary.
"$bin" track tests/data/sponge.vrprop --source synthetic:1 --frames 120 --summary demo/track-summary.json > demo/track.jsonl
echo "demo: wrote $(ls demo | tr '\n' ' ')"
