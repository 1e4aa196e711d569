#!/usr/bin/env bash
# The whole test suite: unit tests, integration tests (real meshes from ../shared/meshes), CLI tests.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
export PATH="$HOME/.cargo/bin:$PATH"
cargo test --locked --all-targets
