#!/usr/bin/env python3
"""How much of each shape coefficient a linear read-out of the network inputs can recover.

Usage: python3 scripts/shape_probe.py DATASET [DATASET ...]

Each DATASET is a directory written by `vrprops dataset` (images.npy [K, S, S, 3] uint8,
labels.npy [K, L] float32, meta.json with `parameter_names`). The crops are averaged down to
24 x 24 x 3, a ridge regression (lambda 10, on the first 5/6 of the samples) predicts the shape
coefficients a1..aC, and the last 1/6 gives the test MSE divided by the coefficient's variance
(1.0: nothing recovered, 0.0: all). Also printed: the largest |correlation| of each coefficient
with view-independent statistics of the crop (fill ratio, fraction of each paint colour).

A coefficient that the linear probe recovers (well below 1.0) is one a CNN starts learning at
once; when every coefficient stays at 1.0 or above, there is no view-independent signal and the
network has to form view-specific features first (docs/results.md). Needs numpy only.
"""

import json
import sys

import numpy as np


def probe(path):
    images = np.load(f"{path}/images.npy", mmap_mode="r")
    labels = np.load(f"{path}/labels.npy")
    names = json.load(open(f"{path}/meta.json"))["parameter_names"]
    coef = [i for i, n in enumerate(names) if n[:1] == "a" and n[1:].isdigit()]
    if not coef:
        print(f"{path}: no shape coefficients (a rigid prop)")
        return
    a = labels[:, coef]
    n, s = images.shape[0], images.shape[1]
    if n < 60 or s % 24 != 0:
        sys.exit(f"{path}: need at least 60 samples and an input size divisible by 24")
    img = np.asarray(images, dtype=np.float32)
    flat = img.reshape(n, -1, 3)
    painted = flat.sum(-1) > 0
    stats = [painted.mean(1)]
    for c in np.unique(flat[painted.any(1)][:, ::37].reshape(-1, 3), axis=0):
        if c.sum() > 0:
            stats.append((np.abs(flat - c).sum(-1) == 0).mean(1))
    stats = np.stack(stats, 1)
    with np.errstate(invalid="ignore"):
        corr = np.nan_to_num(
            np.array([[np.corrcoef(f, a[:, k])[0, 1] for k in range(a.shape[1])] for f in stats.T])
        )
    k = s // 24
    x = img.reshape(n, 24, k, 24, k, 3).mean((2, 4)).reshape(n, -1) / 255.0
    x = np.concatenate([x, np.ones((n, 1), np.float32)], 1)
    split = n * 5 // 6
    xt, at = x[:split], a[:split]
    w = np.linalg.solve(xt.T @ xt + 10.0 * np.eye(x.shape[1]), xt.T @ at)
    err = ((x[split:] @ w - a[split:]) ** 2).mean(0) / a[split:].var(0)
    print(f"{path}: {n} samples, {len(coef)} coefficients")
    print("  linear probe test MSE / variance:", " ".join(f"{v:.2f}" for v in err))
    print("  max |corr| with fill and colour fractions:", " ".join(f"{v:.2f}" for v in np.abs(corr).max(0)))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for d in sys.argv[1:]:
        probe(d)
