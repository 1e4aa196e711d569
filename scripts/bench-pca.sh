#!/usr/bin/env bash
# PCA side by side with scikit-learn on the same matrix (issue 20): 6,300 samples of a
# 10,242-vertex mesh (an icosphere; 6,300 x 30,726 float32, 774 MB) made by
# scripts/bench_pca.py, then `vrprops blendshapes` (the whole command: read, fit, write the
# GLB) and scikit-learn's PCA(svd_solver="randomized") fit (the fit alone, the load left out)
# with as many components as vrprops kept. Prints both times, both peak memories (GNU time's
# maximum resident set size of each process), their ratios, and the principal angles between
# the two models' subspaces. scikit-learn comes from PyPI into .tools/sklearn-venv.
# Usage: bash scripts/bench-pca.sh [OUT_DIR] [SAMPLES] [SUBDIVISIONS]
set -euo pipefail
cd "$(dirname "$0")/.."
export PATH="$HOME/.cargo/bin:$PATH"
out="${1:-target/bench-pca}"
k="${2:-6300}"
subdiv="${3:-5}"
mkdir -p "$out"
cargo build --release --locked --bin vrprops
bin=$(pwd)/target/release/vrprops
venv=.tools/sklearn-venv
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import sklearn" 2>/dev/null; then
    python3 -m venv "$venv"
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check numpy scikit-learn
fi
py="$venv/bin/python"
[ -f "$out/aligned.npy" ] && [ -f "$out/sphere.obj" ] || "$py" scripts/bench_pca.py make "$out" "$k" "$subdiv"
/usr/bin/time -f "%e %M" -o "$out/vrprops.time" \
    "$bin" blendshapes "$out/aligned.npy" --mesh "$out/sphere.obj" --held-out 0 -o "$out/model.glb"
n=$("$py" -c "import json,sys; print(json.load(open(sys.argv[1]))['components'])" "$out/blendshapes.json")
/usr/bin/time -f "%e %M" -o "$out/sklearn.time" "$py" scripts/bench_pca.py sklearn "$out" "$n" > "$out/sklearn.json"
"$py" scripts/bench_pca.py compare "$out" > "$out/compare.json"
"$py" - "$out" <<'PY'
import json, os, sys
out = sys.argv[1]
ours_s, ours_kb = map(float, open(f"{out}/vrprops.time").read().split()[-2:])
theirs = json.load(open(f"{out}/sklearn.json"))
_, theirs_kb = map(float, open(f"{out}/sklearn.time").read().split()[-2:])
cmp = json.load(open(f"{out}/compare.json"))
bs = json.load(open(f"{out}/blendshapes.json"))
size = os.path.getsize(f"{out}/aligned.npy")
print(f"matrix: {bs['samples']['train']} x {len(open(f'{out}/sphere.obj').read().split(chr(10) + 'f')[0].splitlines()) * 3} float32, {size / 1e6:.0f} MB; "
      f"{bs['components']} components keep {100 * bs['variance_kept']:.1f}% of the variance")
print(f"vrprops blendshapes (read + fit + write): {ours_s:.2f} s, peak {ours_kb / 1024:.0f} MiB "
      f"({ours_kb * 1024 / size:.2f}x the matrix)")
print(f"scikit-learn {theirs['sklearn']} PCA randomized fit: {theirs['fit_s']:.2f} s, "
      f"peak {theirs_kb / 1024:.0f} MiB ({theirs_kb * 1024 / size:.2f}x the matrix)")
print(f"time ratio vrprops / scikit-learn: {ours_s / theirs['fit_s']:.2f}")
print(f"peak memory ratio vrprops / scikit-learn: {ours_kb / theirs_kb:.2f}")
print(f"subspace agreement: largest principal angle {cmp['largest_principal_angle_rad']:.2e} rad "
      f"over {cmp['components']} components; per component "
      + ", ".join(f"{a:.1e}" for a in cmp['per_component_angle_rad']))
PY
