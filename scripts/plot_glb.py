#!/usr/bin/env python3
"""Plot GLB meshes written by vrprops side by side (shaded by COLOR_0 where present).

Usage: python3 scripts/plot_glb.py OUT.png A.glb [B.glb ...]   (needs numpy and matplotlib)
Used to look at FEM samples: `vrprops simulate ... --preview DIR` writes them.
"""
import json
import struct
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402


def load_glb(path):
    b = open(path, "rb").read()
    jl = struct.unpack("<I", b[12:16])[0]
    j = json.loads(b[20:20 + jl])
    binary = b[20 + jl + 8:]

    def accessor(i, dtype, n):
        a = j["accessors"][i]
        v = j["bufferViews"][a["bufferView"]]
        off = v.get("byteOffset", 0) + a.get("byteOffset", 0)
        data = np.frombuffer(binary, dtype=dtype, count=a["count"] * n, offset=off)
        return data.reshape(a["count"], n) if n > 1 else data

    prim = j["meshes"][0]["primitives"][0]
    pos = accessor(prim["attributes"]["POSITION"], "<f4", 3)
    tris = accessor(prim["indices"], "<u4", 1).reshape(-1, 3)
    col = accessor(prim["attributes"]["COLOR_0"], "<f4", 3) if "COLOR_0" in prim["attributes"] else None
    return pos, tris, col


def main():
    out, files = sys.argv[1], sys.argv[2:]
    fig = plt.figure(figsize=(4 * len(files), 4))
    for k, f in enumerate(files):
        pos, tris, col = load_glb(f)
        ax = fig.add_subplot(1, len(files), k + 1, projection="3d")
        faces = (col[tris].mean(axis=1)) ** (1 / 2.2) if col is not None else "tab:blue"
        ax.add_collection3d(Poly3DCollection(pos[tris], facecolors=faces, edgecolor="k", linewidths=0.1))
        lo, hi = pos.min(0), pos.max(0)
        c, r = (lo + hi) / 2, (hi - lo).max() / 2
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(c[2] - r, c[2] + r)
        ax.set_title(f.split("/")[-1])
        ax.view_init(25, -60)
    plt.tight_layout()
    plt.savefig(out, dpi=80)


if __name__ == "__main__":
    main()
