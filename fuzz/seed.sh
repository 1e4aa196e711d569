#!/usr/bin/env bash
# Writes seed corpora for the fuzz targets from the demo objects (small, every feature used).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build -q --bin vrprops
bin=target/debug/vrprops
mkdir -p fuzz/corpus/obj fuzz/corpus/ply fuzz/corpus/gltf
tmp=$(mktemp -d)
"$bin" demo-object box -o "$tmp/box.glb" 2>/dev/null
"$bin" demo-object box -o "$tmp/box.ply" 2>/dev/null
cp "$tmp/box.glb" fuzz/corpus/gltf/box.glb
cp "$tmp/box.ply" fuzz/corpus/ply/box_le.ply
printf 'ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 2\nproperty list uchar int vertex_indices\nproperty list uchar float texcoord\nend_header\n0 0 0 255 0 0\n1 0 0 0 255 0\n1 1 0 0 0 255\n0 1 0 1 2 3\n3 0 1 2 6 0 0 1 0 1 1\n3 0 2 3 6 0 0 1 1 0 1\n' > fuzz/corpus/ply/ascii.ply
printf 'mtllib a.mtl\nv 0 0 0 1 0 0\nv 1 0 0 0 1 0\nv 1 1 0 0 0 1\nv 0 1 0 1 1 1\nvt 0 0\nvt 1 0\nvt 1 1\nvn 0 0 1\nusemtl m\nf 1/1/1 2/2/1 3/3/1 4/1/1\nf -4//1 -2//1 -1//1\n' > fuzz/corpus/obj/quad.obj
head -c 4000 ../shared/meshes/spot/spot_triangulated.obj > fuzz/corpus/obj/spot_head.obj || true
rm -rf "$tmp"
