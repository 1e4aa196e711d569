"""The PCA benchmark's Python side (scripts/bench-pca.sh): the input, scikit-learn's fit, and the
comparison of the two models.

  make DIR [K] [SUBDIV]   DIR/sphere.obj (an icosphere, 10*4^SUBDIV+2 vertices; 10,242 at 5) and
                          DIR/aligned.npy, K float32 samples [K, V, 3] of smooth deformations
                          with a decaying spectrum plus noise (seed 0)
  sklearn DIR N           fits PCA(N, svd_solver="randomized") on DIR/aligned.npy; prints the fit
                          time, the peak memory and saves DIR/sklearn_components.npy [N, 3V]
  compare DIR             principal angles between DIR/model.glb's components (pcI+ targets,
                          normalised) and scikit-learn's
"""

import json
import resource
import struct
import sys
import time

import numpy as np


def icosphere(subdiv, radius=0.05):
    t = (1.0 + 5 ** 0.5) / 2.0
    v = [(-1, t, 0), (1, t, 0), (-1, -t, 0), (1, -t, 0), (0, -1, t), (0, 1, t),
         (0, -1, -t), (0, 1, -t), (t, 0, -1), (t, 0, 1), (-t, 0, -1), (-t, 0, 1)]
    f = [(0, 11, 5), (0, 5, 1), (0, 1, 7), (0, 7, 10), (0, 10, 11), (1, 5, 9), (5, 11, 4),
         (11, 10, 2), (10, 7, 6), (7, 1, 8), (3, 9, 4), (3, 4, 2), (3, 2, 6), (3, 6, 8),
         (3, 8, 9), (4, 9, 5), (2, 4, 11), (6, 2, 10), (8, 6, 7), (9, 8, 1)]
    verts = [np.array(p, dtype=np.float64) / np.linalg.norm(p) for p in v]
    for _ in range(subdiv):
        mid = {}
        nf = []

        def m(a, b):
            key = (min(a, b), max(a, b))
            if key not in mid:
                p = verts[a] + verts[b]
                verts.append(p / np.linalg.norm(p))
                mid[key] = len(verts) - 1
            return mid[key]

        for a, b, c in f:
            ab, bc, ca = m(a, b), m(b, c), m(c, a)
            nf += [(a, ab, ca), (b, bc, ab), (c, ca, bc), (ab, bc, ca)]
        f = nf
    return np.array(verts) * radius, np.array(f)


def make(out, k, subdiv):
    v, f = icosphere(subdiv)
    with open(f"{out}/sphere.obj", "w") as o:
        o.writelines(f"v {x:.7f} {y:.7f} {z:.7f}\n" for x, y, z in v)
        o.writelines(f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in f)
    rng = np.random.default_rng(0)
    n = len(v)
    # Smooth modes: low-order polynomials of the rest position along random directions,
    # orthonormalised, with s.d. falling by 0.866 a mode (variance by 0.75: 8 keep 90%).
    modes = 24
    u = v / 0.05
    feats = [u[:, 0], u[:, 1], u[:, 2], u[:, 0] * u[:, 1], u[:, 1] * u[:, 2], u[:, 0] * u[:, 2],
             u[:, 0] ** 2, u[:, 1] ** 2, u[:, 2] ** 2, u[:, 0] ** 3, u[:, 1] ** 3, u[:, 2] ** 3]
    basis = np.stack([np.outer(feats[j % len(feats)], rng.normal(size=3)).ravel()
                      + 0.3 * np.outer(feats[(j * 5 + 1) % len(feats)], rng.normal(size=3)).ravel()
                      for j in range(modes)], axis=1)
    basis, _ = np.linalg.qr(basis)
    sd = 0.004 * np.sqrt(3 * n) * 0.866 ** np.arange(modes)
    header = "{'descr': '<f4', 'fortran_order': False, 'shape': (%d, %d, 3), }" % (k, n)
    header += " " * ((64 - (len(header) + 11) % 64) % 64) + "\n"
    with open(f"{out}/aligned.npy", "wb") as o:
        o.write(b"\x93NUMPY\x01\x00" + struct.pack("<H", len(header)) + header.encode())
        rest = v.ravel()
        for start in range(0, k, 500):
            m = min(500, k - start)
            c = rng.normal(size=(m, modes)) * sd
            x = rest + c @ basis.T + rng.normal(scale=2e-5, size=(m, 3 * n))
            o.write(x.astype("<f4").tobytes())
    print(f"made {k} samples of {n} vertices ({3 * n} coordinates, "
          f"{k * 3 * n * 4 / 1e6:.0f} MB of float32)")


