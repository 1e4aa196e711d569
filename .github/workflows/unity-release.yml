# UNTESTED HERE: no Windows or macOS machine (and no GitHub Actions) is reachable from the
# machines this repository is developed on. It is written to the documented behaviour of the
# tools it calls; expect to fix details on its first run.
#
# Builds the native plugin on Windows x86_64 (MSVC) and macOS (arm64 + x86_64, one universal
# dylib), takes ONNX Runtime's library from the PyPI wheel of each platform, and assembles the
# Unity package tarball on Linux with scripts/unity-package.sh --extra (each plugin gets the
# importer settings of scripts/unity-meta/).
name: unity-release
on:
  workflow_dispatch:
  push:
    tags: ["v*"]
jobs:
  windows:
    runs-on: windows-latest
    steps:
      - uses: actions/checkout@v4
      - run: rustup toolchain install stable --profile minimal
      - run: cargo build --release --locked --lib
      - name: ONNX Runtime from the PyPI wheel
        shell: bash
        run: |
          python -m pip download --no-deps --only-binary=:all: onnxruntime==1.32.0 -d wheel
          python -c "import zipfile,glob; z=zipfile.ZipFile(glob.glob('wheel/*.whl')[0]); [z.extract(n,'ort') for n in z.namelist() if n.endswith('onnxruntime.dll')]"
          mkdir -p extra/Windows/x86_64
          cp target/release/vrprops.dll extra/Windows/x86_64/
          cp $(find ort -name onnxruntime.dll) extra/Windows/x86_64/
      - uses: actions/upload-artifact@v4
        with: { name: windows, path: extra }
  macos:
    runs-on: macos-14
    steps:
      - uses: actions/checkout@v4
      - run: rustup toolchain install stable --profile minimal --target x86_64-apple-darwin,aarch64-apple-darwin
      - run: |
          cargo build --release --locked --lib --target aarch64-apple-darwin
          cargo build --release --locked --lib --target x86_64-apple-darwin
          mkdir -p extra/macOS
          lipo -create -output extra/macOS/libvrprops.dylib \
            target/aarch64-apple-darwin/release/libvrprops.dylib \
            target/x86_64-apple-darwin/release/libvrprops.dylib
          install_name_tool -id @loader_path/libvrprops.dylib extra/macOS/libvrprops.dylib
      - name: ONNX Runtime from the PyPI wheel (arm64)
        run: |
          python3 -m pip download --no-deps --only-binary=:all: --platform macosx_14_0_arm64 onnxruntime==1.32.0 -d wheel
          python3 -c "import zipfile,glob; z=zipfile.ZipFile(glob.glob('wheel/*.whl')[0]); [z.extract(n,'ort') for n in z.namelist() if 'libonnxruntime' in n and n.endswith('.dylib')]"
          cp $(find ort -name 'libonnxruntime*.dylib' | head -1) extra/macOS/libonnxruntime.dylib
      - uses: actions/upload-artifact@v4
        with: { name: macos, path: extra }
  package:
    needs: [windows, macos]
    runs-on: ubuntu-latest
    container: debian:bookworm
    steps:
      - run: apt-get update -qq && apt-get install -y -qq git curl build-essential pkg-config python3 python3-pip patchelf
      - uses: actions/checkout@v4
      - run: curl -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal
      - uses: actions/download-artifact@v4
        with: { path: artifacts }
      - run: |
          mkdir -p extra
          cp -r artifacts/windows/. extra/
          cp -r artifacts/macos/. extra/
          git config --global --add safe.directory "$PWD"
          VRPROPS_FEATURES= bash scripts/unity-package.sh --extra extra
      - uses: actions/upload-artifact@v4
        with: { name: unity-package, path: target/unity/*.tgz }
