#!/usr/bin/env bash
# Writes the committed seed corpora of the fuzz targets (fuzz/corpus/TARGET/seed-*): small
# inputs that use every feature of each reader. The fuzzer's own finds (other names in the same
# folders) are not committed.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q --bin vrprops
bin=target/debug/vrprops
c=fuzz/corpus
for t in obj ply gltf mesh_resources npy prop_json intrinsics_json scenario_toml build_toml; do
    mkdir -p "$c/$t"
done
tmp=$(mktemp -d)
"$bin" demo-object box -o "$tmp/box.glb" 2>/dev/null
"$bin" demo-object box -o "$tmp/box.ply" 2>/dev/null
cp "$tmp/box.glb" "$c/gltf/seed-box.glb"
cp "$tmp/box.ply" "$c/ply/seed-box_le.ply"
printf 'ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\nend_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 1 2 3\n3 0 1 2 6 0 0 1 0 1 1\n3 0 2 3 6 0 0 1 1 0 1\n' > "$c/ply/seed-ascii.ply"
quad='mtllib a.mtl\nv 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 1 1 0 0 0 1\nv 0 1 0 1 1 1\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nusemtl m\nf 1/1/1 2/2/1 3/3/1 4/1/1\nf -4//1 -2//1 -1//1\n'
printf "$quad" > "$c/obj/seed-quad.obj"
head -c 4000 ../shared/meshes/spot/spot_triangulated.obj > "$c/obj/seed-spot_head.obj" || true
# mesh_resources: kind byte, u16 little-endian length of the main file, then the resource.
python3 - "$c/mesh_resources" "$quad" <<'PY'
import struct, sys, json, base64
out, quad = sys.argv[1], sys.argv[2].encode().decode('unicode_escape').encode()
mtl = b'newmtl m\nKd 0.8 0.2 0.1\nmap_Kd t.png\n'
open(f'{out}/seed-obj_mtl', 'wb').write(bytes([0]) + struct.pack('<H', len(quad)) + quad + mtl)
pos = struct.pack('<9f', 0, 0, 0, 1, 0, 0, 0, 1, 0)
g = json.dumps({"asset": {"version": "2.0"}, "buffers": [{"uri": "a.bin", "byteLength": 36}],
    "bufferViews": [{"buffer": 0, "byteLength": 36}],
    "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3",
                   "min": [0, 0, 0], "max": [1, 1, 0]}],
    "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "targets": [{"POSITION": 0}]}]}],
    "nodes": [{"mesh": 0}], "scenes": [{"nodes": [0]}], "scene": 0}).encode()
open(f'{out}/seed-gltf_bin', 'wb').write(bytes([2]) + struct.pack('<H', len(g)) + g + pos)
PY
python3 - "$c/npy" <<'PY'
import struct, sys
out = sys.argv[1]
def npy(descr, shape, data):
    h = "{'descr': '%s', 'fortran_order': False, 'shape': (%s), }" % (descr, ', '.join(map(str, shape)) + (',' if len(shape) == 1 else ''))
    h = h + ' ' * (63 - (len(h) + 10) % 64) + '\n'
    return b'\x93NUMPY\x01\x00' + struct.pack('<H', len(h)) + h.encode() + data
open(f'{out}/seed-f4', 'wb').write(npy('<f4', [2, 3], struct.pack('<6f', *range(6))))
open(f'{out}/seed-u1', 'wb').write(npy('|u1', [4], bytes([1, 2, 3, 4])))
PY
cp tests/data/sponge.vrprop/prop.json "$c/prop_json/seed-sponge.json"
"$bin" record tests/data/sponge.vrprop --frames 1 -o "$tmp/rec" 2>/dev/null
cp "$tmp/rec/intrinsics.json" "$c/intrinsics_json/seed-d435.json"
printf '[material]\nyoung = 1e5\npoisson = 0.3\n[[fixed]]\nmin = [-0.061, -0.05, -0.03]\nmax = [-0.052, 0.05, 0.03]\n[[load]]\nmin = [0.05, -0.05, 0.019]\nmax = [0.061, 0.05, 0.03]\nforce = [0.0, 0.0, -3.0]\n' > "$c/scenario_toml/seed-push.toml"
"$bin" build --print-config > "$c/build_toml/seed-defaults.toml"
rm -rf "$tmp"
