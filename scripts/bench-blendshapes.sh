#!/usr/bin/env bash
# Benchmark of the PCA blendshape stage at the paper's scale: 7,000 FEM samples of Bob
# (5,344 vertices, from ../shared/meshes), aligned, then PCA. Reports time and peak memory
# (GNU time's maximum resident set size) of `vrprops blendshapes`.
# Usage: bash scripts/bench-blendshapes.sh [OUT_DIR] [COUNT]
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$HOME/.cargo/bin:$PATH"
shared="${VRPROPS_SHARED:-../shared}"
out="${1:-target/bench-blendshapes}"
count="${2:-7000}"
mkdir -p "$out"
cargo build --release --locked --bin vrprops
bin=$(pwd)/target/release/vrprops
mesh="$shared/meshes/bob/bob_tri.obj"
[ -f "$out/deformations.npy" ] || "$bin" simulate "$mesh" --scale 0.1 --count "$count" --seed 1 -o "$out/deformations.npy" --progress none --resume
"$bin" align "$out/deformations.npy" --mesh "$mesh" --scale 0.1 -o "$out/aligned.npy"
if [ -x /usr/bin/time ]; then
    /usr/bin/time -v "$bin" blendshapes "$out/aligned.npy" --mesh "$mesh" --scale 0.1 -o "$out/model.glb" 2> "$out/time.txt" || { cat "$out/time.txt"; exit 1; }
    grep -E "^wrote|Maximum resident|Elapsed" "$out/time.txt"
else
    "$bin" blendshapes "$out/aligned.npy" --mesh "$mesh" --scale 0.1 -o "$out/model.glb"
    echo "(install GNU time, Debian package 'time', for the peak memory)"
fi
