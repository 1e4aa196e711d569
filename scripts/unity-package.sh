#!/usr/bin/env bash
# Assembles the installable Unity package: a UPM tarball (npm-pack layout, everything under
# package/) of the committed unity-package/ files with the Linux x86_64 plugins inside:
# libvrprops.so, ONNX Runtime's libonnxruntime.so and, when the plugin links it, librealsense
# with its own non-system libraries, all found beside the plugin ($ORIGIN run path), never
# through the build machine's paths. Install it in a project with Package Manager > Add package
# from tarball..., or "com.vrprops.tracking": "file:PATH.tgz" in Packages/manifest.json.
#   scripts/unity-package.sh                      # release plugin (scripts/unity-plugin.sh), then the tarball
#   scripts/unity-package.sh --lib FILE -o OUT    # package FILE as the plugin (tests use the debug build)
#   scripts/unity-package.sh --extra DIR          # also the plugins built elsewhere, laid out as
#                                                 # Plugins/: DIR/Windows/x86_64/*.dll, DIR/macOS/*.dylib
# Windows and macOS plugins cannot be built on this machine: .github/workflows/unity-release.yml
# (untested here) builds them and passes them with --extra; each gets the importer settings of
# scripts/unity-meta/ (Editor + Standalone of its OS and CPU).
# Prints the tarball's path and its files with their sizes.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
cd "$root"
lib=""
out=""
extra=""
while [ $# -gt 0 ]; do
    case "$1" in
        --lib) lib="$2"; shift 2 ;;
        -o|--output) out="$2"; shift 2 ;;
        --extra) extra="$2"; shift 2 ;;
        *) echo "unity-package: unknown argument '$1' (use --lib FILE, -o OUT, --extra DIR)" >&2; exit 2 ;;
    esac
done
for tool in patchelf readelf tar python3; do
    if ! command -v "$tool" >/dev/null 2>&1; then
        echo "unity-package: '$tool' is missing: run scripts/setup.sh (it installs patchelf)" >&2
        exit 1
    fi
done
version="$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["version"])' unity-package/package.json)"
out="${out:-target/unity/com.vrprops.tracking-$version.tgz}"
if [ -z "$lib" ]; then
    bash scripts/unity-plugin.sh
    lib=unity-package/Plugins/Linux/x86_64/libvrprops.so
fi
if [ ! -f "$lib" ]; then
    echo "unity-package: no plugin at $lib: build it (cargo build --release --lib) or pass --lib" >&2
    exit 1
fi
ort="${ORT_DYLIB_PATH:-.tools/onnxruntime/lib/libonnxruntime.so.1.32.0}"
if [ ! -f "$ort" ]; then
    bash scripts/setup.sh
fi

stage="$(mktemp -d)"
trap 'rm -rf "$stage"' EXIT
pkg="$stage/package"
mkdir -p "$pkg"
# The committed files only: nothing ignored, local or half-written goes in.
git ls-files -z unity-package | tar --null -T - -cf - | tar -C "$stage" -xf -
cp -a "$stage/unity-package/." "$pkg/"
rm -rf "$stage/unity-package"
# Git's own files are not assets (Unity skips dot files anyway).
find "$pkg" -name '.git*' -type f -delete
plug="$pkg/Plugins/Linux/x86_64"
mkdir -p "$plug"
cp "$lib" "$plug/libvrprops.so"
cp "$ort" "$plug/libonnxruntime.so"

# A plugin .meta for a library the package adds: the Linux settings of libvrprops.so.meta with a
# GUID of its own (stable: derived from its path in the package).
meta_like_plugin() {
    local name="$1"
    local guid
    guid="$(python3 -c 'import hashlib,sys; print(hashlib.md5(sys.argv[1].encode()).hexdigest())' \
        "com.vrprops.tracking/Plugins/Linux/x86_64/$name")"
    sed "s/^guid: .*/guid: $guid/" "$plug/libvrprops.so.meta" > "$plug/$name.meta"
}

# librealsense (feature `realsense`) and the non-system libraries it needs from its own folder.
needed() { readelf -d "$1" | sed -n 's/.*(NEEDED).*\[\(.*\)\]/\1/p'; }
resolve() { # the file the dynamic loader would take for $2, needed by $1
    ldd "$1" 2>/dev/null | awk -v n="$2" '$1 == n && $3 ~ /^\// { print $3 }'
}
for dep in $(needed "$lib"); do
    case "$dep" in
        librealsense2*) ;;
        *) continue ;;
    esac
    src="$(resolve "$lib" "$dep")"
    if [ -z "$src" ]; then
        echo "unity-package: $lib needs $dep, which is not found: set LD_LIBRARY_PATH or build without realsense" >&2
        exit 1
    fi
    cp -L "$src" "$plug/$dep"
    meta_like_plugin "$dep"
    for sub in $(needed "$src"); do
        if [ -f "$(dirname "$src")/$sub" ]; then
            cp -L "$(dirname "$src")/$sub" "$plug/$sub"
            meta_like_plugin "$sub"
        fi
    done
    patchelf --set-rpath '$ORIGIN' "$plug/$dep"
done
patchelf --set-rpath '$ORIGIN' "$plug/libvrprops.so"

# Plugins built on other machines, with the importer settings of their platform folder.
guid_of() { python3 -c 'import hashlib,sys; print(hashlib.md5(sys.argv[1].encode()).hexdigest())' "com.vrprops.tracking/$1"; }
if [ -n "$extra" ]; then
    if [ ! -d "$extra" ]; then
        echo "unity-package: --extra $extra is not a folder" >&2
        exit 1
    fi
    (cd "$extra" && find . -type f ! -name '*.meta' | sed 's|^\./||' | sort) | while IFS= read -r rel; do
        case "$rel" in
            Windows/x86_64/*) template=scripts/unity-meta/windows-x86_64.meta ;;
            macOS/*) template=scripts/unity-meta/macos.meta ;;
            *) echo "unity-package: $extra/$rel: put Windows plugins in Windows/x86_64/, macOS ones in macOS/" >&2; exit 1 ;;
        esac
        dst="$pkg/Plugins/$rel"
        mkdir -p "$(dirname "$dst")"
        cp "$extra/$rel" "$dst"
        sed "s/^guid: .*/guid: $(guid_of "Plugins/$rel")/" "$template" > "$dst.meta"
        # Folder .meta files for the new folders.
        d="$(dirname "Plugins/$rel")"
        while [ "$d" != "Plugins" ] && [ "$d" != "." ]; do
            if [ ! -f "$pkg/$d.meta" ]; then
                sed "s/^guid: .*/guid: $(guid_of "$d")/" scripts/unity-meta/folder.meta > "$pkg/$d.meta"
            fi
            d="$(dirname "$d")"
        done
    done
fi

mkdir -p "$(dirname "$out")"
tar -C "$stage" --owner=0 --group=0 --numeric-owner -czf "$out.part" package
mv "$out.part" "$out"
echo "unity-package: $out"
(cd "$stage" && find package -type f -printf '%s\t%p\n' | sort -k2)
