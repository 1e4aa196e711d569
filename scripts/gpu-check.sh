#!/usr/bin/env bash
# The GPU trainer's figures on a machine with a GPU (issue 23): images/s per preset and backend,
# then the demo sponge trained on the GPU with the compact preset for the CPU demo's wall-clock
# (4 minutes) and with the paper preset for PAPER_MIN minutes, each measured on fresh test
# samples (network alone, MSE per standardised parameter; the paper's sponge: 0.239).
#
# Usage: bash scripts/gpu-check.sh [BIN_DIR]
#   BIN_DIR holds `vrprops` and `bench_train` built with `--features gpu` (or `cuda`) and
#   `--release`; without it they are built here (needs crates.io). A machine that cannot reach
#   crates.io (the tool library's device machine) gets them prebuilt, stripped, with
#   libonnxruntime.so beside them (ORT_DYLIB_PATH).
# Env: PAPER_MIN (default 5), OUT (default target/gpu-check).
# Output: $OUT/bench.txt, $OUT/{compact,paper}.json (the test metrics), $OUT/summary.txt.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${OUT:-target/gpu-check}
mkdir -p "$out"
if [ $# -ge 1 ]; then
    bin=$1
else
    export PATH="$HOME/.cargo/bin:$PATH"
    cargo build --release --locked --features gpu --bin vrprops --example bench_train --target-dir target/gpu
    bin=target/gpu/release
    [ -x "$bin/bench_train" ] || cp target/gpu/release/examples/bench_train "$bin/"
fi
v="$bin/vrprops"
[ -x "$v" ] && [ -x "$bin/bench_train" ] || { echo "gpu-check: no vrprops and bench_train in $bin" >&2; exit 2; }
BENCH_DEVICES=cpu,gpu BENCH_PAPER_STEPS=10 "$bin/bench_train" | tee "$out/bench.txt"
"$v" demo-object sponge -o "$out/sponge.glb"
for preset in compact paper; do
    minutes=4
    [ "$preset" = paper ] && minutes=${PAPER_MIN:-5}
    "$v" build "$out/sponge.glb" -o "$out/$preset.vrprop" --work "$out/$preset.build" \
        --preset "$preset" --device gpu --time-limit-min "$minutes" --progress none
    cp "$out/$preset.build/train/test.json" "$out/$preset.json"
done
python3 - "$out" <<'EOF' | tee "$out/summary.txt"
import json, sys
out = sys.argv[1]
for preset in ("compact", "paper"):
    m = json.load(open(f"{out}/{preset}.json"))
    t = json.load(open(f"{out}/{preset}.build/train/train.json"))
    print(f"{preset}: {t['device']}; {len(t['history'])} epochs, "
          f"{t['history'][-1]['images_per_s']:.1f} img/s, "
          f"{t['history'][-1].get('data_wait_s', 0):.1f} s waiting for data in the last epoch; "
          f"network alone MSE per standardised parameter {m['mse_per_param']:.3f} (paper: 0.239), "
          f"rotation median {m['rotation_median_deg']:.1f} deg")
EOF
