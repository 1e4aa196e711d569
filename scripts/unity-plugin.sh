#!/usr/bin/env bash
# Builds the native library for the Unity package and puts it, with ONNX Runtime, in
# unity-package/Plugins/Linux/x86_64/ (the committed .meta files hold their import settings).
#   scripts/unity-plugin.sh            # release build, RealSense support if librealsense is found
#   VRPROPS_FEATURES= scripts/unity-plugin.sh   # without RealSense (synthetic/images sources only)
# Windows and macOS: build `cargo build --release --lib` there and copy vrprops.dll /
# libvrprops.dylib and onnxruntime.dll / libonnxruntime.dylib to Plugins/Windows/x86_64 or
# Plugins/macOS (see unity-package/Documentation~/index.md).
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$HOME/.cargo/bin:$PATH"
features="${VRPROPS_FEATURES-auto}"
if [ "$features" = auto ]; then
    features=""
    if pkg-config --exists realsense2 2>/dev/null; then
        features=realsense
    fi
fi
cargo build --release --locked --lib ${features:+--features "$features"}
dst=unity-package/Plugins/Linux/x86_64
mkdir -p "$dst"
cp target/release/libvrprops.so "$dst/libvrprops.so.part" && mv "$dst/libvrprops.so.part" "$dst/libvrprops.so"
# ONNX Runtime beside the plugin, unversioned so Unity's plugin importer takes it (vrprops looks
# for libonnxruntime.so beside itself).
ort="${ORT_DYLIB_PATH:-.tools/onnxruntime/lib/libonnxruntime.so.1.32.0}"
if [ ! -f "$ort" ]; then
    bash scripts/setup.sh
fi
cp "$ort" "$dst/libonnxruntime.so.part" && mv "$dst/libonnxruntime.so.part" "$dst/libonnxruntime.so"
echo "unity-plugin: $dst/libvrprops.so${features:+ (features: $features)} and $dst/libonnxruntime.so"
