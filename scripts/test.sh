#!/usr/bin/env bash
# The whole test suite: unit tests, integration tests (real meshes from ../shared/meshes), CLI tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$HOME/.cargo/bin:$PATH"
# In CI, a test whose external tool is missing fails instead of skipping.
if [ "${CI:-}" = true ]; then export VRPROPS_REQUIRE_TOOLS=1; fi
# The trainer (burn) is behind the `train` feature; the tests use it, so build everything with it
# once. `--all-targets` builds the cdylib that the C test links (`cargo test` alone does not) with
# the same feature resolution as the tests, so nothing is compiled twice. The GPU trainer (feature
# `gpu`, burn's wgpu backend) is in the same build: tests/train_gpu.rs runs it on Mesa's lavapipe.
features=train,gpu
if [ "${CI:-}" = true ] && [ -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json ]; then
    export VRPROPS_REQUIRE_GPU=1
fi
# The RealSense path (feature `realsense`) is tested against the test-only librealsense that
# scripts/setup.sh makes from the pyrealsense2 wheel; without it tests/realsense.rs says it skips.
rs_pc="$PWD/.tools/realsense/lib/pkgconfig"
if [ -f "$rs_pc/realsense2.pc" ]; then
    export PKG_CONFIG_PATH="$rs_pc${PKG_CONFIG_PATH:+:$PKG_CONFIG_PATH}"
    features=train,realsense,gpu
elif [ "${CI:-}" = true ]; then
    echo "test: librealsense is missing (scripts/setup-realsense.sh failed); CI requires the RealSense tests" >&2
    exit 1
fi
cargo build --locked --all-targets --features "$features"
cargo test --locked --all-targets --features "$features"
