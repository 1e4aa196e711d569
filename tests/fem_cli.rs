//! The FEM as a user reaches it: `vrprops simulate MESH --scenario S.toml` on box meshes written
//! here, its `deformations.npy` read back and compared with textbook answers (Euler-Bernoulli's
//! cantilever, Hooke's uniaxial compression, Saint-Venant's torsion of a square bar) and with
//! scikit-fem solving the same problems (`tests/fem_skfem.py`; skipped with a message when
//! python3 or scikit-fem is missing).
//!
//! Material everywhere: E = 100 kPa, nu = 0.3 (a foam), small loads (about 1% strain or
//! deflection), so linear elasticity is the reference.

use std::path::{Path, PathBuf};
use std::process::Command;
use vrprops::math::Vec3;
use vrprops::mesh::{self, demo::grid_box, ImportOptions};

const E: f64 = 1.0e5;
const NU: f64 = 0.3;
/// Half-thickness of the boxes drawn around faces: "around the face", well under a cell.
const SKIN: f64 = 1e-4;

fn shear_modulus() -> f64 {
    E / (2.0 * (1.0 + NU))
}

/// A box mesh of `size` (centred on the origin, `cells` quads a side) as PLY in `dir`.
fn write_box(dir: &Path, size: [f64; 3], cells: [u32; 3]) -> PathBuf {
    let m = grid_box(
        Vec3::new(size[0] as f32, size[1] as f32, size[2] as f32),
        cells,
        [0; 6],
    );
    let path = dir.join("box.ply");
    mesh::save(&m, &path).unwrap();
    path
}

fn material() -> String {
    format!("[material]\nyoung = {E:e}\npoisson = {NU}\n")
}

/// A `[[fixed]]` (with `axes`) or `[[load]]` (with `force`) table.
fn table(kind: &str, min: [f64; 3], max: [f64; 3], extra: &str) -> String {
    format!("[[{kind}]]\nmin = {min:?}\nmax = {max:?}\n{extra}\n")
}

/// One run of the CLI: rest and deformed positions (CLI order) and simulate.json.
struct Run {
    rest: Vec<[f64; 3]>,
    deformed: Vec<[f64; 3]>,
    report: serde_json::Value,
    stderr: String,
}

impl Run {
    /// Mean displacement along `k` of the rest points where `select` holds.
    fn mean_displacement(&self, k: usize, select: impl Fn(&[f64; 3]) -> bool) -> f64 {
        let d: Vec<f64> = self
            .rest
            .iter()
            .zip(&self.deformed)
            .filter(|(p, _)| select(p))
            .map(|(p, q)| q[k] - p[k])
            .collect();
        assert!(!d.is_empty(), "no point selected");
        d.iter().sum::<f64>() / d.len() as f64
    }

    /// Rotation about x (radians) of the ring of points at `x`: the mean in-plane angle turned.
    fn twist_at(&self, x: f64) -> f64 {
        let ring: Vec<(&[f64; 3], &[f64; 3])> = self
            .rest
            .iter()
            .zip(&self.deformed)
            .filter(|(p, _)| (p[0] - x).abs() < 1e-6)
            .collect();
        assert!(ring.len() >= 4, "a ring of points at x = {x}");
        let n = ring.len() as f64;
        let c0 = ring
            .iter()
            .fold([0.0; 2], |c, (p, _)| [c[0] + p[1] / n, c[1] + p[2] / n]);
        let c1 = ring
            .iter()
            .fold([0.0; 2], |c, (_, q)| [c[0] + q[1] / n, c[1] + q[2] / n]);
        ring.iter()
            .map(|(p, q)| {
                let (a, b) = ([p[1] - c0[0], p[2] - c0[1]], [q[1] - c1[0], q[2] - c1[1]]);
                (a[0] * b[1] - a[1] * b[0]).atan2(a[0] * b[0] + a[1] * b[1])
            })
            .sum::<f64>()
            / n
    }
}

