#!/usr/bin/env bash
# Every benchmark in one rerunnable command (release builds, all cores), stage by stage:
#   FEM samples/s (scripts/bench-simulate.sh), PCA time and memory at the paper's scale
#   (scripts/bench-blendshapes.sh, 7,000 samples of Bob; BENCH_PCA_COUNT to change), PCA beside
#   scikit-learn on one 6,300 x 30,726 matrix (scripts/bench-pca.sh), renderer
#   fps (bench_render), render + preprocess images/s (bench_dataset), training images/s and
#   predictor latency (bench_train, with --features train; BENCH_PAPER_STEPS=0 skips the paper
#   network's training steps), tracker latency and fps (bench_track), the depth fit's time and
#   accuracy against the k-d tree path (bench_depth_fit), arrival-to-pose latency p50/p99 with
#   one prop and with two props on one shared camera (`vrprops track --realtime`), and
#   `vrprops eval` on the test prop. Output: target/bench/*.txt and target/bench/summary.md, the body of
#   docs/performance.md. Takes about 20 minutes on 2 cores.
# Usage: bash scripts/bench.sh
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$HOME/.cargo/bin:$PATH"
out=target/bench
mkdir -p "$out"
cargo build --release --locked --features train --bin vrprops --examples
run() { # name command...
    local name=$1; shift
    echo "bench: $name" >&2
    "$@" > "$out/$name.txt" 2>&1 || { cat "$out/$name.txt"; exit 1; }
}
run simulate bash scripts/bench-simulate.sh "$out/simulate"
run blendshapes bash scripts/bench-blendshapes.sh "$out/blendshapes" "${BENCH_PCA_COUNT:-7000}"
run pca bash scripts/bench-pca.sh "$out/pca"
run render target/release/examples/bench_render
run dataset target/release/examples/bench_dataset
BENCH_PAPER_STEPS="${BENCH_PAPER_STEPS:-0}" run train target/release/examples/bench_train
# On a machine with a GPU: BENCH_GPU=gpu (wgpu) or BENCH_GPU=cuda measures the GPU trainer too
# (its own target folder: the GPU features change the whole dependency build).
if [ -n "${BENCH_GPU:-}" ]; then
    cargo build --release --locked --features "$BENCH_GPU" --example bench_train --target-dir target/gpu
    BENCH_DEVICES=gpu BENCH_PAPER_STEPS="${BENCH_PAPER_STEPS_GPU:-10}" run train_gpu target/gpu/release/examples/bench_train
fi
run track target/release/examples/bench_track
run depth_fit target/release/examples/bench_depth_fit
run latency bash -c 'target/release/vrprops track tests/data/sponge.vrprop --source synthetic:1 --realtime --background --frames 300 --quiet 2>&1 | tail -1; target/release/vrprops track tests/data/sponge.vrprop tests/data/spot.vrprop --source synthetic:1 --realtime --frames 300 --quiet 2>&1 | tail -2'
run eval target/release/vrprops eval tests/data/sponge.vrprop --count 300 --seed 7 -o "$out/eval"
{
    echo "Machine: $(nproc) CPU threads, $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //'), $(date -u +%Y-%m-%d)"
    for f in simulate blendshapes pca render dataset train train_gpu track depth_fit latency eval; do
        [ -f "$out/$f.txt" ] || continue
        echo
        echo "### $f"
        echo
        echo '```'
        grep -v '^bench:' "$out/$f.txt" | tail -40
        echo '```'
    done
} > "$out/summary.md"
echo "bench: wrote $out/summary.md" >&2
