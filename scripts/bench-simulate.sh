#!/usr/bin/env bash
# Benchmark of the FEM deformation sampler (random mode, release build, all cores):
# the built-in sponge (1,000 samples) and Spot and Bob from ../shared/meshes scaled to
# hand-held size (200 samples each). Prints samples per second and where the time goes.
# Usage: bash scripts/bench-simulate.sh [OUT_DIR]   (default: target/bench-simulate)
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$HOME/.cargo/bin:$PATH"
shared="${VRPROPS_SHARED:-../shared}"
out="${1:-target/bench-simulate}"
mkdir -p "$out"
cargo build --release --locked --bin vrprops
bin=target/release/vrprops
"$bin" demo-object sponge -o "$out/sponge.glb" 2>/dev/null
run() { # name mesh count extra...
    local name=$1 mesh=$2 count=$3; shift 3
    mkdir -p "$out/$name"
    local t0=$(date +%s.%N)
    "$bin" simulate "$mesh" --count "$count" --seed 1 -o "$out/$name/deformations.npy" --progress none "$@"
    local t1=$(date +%s.%N)
    python3 - "$out/$name/simulate.json" "$name" "$t0" "$t1" <<'PY'
import json, sys
r = json.load(open(sys.argv[1])); name = sys.argv[2]; wall = float(sys.argv[4]) - float(sys.argv[3])
s = [x for x in r["samples"] if x["stats"]]
asm = sum(x["stats"]["assembly_seconds"] for x in s); sol = sum(x["stats"]["solve_seconds"] for x in s); tot = sum(x["seconds"] for x in s)
print(f"{name}: {len(s)} samples in {wall:.1f} s wall ({len(s)/wall:.1f} samples/s, grid {r['grid']['elements']} elements), "
      f"{r['failed']} failed; per-sample CPU time: {1000*tot/len(s):.1f} ms = CG solve {100*sol/tot:.0f}%, "
      f"rotations+forces {100*asm/tot:.0f}%, draw+mapping {100*(tot-asm-sol)/tot:.0f}%; "
      f"Newton {sum(x['stats']['newton_iterations'] for x in s)/len(s):.1f}, CG {sum(x['stats']['cg_iterations'] for x in s)/len(s):.0f} iterations per sample")
PY
}
run sponge "$out/sponge.glb" 1000
run spot "$shared/meshes/spot/spot_triangulated.obj" 200 --scale 0.1
run bob "$shared/meshes/bob/bob_tri.obj" 200 --scale 0.1
