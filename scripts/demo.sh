#!/usr/bin/env bash
# The main job on the built-in demo object: `vrprops demo` builds the soft sponge prop from its
# mesh (FEM deformations, alignment, PCA blendshapes, online synthetic images, CNN training
# with the compact preset for 2 minutes, ONNX export, packaging), tracks a room and a studio
# sequence with colour and depth noise through the real tracker, and writes demo/report.html
# (frames with the prediction re-rendered over them, errors over time, the blendshapes at
# +/-2 s.d.). A rerun reuses the built prop (demo/sponge.build/ keeps every finished stage). The
# target is 15 minutes on 2 cores; the measured fresh-clone time is in docs/performance.md.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh --demo
export PATH="$HOME/.cargo/bin:$PATH"
cargo build --release --locked --features train --bin vrprops
target/release/vrprops demo -o demo "$@"