fn simulate(dir: &Path, mesh: &Path, scenario: &str, resolution: Option<usize>) -> Run {
    let sc = dir.join("s.toml");
    std::fs::write(&sc, scenario).unwrap();
    let out = dir.join("deformations.npy");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_vrprops"));
    cmd.arg("simulate")
        .arg(mesh)
        .arg("--scenario")
        .arg(&sc)
        .arg("-o")
        .arg(&out)
        .args(["--threads", "1"]);
    if let Some(r) = resolution {
        cmd.args(["--resolution", &r.to_string()]);
    }
    let o = cmd.output().unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(
        o.status.success(),
        "simulate failed at resolution {resolution:?}: {stderr}\nscenario:\n{scenario}"
    );
    let rest: Vec<[f64; 3]> = mesh::load(mesh, &ImportOptions::default())
        .unwrap()
        .mesh
        .positions
        .iter()
        .map(|p| [p.x as f64, p.y as f64, p.z as f64])
        .collect();
    let a = vrprops::npy::read(&out).unwrap();
    assert_eq!(a.shape, vec![1, rest.len(), 3]);
    let deformed: Vec<[f64; 3]> = a
        .data
        .chunks(3)
        .map(|c| [c[0] as f64, c[1] as f64, c[2] as f64])
        .collect();
    assert!(deformed.iter().flatten().all(|v| v.is_finite()));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("simulate.json")).unwrap()).unwrap();
    Run {
        rest,
        deformed,
        report,
        stderr,
    }
}

// ---------------------------------------------------------------------------------------------
// The three problems. Each returns (measured, analytic) and the run.

/// Cantilever along x, length 10 x its square section, clamped at x = -L/2 by a box around that
/// face, a tip force -F z spread over the face at x = +L/2, tip deflection = 1% of L.
const CANTILEVER: (f64, f64) = (0.1, 0.01);

fn cantilever_scenario() -> (String, f64) {
    let (l, b) = CANTILEVER;
    let i = b.powi(4) / 12.0;
    let f = 0.01 * l * 3.0 * E * i / l.powi(3);
    let x0 = -l / 2.0;
    let s = material()
        + &table("fixed", [x0 - SKIN, -b, -b], [x0 + SKIN, b, b], "")
        + &table(
            "load",
            [-x0 - SKIN, -b, -b],
            [-x0 + SKIN, b, b],
            &format!("force = [0.0, 0.0, {:e}]", -f),
        );
    (s, f * l.powi(3) / (3.0 * E * i))
}

fn cantilever(dir: &Path, resolution: Option<usize>) -> (f64, f64, Run) {
    let (l, b) = CANTILEVER;
    let mesh = write_box(dir, [l, b, b], [10, 1, 1]);
    let (s, exact) = cantilever_scenario();
    let run = simulate(dir, &mesh, &s, resolution);
    let d = -run.mean_displacement(2, |p| (p[0] - l / 2.0).abs() < 1e-6);
    (d, exact, run)
}

/// A block a x a x 2a (z up) on rollers: each minimum face held along its normal only, so it
/// may widen freely; a force -F z over the top face; 1% strain. Hooke: F L / (E A), and the
/// sides move out by nu times the strain.
const BLOCK: (f64, f64) = (0.02, 0.04);

fn compression(dir: &Path, resolution: Option<usize>) -> (f64, f64, f64, f64, Run) {
    let (a, h) = BLOCK;
    let mesh = write_box(dir, [a, a, h], [2, 2, 4]);
    let f = 0.01 * E * a * a;
    let big = 2.0 * h;
    let s = material()
        + &table(
            "fixed",
            [-a / 2.0 - SKIN, -big, -big],
            [-a / 2.0 + SKIN, big, big],
            "axes = [true, false, false]",
        )
        + &table(
            "fixed",
            [-big, -a / 2.0 - SKIN, -big],
            [big, -a / 2.0 + SKIN, big],
            "axes = [false, true, false]",
        )
        + &table(
            "fixed",
            [-big, -big, -h / 2.0 - SKIN],
            [big, big, -h / 2.0 + SKIN],
            "axes = [false, false, true]",
        )
        + &table(
            "load",
            [-big, -big, h / 2.0 - SKIN],
            [big, big, h / 2.0 + SKIN],
            &format!("force = [0.0, 0.0, {:e}]", -f),
        );
    let run = simulate(dir, &mesh, &s, resolution);
    let shortening = -run.mean_displacement(2, |p| (p[2] - h / 2.0).abs() < 1e-6);
    let widening = run.mean_displacement(0, |p| (p[0] - a / 2.0).abs() < 1e-6);
    let strain = f / (E * a * a);
    (shortening, strain * h, widening, NU * strain * a, run)
}

