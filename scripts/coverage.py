"""How well a PCA blendshape model spans given deformations (issue 20's hand-sized check).

  python3 scripts/coverage.py MODEL.glb BLENDSHAPES.json SET.npy [SET.npy ...]

For each sample of each aligned set ([K, V, 3], metres, the model's position order): its
coefficients in s.d. (the weights reach 2 s.d. at most), the RMS vertex displacement from the
mean, and the RMS residual of the best reconstruction without and with the 2 s.d. clamp.
"""

import json
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from bench_pca import glb_components, glb_mean  # noqa: E402


def main():
    model, report = sys.argv[1], json.load(open(sys.argv[2]))
    comps = glb_components(model)
    mean = glb_mean(model)
    sigma = np.array(report["sigma_m"])
    v = mean.size // 3
    for path in sys.argv[3:]:
        x = np.load(path).reshape(-1, 3 * v).astype(np.float64)
        for i, row in enumerate(x):
            c = row - mean
            a = comps @ c / sigma
            clamped = np.clip(a, -2.0, 2.0)
            rms = lambda r: float(np.sqrt((r ** 2).sum() / v)) * 1000.0
            print(json.dumps({
                "set": path, "sample": i,
                "rms_from_mean_mm": rms(c),
                "residual_rms_mm": rms(c - comps.T @ (a * sigma)),
                "residual_rms_clamped_mm": rms(c - comps.T @ (clamped * sigma)),
                "max_abs_coefficient_sd": float(np.abs(a).max()),
                "coefficients_sd": [round(float(t), 2) for t in a]}))


if __name__ == "__main__":
    main()
