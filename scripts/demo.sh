#!/usr/bin/env bash
# The main job on the built-in demo object. Until the later pipeline stages land, this runs the
# most complete part that exists: build the demo sponge and box, write them as GLB (the format that
# carries a prop to Unity) and PLY, and check them with `vrprops info`. Output goes to demo/.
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
echo "demo: wrote $(ls demo | tr '\n' ' ')"
