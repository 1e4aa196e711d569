#!/usr/bin/env bash
# Installs what a bare machine needs to build and test vrprops. Idempotent; safe to rerun.
# `setup.sh --demo` installs only what `scripts/demo.sh` needs: the Rust toolchain, a C compiler
# and ONNX Runtime's shared library taken from the PyPI wheel into .tools/onnxruntime/ (the
# predictor's project-local fallback). Without it, also what the tests need: rustfmt and clippy,
# patchelf, Mesa's lavapipe, Mono (the C# tests), the glTF validator (npm), numpy, scikit-fem and
# onnx (PyPI), and librealsense from the pyrealsense2 wheel. The test tools take minutes of apt
# and pip on a bare machine, which the demo does not wait for.
set -euo pipefail
demo_only=false
if [ "${1:-}" = "--demo" ]; then
    demo_only=true
fi

if ! command -v cargo >/dev/null 2>&1; then
    if [ -x "$HOME/.cargo/bin/cargo" ]; then
        export PATH="$HOME/.cargo/bin:$PATH"
    else
        echo "setup: cargo not found. Install Rust >= 1.85 (https://rustup.rs) and rerun." >&2
        exit 1
    fi
fi

# Native build tools for crates with C parts.
if ! command -v cc >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        apt-get update -qq && apt-get install -y -qq build-essential pkg-config
    else
        echo "setup: a C compiler (cc) is needed; install build-essential" >&2
        exit 1
    fi
fi

# ONNX Runtime: the shared library from the PyPI wheel (no other download works here). The
# predictor finds it by ORT_DYLIB_PATH, beside the executable/cdylib, then this project copy.
ORT_VERSION=1.32.0
root="$(cd "$(dirname "$0")/.." && pwd)"
ort_lib="$root/.tools/onnxruntime/lib/libonnxruntime.so.$ORT_VERSION"
if [ ! -f "$ort_lib" ] && command -v python3 >/dev/null 2>&1; then
    tmp="$(mktemp -d)"
    if python3 -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
        "onnxruntime==$ORT_VERSION" -d "$tmp" >/dev/null 2>&1; then
        mkdir -p "$root/.tools/onnxruntime/lib"
        python3 - "$tmp" "$root/.tools/onnxruntime/lib" <<'PY'
import sys, zipfile, glob, os
src, dst = sys.argv[1], sys.argv[2]
whl = glob.glob(os.path.join(src, "onnxruntime-*.whl"))[0]
with zipfile.ZipFile(whl) as z:
    for n in z.namelist():
        if n.startswith("onnxruntime/capi/libonnxruntime"):
            out = os.path.join(dst, os.path.basename(n))
            with z.open(n) as f, open(out + ".part", "wb") as g:
                g.write(f.read())
            os.replace(out + ".part", out)
PY
    else
        echo "setup: could not fetch onnxruntime==$ORT_VERSION from PyPI; predictor tests will skip" >&2
    fi
    rm -rf "$tmp"
fi

if [ "$demo_only" = true ]; then
    exit 0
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

# patchelf (Debian), used by scripts/unity-package.sh to give the packaged plugins a $ORIGIN run path.
if ! command -v patchelf >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq patchelf >/dev/null) \
            || echo "setup: could not install patchelf; tests/unity_package.rs will skip" >&2
    else
        echo "setup: patchelf not found; install it (apt) for the Unity package tarball" >&2
    fi
fi

# Mesa's software Vulkan driver (lavapipe, Debian's mesa-vulkan-drivers) and the Vulkan loader:
# tests/train_gpu.rs runs the GPU training path (feature `gpu`, burn's wgpu backend) on it, so the
# path is tested on machines without a GPU.
if [ ! -e /usr/share/vulkan/icd.d/lvp_icd.x86_64.json ] && [ ! -e /usr/share/vulkan/icd.d/lvp_icd.json ]; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq \
            mesa-vulkan-drivers libvulkan1 >/dev/null) \
            || echo "setup: could not install mesa-vulkan-drivers; tests/train_gpu.rs will skip" >&2
    else
        echo "setup: Mesa's lavapipe not found; install mesa-vulkan-drivers (apt) for the GPU-path test" >&2
    fi
fi

# Mono's C# compiler and runtime (Debian's mono-devel), used by tests/csharp_bindings.rs to compile
# the Unity package's scripts (C# 7.2, mcs -sdk:4.7.1) and run its C# tests against the cdylib.
if ! command -v mcs >/dev/null 2>&1 || ! command -v mono >/dev/null 2>&1; then
    if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
        (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq mono-devel >/dev/null) \
            || echo "setup: could not install mono-devel; the C# tests will skip" >&2
    else
        echo "setup: mcs/mono not found; install mono-devel (apt) for the C# tests" >&2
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

# scikit-fem (pure Python, on numpy and scipy), the reference solver of tests/fem_cli.rs
# (tests/fem_skfem.py).
if command -v python3 >/dev/null 2>&1 && ! python3 -c "import skfem" >/dev/null 2>&1; then
    python3 -m pip install --quiet --disable-pip-version-check scikit-fem \
        || echo "setup: could not install scikit-fem from PyPI; tests/fem_cli.rs's comparison will skip" >&2
fi

# onnx (PyPI), used by tests to run onnx.checker on the exported model.
if command -v python3 >/dev/null 2>&1 && ! python3 -c "import onnx" >/dev/null 2>&1; then
    python3 -m pip install --quiet --disable-pip-version-check onnx \
        || echo "setup: could not install onnx from PyPI; the ONNX checker test will skip" >&2
fi

# librealsense for the RealSense tests (recording + playback without a camera): the C library
# inside the PyPI wheel pyrealsense2, presented as librealsense2.so + realsense2.pc in
# .tools/realsense (scripts/setup-realsense.sh). Test-only: users install librealsense >= 2.56.
if [ ! -f "$root/.tools/realsense/lib/pkgconfig/realsense2.pc" ]; then
    bash "$root/scripts/setup-realsense.sh" \
        || echo "setup: could not set up librealsense from the pyrealsense2 wheel; the RealSense tests will skip" >&2
fi