/// A square bar along x, length 10 a, clamped at x = -L/2; at x = +L/2 a couple: +P z over the
/// half face y > 0, -P z over y < 0 (torque T = P a / 2). Saint-Venant: the twist per length
/// away from both ends is T / (G J), J = 0.1406 a^4. Measured between x = -0.2 L and +0.2 L
/// (three side lengths from either end, where the end effects have decayed).
const BAR: (f64, f64) = (0.1, 0.01);

fn torsion_scenario() -> (String, f64) {
    let (l, a) = BAR;
    let j = 0.1406 * a.powi(4);
    let t = 0.01 * shear_modulus() * j / l; // 0.01 rad over the length
    let p = 2.0 * t / a;
    let x1 = l / 2.0;
    let s = material()
        + &table("fixed", [-x1 - SKIN, -a, -a], [-x1 + SKIN, a, a], "")
        + &table(
            "load",
            [x1 - SKIN, 1e-9, -a],
            [x1 + SKIN, a, a],
            &format!("force = [0.0, 0.0, {p:e}]"),
        )
        + &table(
            "load",
            [x1 - SKIN, -a, -a],
            [x1 + SKIN, -1e-9, a],
            &format!("force = [0.0, 0.0, {:e}]", -p),
        );
    (s, t / (shear_modulus() * j))
}