def sklearn_fit(out, components):
    import sklearn
    from sklearn.decomposition import PCA

    a = np.load(f"{out}/aligned.npy")
    x = a.reshape(a.shape[0], -1)
    del a
    t0 = time.perf_counter()
    pca = PCA(n_components=components, svd_solver="randomized", random_state=0).fit(x)
    dt = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    np.save(f"{out}/sklearn_components.npy", pca.components_.astype(np.float64))
    print(json.dumps({"sklearn": sklearn.__version__, "fit_s": dt, "peak_bytes": peak,
                      "explained": float(pca.explained_variance_ratio_.sum())}))


def read_glb(path):
    """The first primitive of a vrprops model.glb: `(attribute, targets, names)`, where
    `attribute(accessor)` is that accessor's [count, width] float64 values in the mesh's position
    order (the GLB's vertices map to positions by its `_VRP_POSITION_INDEX` attribute)."""
    data = open(path, "rb").read()
    jlen = struct.unpack_from("<I", data, 12)[0]
    doc = json.loads(data[20:20 + jlen])
    binary = data[20 + jlen + 8:]
    prim = doc["meshes"][0]["primitives"][0]
    names = doc["meshes"][0].get("extras", {}).get("targetNames", [])
    kinds = {5126: "<f4", 5125: "<u4", 5123: "<u2", 5121: "u1"}
    widths = {"SCALAR": 1, "VEC3": 3}

    def raw(i):
        acc = doc["accessors"][i]
        view = doc["bufferViews"][acc["bufferView"]]
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        width = widths[acc["type"]]
        d = np.frombuffer(binary, dtype=kinds[acc["componentType"]], count=width * acc["count"],
                          offset=start)
        return d.reshape(-1, width).astype(np.float64)

    index = prim["attributes"].get("_VRP_POSITION_INDEX")
    order = np.rint(raw(index)[:, 0]).astype(np.int64) if index is not None else None

    def attribute(i):
        d = raw(i)
        if order is None:
            return d
        by_position = np.zeros((order.max() + 1, d.shape[1]))
        by_position[order] = d
        return by_position

    return attribute, prim, names


def glb_components(path):
    """The unit `pcI+` directions of a vrprops model.glb, [N, 3V], position order."""
    attribute, prim, names = read_glb(path)
    out = []
    for name, target in zip(names, prim.get("targets", [])):
        if name.endswith("+"):
            d = attribute(target["POSITION"]).ravel()
            out.append(d / np.linalg.norm(d))
    return np.array(out)


def glb_mean(path):
    """The mean shape (the base positions) of a vrprops model.glb, [3V], position order."""
    attribute, prim, _ = read_glb(path)
    return attribute(prim["attributes"]["POSITION"]).ravel()


def compare(out):
    ours = glb_components(f"{out}/model.glb")
    theirs = np.load(f"{out}/sklearn_components.npy")
    k = min(len(ours), len(theirs))
    a, b = ours[:k].T, theirs[:k].T
    if a.shape != b.shape:
        sys.exit(f"the models differ in size: {a.shape} and {b.shape}")
    # Sines from residuals, accurate where the arccos of a cosine near 1 is not.
    largest = float(np.arcsin(min(1.0, np.linalg.norm(b - a @ (a.T @ b), 2))))
    per = [float(np.arcsin(min(1.0, np.linalg.norm(b[:, i] - a[:, i] * (a[:, i] @ b[:, i])))))
           for i in range(k)]
    print(json.dumps({"components": k, "largest_principal_angle_rad": largest,
                      "per_component_angle_rad": per}))


if __name__ == "__main__":
    cmd = sys.argv[1]
    if cmd == "make":
        make(sys.argv[2], int(sys.argv[3]) if len(sys.argv) > 3 else 6300,
             int(sys.argv[4]) if len(sys.argv) > 4 else 5)
    elif cmd == "sklearn":
        sklearn_fit(sys.argv[2], int(sys.argv[3]))
    elif cmd == "compare":
        compare(sys.argv[2])
    else:
        sys.exit(__doc__)
