#!/usr/bin/env bash
# Installs what a bare machine needs to build and test vrprops. Idempotent; safe to rerun.
# Today: the Rust toolchain with rustfmt and clippy (Rust >= 1.85). Later stages add their
# system packages here (ONNX Runtime from PyPI, librealsense test shim, Mono for the C# tests).
set -euo pipefail

if ! command -v cargo >/dev/null 2>&1; then
    if [ -x "$HOME/.cargo/bin/cargo" ]; then
        export PATH="$HOME/.cargo/bin:$PATH"
    else
        echo "setup: cargo not found. Install Rust >= 1.85 (https://rustup.rs) and rerun." >&2
        exit 1
    fi
fi

need_component() {
    if ! cargo "$1" --version >/dev/null 2>&1; then
        if command -v rustup >/dev/null 2>&1; then
            echo "setup: installing the Rust component $2" >&2
            rustup component add "$2"
        else
            echo "setup: 'cargo $1' is missing; install the Rust component $2" >&2
            exit 1
        fi
    fi
}
need_component fmt rustfmt
need_component clippy clippy

# Native build tools for crates with C parts.
if ! command -v cc >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        apt-get update -qq && apt-get install -y -qq build-essential pkg-config
    else
        echo "setup: a C compiler (cc) is needed; install build-essential" >&2
        exit 1
    fi
fi

# The Khronos glTF validator (npm), used by tests/gltf_validator.rs to check the GLB files we write.
if command -v npm >/dev/null 2>&1; then
    root="$(cd "$(dirname "$0")/.." && pwd)"
    if [ ! -d "$root/.tools/node/node_modules/gltf-validator" ]; then
        mkdir -p "$root/.tools/node"
        npm install --silent --no-audit --no-fund --prefix "$root/.tools/node" gltf-validator@2.0.0-dev.3.10 >/dev/null \
            || echo "setup: could not install gltf-validator from npm; tests/gltf_validator.rs will skip" >&2
    fi
else
    echo "setup: npm not found; the glTF validator test will skip (install nodejs and npm)" >&2
fi

# numpy, used by tests/npy_numpy.rs to check that our .npy files are what numpy reads and writes.
if command -v python3 >/dev/null 2>&1 && ! python3 -c "import numpy" >/dev/null 2>&1; then
    python3 -m pip install --quiet --disable-pip-version-check numpy \
        || echo "setup: could not install numpy from PyPI; tests/npy_numpy.rs will skip" >&2
fi
