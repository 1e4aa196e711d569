#!/usr/bin/env bash
# Presents the librealsense2 C library that ships inside the PyPI wheel pyrealsense2
# as librealsense2.so + realsense2.pc under PREFIX, for realsense-sys (pkg-config).
#
#   PREFIX=/tmp/rs/prefix bash setup-realsense.sh
#   export PKG_CONFIG_PATH=$PREFIX/lib/pkgconfig      # build time
#   export LD_LIBRARY_PATH=$PREFIX/lib                # run time (or link with an rpath)
#
# Needs: python3 + pip, cc, binutils (nm, readelf), and the apt packages libusb-1.0-0, patchelf
# (libudev1, libstdc++6 are in Debian's base). No libpython is needed: the CPython symbols
# that the wheel's extension module leaves undefined are satisfied by a stub library
# compiled here (no-op functions / zeroed data), which is never called when the library is
# used from C or Rust.
set -euo pipefail

PREFIX=${PREFIX:-$(cd "$(dirname "$0")/.." && pwd)/.tools/realsense}
RS_WHEEL_VERSION=${RS_WHEEL_VERSION:-2.59.1.11053}   # PyPI spells 2.59.1 with a build number
if [ -z "${WORK:-}" ]; then WORK=$(mktemp -d); trap 'rm -rf "$WORK"' EXIT; fi
LIB=$PREFIX/lib

if ! ldconfig -p | grep 'libusb-1.0.so.0 ' >/dev/null || ! command -v patchelf >/dev/null; then
    if [ "$(id -u)" = 0 ]; then
        apt-get update -qq && apt-get install -y -qq libusb-1.0-0 patchelf
    else
        echo "setup-realsense: needs apt packages libusb-1.0-0 patchelf" >&2; exit 1
    fi
fi

mkdir -p "$WORK/wheel" "$WORK/x" "$LIB/pkgconfig"
pip download "pyrealsense2==$RS_WHEEL_VERSION" --no-deps --only-binary=:all: \
    --python-version 3.11 --platform manylinux2014_x86_64 -d "$WORK/wheel" -q
python3 -m zipfile -e "$WORK"/wheel/pyrealsense2-*.whl "$WORK/x"
SO=$WORK/x/pyrealsense2/pyrealsense2.cpython-311-x86_64-linux-gnu.so

# Stub for the CPython C-API symbols the pybind11 module references.
STUB_C=$WORK/rs2pystub.c
{
    echo '/* generated: no-op stand-ins for the CPython symbols left undefined by pyrealsense2 */'
    nm -D --undefined-only "$SO" | awk '{print $NF}' | grep -E '^_?Py' | sed 's/@.*//' | sort -u |
    while read -r s; do
        case $s in
            PyExc_*|*_Type|_Py_*Struct|_Py_*Flag|_PyRuntime|_Py_ctype_*)
                echo "char $s[256] __attribute__((aligned(16)));" ;;
            *)  echo "long $s(void) { return 0; }" ;;
        esac
    done
} > "$STUB_C"
cc -shared -fPIC -O1 -Wl,-soname,librs2pystub.so -o "$LIB/librs2pystub.so" "$STUB_C"

# The library: renamed (SONAME librealsense2.so.2.59 instead of the wheel's
# pyrealsense2.cpython-311-x86_64-linux-gnu.so.2.59), made to need the stub itself (so any
# linker -- rustc's lld drops an as-needed stub that only the library uses -- and any program
# gets it), and to find the stub beside itself ($ORIGIN).
install -m 0755 "$SO" "$LIB/librealsense2.so.2.59"
# One patchelf operation per call: Debian's patchelf 0.14.3 corrupts the string table
# (SONAME and RUNPATH both became "librs2pystub.so") when they are combined.
patchelf --set-soname librealsense2.so.2.59 "$LIB/librealsense2.so.2.59"
patchelf --add-needed librs2pystub.so "$LIB/librealsense2.so.2.59"
patchelf --set-rpath '$ORIGIN' "$LIB/librealsense2.so.2.59"
DYN=$(readelf -d "$LIB/librealsense2.so.2.59")
grep 'Library soname: \[librealsense2.so.2.59\]' <<<"$DYN" >/dev/null
grep 'Shared library: \[librs2pystub.so\]' <<<"$DYN" >/dev/null
grep 'runpath: \[\$ORIGIN\]' <<<"$DYN" >/dev/null
ln -sf librealsense2.so.2.59 "$LIB/librealsense2.so"

VERSION=${RS_WHEEL_VERSION%.*}    # 2.59.1
cat > "$LIB/pkgconfig/realsense2.pc" <<EOF
prefix=$PREFIX
libdir=\${prefix}/lib
includedir=\${prefix}/include

Name: realsense2
Description: Intel(R) RealSense(tm) Cross Platform API (from the pyrealsense2 wheel)
Version: $VERSION
Libs: -L\${libdir} -lrealsense2
Cflags: -I\${includedir}
EOF
mkdir -p "$PREFIX/include"
echo "setup-realsense: $LIB/librealsense2.so.2.59 ($VERSION) + librs2pystub.so; PKG_CONFIG_PATH=$LIB/pkgconfig LD_LIBRARY_PATH=$LIB"
