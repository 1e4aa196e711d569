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
# the same feature resolution as the tests, so nothing is compiled twice.
cargo build --locked --all-targets --features train
cargo test --locked --all-targets --features train