fn torsion(dir: &Path, resolution: Option<usize>) -> (f64, f64, Run) {
    let (l, a) = BAR;
    let mesh = write_box(dir, [l, a, a], [10, 1, 1]);
    let (s, exact) = torsion_scenario();
    let run = simulate(dir, &mesh, &s, resolution);
    let rate = (run.twist_at(0.2 * l) - run.twist_at(-0.2 * l)) / (0.4 * l);
    (rate, exact, run)
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

// ---------------------------------------------------------------------------------------------

#[test]
fn cantilever_matches_euler_bernoulli_at_the_default_resolution_and_converges() {
    let dir = tmp();
    let (d, exact, run) = cantilever(dir.path(), None);
    let default_res = run.report["grid"]["resolution"].as_u64().unwrap();
    let err = rel(d, exact);
    eprintln!(
        "cantilever, default resolution {default_res}: tip deflection {d:.5e} m, Euler-Bernoulli {exact:.5e} m, error {:.2}%",
        100.0 * err
    );
    assert!(
        default_res >= 40,
        "4 cells across a 10:1 beam: {default_res}"
    );
    assert!(
        run.report["warnings"].as_array().unwrap().is_empty(),
        "{}",
        run.report
    );
    assert!(
        err < 0.05,
        "within 5% of Euler-Bernoulli: {:.2}%",
        100.0 * err
    );
    // Refinement: the error against Euler-Bernoulli does not grow (the answer approaches the
    // 3D one from above, which the clamp's restrained contraction and the shear deflection put
    // within 0.5% of Euler-Bernoulli).
    let mut errors = vec![err];
    for r in [50, 60] {
        let (d, _, _) = cantilever(dir.path(), Some(r));
        let e = rel(d, exact);
        eprintln!(
            "cantilever, resolution {r}: tip deflection {d:.5e} m, error {:.2}%",
            100.0 * e
        );
        errors.push(e);
    }
    assert!(
        errors.windows(2).all(|w| w[1] <= w[0] + 1e-4),
        "the error does not grow with the resolution: {errors:?}"
    );
}

#[test]
fn cantilever_solves_at_every_resolution_without_breakdown() {
    let dir = tmp();
    let (_, exact) = cantilever_scenario();
    for r in [8, 16, 32, 64] {
        let (d, _, run) = cantilever(dir.path(), Some(r));
        eprintln!(
            "cantilever, resolution {r}: tip deflection {d:.5e} m ({:+.1}% of Euler-Bernoulli)",
            100.0 * (d / exact - 1.0)
        );
        // Coarse grids are inaccurate, but they solve and the answer is in the right range.
        assert!(d > 0.5 * exact && d < 2.0 * exact, "resolution {r}: {d:e}");
        let warned = !run.report["warnings"].as_array().unwrap().is_empty();
        assert_eq!(warned, r < 40, "a warning exactly below 4 cells across");
        assert_eq!(warned, run.stderr.contains("warning: resolution"));
    }
}

#[test]
fn compression_matches_hooke() {
    for r in [None, Some(8), Some(24)] {
        let dir = tmp();
        let (d, exact, w, exact_w, _) = compression(dir.path(), r);
        eprintln!(
            "compression, resolution {r:?}: shortening {d:.5e} m, Hooke {exact:.5e} m ({:.3}%), widening {w:.4e} m, nu strain a {exact_w:.4e} m ({:.3}%)",
            100.0 * rel(d, exact),
            100.0 * rel(w, exact_w)
        );
        // A uniform stress state: exact on any grid (the patch test), up to the solver's
        // tolerance and the sampled load.
        assert!(rel(d, exact) < 0.01, "{d} vs {exact}");
        assert!(rel(w, exact_w) < 0.02, "{w} vs {exact_w}");
    }
}

#[test]
fn compression_and_torsion_solve_at_every_resolution_without_breakdown() {
    let (_, exact_twist) = torsion_scenario();
    for r in [8, 16, 32, 64] {
        let dir = tmp();
        let (rate, _, _) = torsion(dir.path(), Some(r));
        eprintln!(
            "torsion, resolution {r}: {:+.2}% of Saint-Venant",
            100.0 * (rate / exact_twist - 1.0)
        );
        assert!(
            rate > 0.5 * exact_twist && rate < 2.0 * exact_twist,
            "torsion at resolution {r}: {rate:e}"
        );
        let (d, exact, _, _, _) = compression(dir.path(), Some(r));
        eprintln!(
            "compression, resolution {r}: {:+.3}% of Hooke",
            100.0 * (d / exact - 1.0)
        );
        // A uniform stress: within the solver's tolerance on every grid.
        assert!(rel(d, exact) < 0.05, "compression at resolution {r}: {d:e}");
    }
}

#[test]
fn torsion_matches_saint_venant() {
    let dir = tmp();
    let mut errors = Vec::new();
    let mut rates = Vec::new();
    let exact = torsion_scenario().1;
    for r in [None, Some(50), Some(60)] {
        let (rate, _, run) = torsion(dir.path(), r);
        rates.push(rate);
        let e = rel(rate, exact);
        eprintln!(
            "torsion, resolution {}: twist {rate:.5e} rad/m, Saint-Venant {exact:.5e} rad/m, error {:.2}%",
            run.report["grid"]["resolution"],
            100.0 * e
        );
        errors.push(e);
    }
    // Linear elements converge as h^2 in torsion, from the stiff side: 5% at the default
    // resolution (4 cells across), and Richardson's extrapolation of the two finer grids lands
    // on Saint-Venant's value.
    assert!(
        errors[0] < 0.05,
        "within 5% at the default resolution: {errors:?}"
    );
    assert!(
        errors.windows(2).all(|w| w[1] < w[0]),
        "falls with the resolution: {errors:?}"
    );
    let (r1, r2) = (50.0f64, 60.0f64);
    let richardson = (r2 * r2 * rates[2] - r1 * r1 * rates[1]) / (r2 * r2 - r1 * r1);
    eprintln!(
        "torsion: Richardson extrapolation of resolutions 50 and 60 {richardson:.5e} rad/m, error {:.2}%",
        100.0 * rel(richardson, exact)
    );
    assert!(rel(richardson, exact) < 0.015, "{richardson} vs {exact}");
}

// ---------------------------------------------------------------------------------------------
// Against scikit-fem.

/// The values tests/fem_skfem.py prints for `problems` (run side by side), or None (with a
/// message) when python3 or scikit-fem is missing.
fn skfem(problems: &[&str]) -> Option<Vec<f64>> {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fem_skfem.py");
    let mut children = Vec::new();
    for p in problems {
        match Command::new("python3")
            .arg(&script)
            .arg(p)
            .env("OPENBLAS_NUM_THREADS", "1")
            .env("OMP_NUM_THREADS", "1")
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
        {
            Ok(c) => children.push(c),
            Err(e) => {
                eprintln!("skipping the scikit-fem comparison: python3 not found ({e})");
                return None;
            }
        }
    }
    let mut values = Vec::new();
    for (p, c) in problems.iter().zip(children) {
        let o = c.wait_with_output().unwrap();
        if o.status.code() == Some(3) {
            eprintln!(
                "skipping the scikit-fem comparison: {} (pip install scikit-fem)",
                String::from_utf8_lossy(&o.stderr).trim()
            );
            return None;
        }
        assert!(
            o.status.success(),
            "fem_skfem.py {p}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        values.push(String::from_utf8_lossy(&o.stdout).trim().parse().unwrap());
    }
    Some(values)
}

#[test]
fn the_three_problems_agree_with_scikit_fem() {
    let Some(reference) = skfem(&["cantilever", "compression", "torsion"]) else {
        return;
    };
    let [tip, short, rate] = reference[..] else {
        unreachable!()
    };
    let dir = tmp();
    let (d, exact, _) = cantilever(dir.path(), None);
    eprintln!(
        "cantilever: vrprops {d:.5e} m, scikit-fem {tip:.5e} m ({:.2}%), Euler-Bernoulli {exact:.5e} m",
        100.0 * rel(d, tip)
    );
    assert!(rel(d, tip) < 0.03, "{d} vs scikit-fem {tip}");

    let (d, exact, ..) = compression(dir.path(), None);
    eprintln!(
        "compression: vrprops {d:.5e} m, scikit-fem {short:.5e} m ({:.2}%), Hooke {exact:.5e} m",
        100.0 * rel(d, short)
    );
    assert!(rel(d, short) < 0.01, "{d} vs scikit-fem {short}");

    let (r, exact, _) = torsion(dir.path(), None);
    eprintln!(
        "torsion: vrprops {r:.5e} rad/m, scikit-fem {rate:.5e} rad/m ({:.2}%), Saint-Venant {exact:.5e} rad/m",
        100.0 * rel(r, rate)
    );
    // scikit-fem's quadratic elements are within 0.2% of Saint-Venant; ours are 5% stiff at
    // the default resolution (see torsion_matches_saint_venant).
    assert!(rel(r, rate) < 0.06, "{r} vs scikit-fem {rate}");
}

/// Runs `vrprops simulate MESH --scenario` on `scenario`, which must fail; its stderr.
fn simulate_fails(dir: &Path, mesh: &Path, scenario: &str) -> String {
    std::fs::write(dir.join("s.toml"), scenario).unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_vrprops"))
        .arg("simulate")
        .arg(mesh)
        .arg("--scenario")
        .arg(dir.join("s.toml"))
        .arg("-o")
        .arg(dir.join("d.npy"))
        .output()
        .unwrap();
    assert!(
        !o.status.success(),
        "the scenario was accepted:\n{scenario}"
    );
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn a_box_that_takes_in_no_surface_is_an_error_naming_it() {
    let dir = tmp();
    let (l, b) = CANTILEVER;
    let mesh = write_box(dir.path(), [l, b, b], [10, 1, 1]);
    let s = material() + &table("fixed", [1.0, 1.0, 1.0], [2.0, 2.0, 2.0], "");
    let e = simulate_fails(dir.path(), &mesh, &s);
    assert!(
        e.contains("[[fixed]] number 1 (min [1.0, 1.0, 1.0], max [2.0, 2.0, 2.0])")
            && e.contains("bounding box"),
        "{e}"
    );
    // A box that catches the beam at one corner only: the body could turn about it.
    let s = material()
        + &table(
            "fixed",
            [-l / 2.0 - SKIN, -b / 2.0 - SKIN, -b / 2.0 - SKIN],
            [-l / 2.0 + SKIN, -b / 2.0 + SKIN, -b / 2.0 + SKIN],
            "",
        )
        + &table(
            "load",
            [l / 2.0 - SKIN, -b, -b],
            [l / 2.0 + SKIN, b, b],
            "force = [0.0, 0.0, -1e-4]",
        );
    let e = simulate_fails(dir.path(), &mesh, &s);
    assert!(
        e.contains("not held in place") && e.contains("[[fixed]]"),
        "{e}"
    );
}
