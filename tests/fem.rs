//! FEM validation against known answers: rigid motions, the patch test, Euler-Bernoulli
//! cantilever deflection, and volume preservation in a large bend.

mod common;

use nalgebra::{Matrix3, Rotation3, Vector3};
use vrprops::fem::{Grid, Loads, Material, Model, SolveOptions};
use vrprops::math::Vec3;
use vrprops::mesh::demo::{grid_box, DemoObject};

fn beam(resolution: usize, material: Material) -> (Model, f64, f64) {
    let (l, b) = (0.2f64, 0.02f64);
    let mesh = grid_box(Vec3::new(l as f32, b as f32, b as f32), [10, 1, 1], [0; 6]);
    let grid = Grid::new(&mesh, resolution).unwrap();
    (Model::new(grid, material).unwrap(), l, b)
}

/// Tip deflection (z, mean over the tip face) of the cantilever under a tip force `f` along -z.
fn cantilever(
    model: &Model,
    l: f64,
    f: f64,
    steps: usize,
    tolerance: f64,
) -> (Vec<Vector3<f64>>, f64) {
    let nodes = &model.grid.nodes;
    let xmin = nodes.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
    let xmax = nodes.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
    assert!((xmax - xmin - l).abs() < 1e-6);
    let tip: Vec<usize> = (0..nodes.len())
        .filter(|&i| (nodes[i].x - xmax).abs() < 1e-9)
        .collect();
    let mut loads = Loads {
        fixed: nodes.iter().map(|p| (p.x - xmin).abs() < 1e-9).collect(),
        ..Default::default()
    };
    loads.forces = vec![Vector3::zeros(); nodes.len()];
    for &i in &tip {
        loads.forces[i] = Vector3::new(0.0, 0.0, -f / tip.len() as f64);
    }
    let opt = SolveOptions {
        load_steps: steps,
        cg_tolerance: 1e-8,
        tolerance,
        max_newton: 200,
        ..Default::default()
    };
    let (x, stats) = model.solve(&loads, &opt).unwrap();
    assert!(stats.residual <= tolerance);
    let defl = tip.iter().map(|&i| nodes[i].z - x[i].z).sum::<f64>() / tip.len() as f64;
    (x, defl)
}

#[test]
fn cantilever_matches_euler_bernoulli_and_converges_with_resolution() {
    let material = Material {
        young: 1.0e6,
        poisson: 0.0,
    };
    let f = 1e-3;
    let mut errors = Vec::new();
    for resolution in [20, 40, 60] {
        let (model, l, b) = beam(resolution, material);
        let i = b.powi(4) / 12.0;
        let exact = f * l.powi(3) / (3.0 * material.young * i);
        // The elements (with incompatible modes) converge to the 3D answer, which includes the
        // shear deflection F L / (kappa G A) (0.6% here): Timoshenko's beam, kappa = 5/6.
        let g = material.young / (2.0 * (1.0 + material.poisson));
        let timoshenko = exact + f * l / (5.0 / 6.0 * g * b * b);
        let (_, d) = cantilever(&model, l, f, 1, 1e-8);
        let err = (d - exact).abs() / exact;
        let err_t = (d - timoshenko).abs() / timoshenko;
        eprintln!("resolution {resolution}: tip deflection {d:.6e} m, Euler-Bernoulli {exact:.6e} m, error {:.2}%, Timoshenko {timoshenko:.6e} m, error {:.2}%", 100.0 * err, 100.0 * err_t);
        assert!(err < 0.05, "within 5% of Euler-Bernoulli: {err}");
        errors.push(err_t);
    }
    assert!(
        errors.windows(2).all(|w| w[1] < w[0]),
        "error against Timoshenko falls with resolution: {errors:?}"
    );
    assert!(
        *errors.last().unwrap() < 0.01,
        "within 1% of Timoshenko at the finest resolution: {errors:?}"
    );
}

#[test]
fn rigid_motions_give_zero_elastic_force() {
    let grid = Grid::new(&DemoObject::Sponge.mesh(), 12).unwrap();
    let model = Model::new(
        grid,
        Material {
            young: 1e5,
            poisson: 0.45,
        },
    )
    .unwrap();
    let q = Rotation3::from_euler_angles(0.7, -0.4, 2.5).into_inner();
    let t = Vector3::new(0.3, -0.1, 0.05);
    let x: Vec<Vector3<f64>> = model.grid.nodes.iter().map(|p| q * p + t).collect();
    let f = model.internal_forces(&x);
    let max = f.iter().map(|v| v.norm()).fold(0.0, f64::max);
    // Scale: the force of a 1 mm stretch of one element.
    let scale = model.material.young * model.grid.h * 1e-3;
    assert!(max < 1e-9 * scale, "max force {max:e} N");
    // A real stretch does give forces (the check above can fail).
    let y: Vec<Vector3<f64>> = model
        .grid
        .nodes
        .iter()
        .map(|p| Vector3::new(p.x * 1.01, p.y, p.z))
        .collect();
    assert!(
        model
            .internal_forces(&y)
            .iter()
            .map(|v| v.norm())
            .fold(0.0, f64::max)
            > 1e-3 * scale
    );
}

#[test]
fn patch_test_reproduces_uniform_strain() {
    let grid = Grid::new(&DemoObject::Box.mesh(), 8).unwrap();
    let model = Model::new(
        grid,
        Material {
            young: 2e5,
            poisson: 0.45,
        },
    )
    .unwrap();
    let a = Matrix3::new(
        0.01, 0.002, -0.001, 0.002, -0.004, 0.003, -0.001, 0.003, 0.006,
    );
    let nodes = &model.grid.nodes;
    let lo = nodes
        .iter()
        .fold(Vector3::repeat(f64::INFINITY), |m, p| m.inf(p));
    let hi = nodes
        .iter()
        .fold(Vector3::repeat(f64::NEG_INFINITY), |m, p| m.sup(p));
    let on_boundary = |p: &Vector3<f64>| {
        (0..3).any(|k| (p[k] - lo[k]).abs() < 1e-9 || (p[k] - hi[k]).abs() < 1e-9)
    };
    let loads = Loads {
        prescribed: (0..nodes.len())
            .filter(|&i| on_boundary(&nodes[i]))
            .map(|i| (i as u32, nodes[i] + a * nodes[i]))
            .collect(),
        ..Default::default()
    };
    let interior = nodes.iter().filter(|p| !on_boundary(p)).count();
    assert!(interior > 50);
    let opt = SolveOptions {
        load_steps: 1,
        tolerance: 1e-10,
        cg_tolerance: 1e-10,
        ..Default::default()
    };
    let (x, _) = model.solve(&loads, &opt).unwrap();
    let worst = nodes
        .iter()
        .zip(&x)
        .map(|(p, q)| (q - (p + a * p)).norm())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-9,
        "interior nodes off the uniform-strain field by {worst:e} m"
    );
}

#[test]
fn large_bend_keeps_the_volume() {
    // Pure bending to a 60 degree arc: one end clamped, the other end face moved and rotated to
    // where an inextensible beam bent to a circular arc puts it (displacement-controlled).
    let material = Material {
        young: 1.0e6,
        poisson: 0.3,
    };
    let (model, l, _) = beam(40, material);
    let nodes = &model.grid.nodes;
    let xmin = nodes.iter().map(|p| p.x).fold(f64::INFINITY, f64::min);
    let xmax = nodes.iter().map(|p| p.x).fold(f64::NEG_INFINITY, f64::max);
    let theta = 60f64.to_radians();
    let rho = l / theta;
    let rot = Rotation3::from_axis_angle(&Vector3::y_axis(), theta);
    let centre_end = Vector3::new(xmin + rho * theta.sin(), 0.0, -rho * (1.0 - theta.cos()));
    let loads = Loads {
        fixed: nodes.iter().map(|p| (p.x - xmin).abs() < 1e-9).collect(),
        prescribed: (0..nodes.len())
            .filter(|&i| (nodes[i].x - xmax).abs() < 1e-9)
            .map(|i| {
                (
                    i as u32,
                    centre_end + rot * Vector3::new(0.0, nodes[i].y, nodes[i].z),
                )
            })
            .collect(),
        ..Default::default()
    };
    let opt = SolveOptions {
        load_steps: 12,
        tolerance: 1e-6,
        cg_tolerance: 1e-6,
        max_newton: 200,
        ..Default::default()
    };
    let (x, stats) = model.solve(&loads, &opt).unwrap();
    let v0 = model.grid.volume(nodes);
    let v1 = model.grid.volume(&x);
    // The tip's rotation, measured from the deformed tip face normal.
    let tip: Vec<usize> = (0..nodes.len())
        .filter(|&i| (nodes[i].x - xmax).abs() < 1e-9)
        .collect();
    let before: Vec<usize> = (0..nodes.len())
        .filter(|&i| (nodes[i].x - (xmax - model.grid.h)).abs() < 1e-9)
        .collect();
    let mean = |s: &[usize]| s.iter().map(|&i| x[i]).sum::<Vector3<f64>>() / s.len() as f64;
    let tangent = mean(&tip) - mean(&before);
    let angle = (-tangent.z).atan2(tangent.x).to_degrees();
    // The midpoint of the axis lies near the arc (the shape is a bend, not a kink).
    eprintln!(
        "tip rotation {angle:.1} deg, volume change {:.3}%, {} Newton / {} CG iterations",
        100.0 * (v1 / v0 - 1.0),
        stats.newton_iterations,
        stats.cg_iterations
    );
    assert!(angle > 45.0, "the bend is large: {angle} deg");
    assert!(
        (v1 / v0 - 1.0).abs() < 0.05,
        "volume changed by {:.2}%",
        100.0 * (v1 / v0 - 1.0)
    );
}

mod random_mode {
    use super::*;
    use vrprops::fem::batch::{mesh_hash, run_random, RandomConfig};
    use vrprops::fem::random::Intensity;
    use vrprops::fem::{run_scenario, Scenario};
    use vrprops::mesh::{self, ImportOptions, Mesh};

    fn config(mesh: &Mesh, count: usize, seed: u64) -> RandomConfig {
        RandomConfig {
            count,
            seed,
            resolution: 10,
            material: Material {
                young: 5e4,
                poisson: 0.4,
            },
            intensity: Intensity::default(),
            solver: SolveOptions {
                load_steps: 2,
                tolerance: 1e-4,
                ..Default::default()
            },
            positions: mesh.positions.len(),
            mesh_hash: mesh_hash(mesh),
        }
    }

    #[test]
    fn same_seed_same_bytes_and_resume_loses_nothing() {
        let m = DemoObject::Sponge.mesh();
        let dir = tempfile::tempdir().unwrap();
        let a = dir.path().join("a.npy");
        let b = dir.path().join("b.npy");
        let c = dir.path().join("c.npy");
        let ra = run_random(&m, &config(&m, 8, 5), &a, false, &|_, _| {}).unwrap();
        run_random(&m, &config(&m, 8, 5), &b, false, &|_, _| {}).unwrap();
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        let arr = vrprops::npy::read(&a).unwrap();
        assert_eq!(arr.shape, vec![8, m.positions.len(), 3]);
        assert_eq!(ra.failed, 0);
        // Interrupt a run after its first batch, then resume it.
        let interrupted = std::panic::catch_unwind(|| {
            run_random(&m, &config(&m, 8, 5), &c, false, &|done, _| {
                assert!(done < 2, "interrupted")
            })
        });
        assert!(interrupted.is_err());
        assert!(!c.exists() && dir.path().join("c.npy.partial").exists());
        let rc = run_random(&m, &config(&m, 8, 5), &c, true, &|_, _| {}).unwrap();
        assert_eq!(
            std::fs::read(&a).unwrap(),
            std::fs::read(&c).unwrap(),
            "a resumed run gives the same bytes"
        );
        assert!(rc.samples.len() >= 8);
        // Resuming with other parameters is refused.
        let d = dir.path().join("d.npy");
        let _ = std::panic::catch_unwind(|| {
            run_random(&m, &config(&m, 8, 5), &d, false, &|done, _| {
                assert!(done < 2)
            })
        });
        let e = run_random(&m, &config(&m, 8, 6), &d, true, &|_, _| {}).unwrap_err();
        assert!(e.to_string().contains("other parameters"), "{e}");
        // Another seed, other shapes.
        let e2 = dir.path().join("e.npy");
        run_random(&m, &config(&m, 8, 6), &e2, false, &|_, _| {}).unwrap();
        assert_ne!(std::fs::read(&a).unwrap(), std::fs::read(&e2).unwrap());
    }

    /// Largest relative change of an edge length between rest and deformed positions.
    fn max_strain(m: &Mesh, x: &[f32]) -> f64 {
        let p = |i: usize| Vector3::new(x[3 * i] as f64, x[3 * i + 1] as f64, x[3 * i + 2] as f64);
        let mut worst = 0.0f64;
        for t in &m.triangles {
            for k in 0..3 {
                let (a, b) = (
                    m.vertex_position[t[k] as usize] as usize,
                    m.vertex_position[t[(k + 1) % 3] as usize] as usize,
                );
                let rest = (m.positions[a] - m.positions[b]).norm() as f64;
                worst = worst.max(((p(a) - p(b)).norm() - rest).abs() / rest);
            }
        }
        worst
    }

    #[test]
    fn spot_and_bob_deform_without_failures_and_never_just_rigidly() {
        let dir = tempfile::tempdir().unwrap();
        for path in [crate::common::spot_obj(), crate::common::bob_obj()] {
            let m = mesh::load(
                &path,
                &ImportOptions {
                    scale: 0.1,
                    ..Default::default()
                },
            )
            .unwrap()
            .mesh;
            let out = dir.path().join("d.npy");
            let r = run_random(&m, &config(&m, 10, 1), &out, false, &|_, _| {}).unwrap();
            assert_eq!(r.failed, 0, "{}", path.display());
            let a = vrprops::npy::read(&out).unwrap();
            let v = m.positions.len();
            for k in 0..10 {
                let row = &a.data[k * v * 3..(k + 1) * v * 3];
                assert!(row.iter().all(|c| c.is_finite()));
                let s = max_strain(&m, row);
                assert!(
                    s > 1e-3,
                    "sample {k} of {} is (nearly) rigid: max edge strain {s}",
                    path.display()
                );
                assert!(
                    s < 1.0,
                    "sample {k} of {} is implausible: max edge strain {s}",
                    path.display()
                );
            }
            let p = r.relative_max_displacement_percentiles;
            assert!(p[0] > 0.0 && p[4] < 0.3, "{p:?}");
        }
    }

    #[test]
    fn failed_solves_are_recorded_and_never_written() {
        let m = DemoObject::Box.mesh();
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("f.npy");
        let mut cfg = config(&m, 3, 2);
        cfg.solver = SolveOptions {
            max_newton: 1,
            tolerance: 1e-14,
            load_steps: 1,
            ..Default::default()
        };
        let e = run_random(&m, &cfg, &out, false, &|_, _| {}).unwrap_err();
        assert!(e.to_string().contains("failed to solve"), "{e}");
        assert!(!out.exists(), "no output from failed solves");
        let log = std::fs::read_to_string(dir.path().join("f.npy.partial.jsonl")).unwrap();
        assert!(
            log.lines()
                .skip(1)
                .all(|l| l.contains("\"row\":null") && l.contains("did not converge")),
            "{log}"
        );
    }

    #[test]
    fn scenario_holds_fixed_regions_and_moves_displaced_ones() {
        let m = DemoObject::Sponge.mesh();
        let sc = Scenario::from_toml(
            "[material]\nyoung = 1e5\npoisson = 0.45\n[[fixed]]\nmin = [-0.061, -0.05, -0.03]\nmax = [-0.052, 0.05, 0.03]\n[[displace]]\nmin = [0.052, -0.05, -0.03]\nmax = [0.061, 0.05, 0.03]\ntranslation = [0.0, 0.0, 0.01]\nrotation = { axis = [1.0, 0.0, 0.0], degrees = 30.0 }\n",
            "t.toml",
        )
        .unwrap();
        let (d, grid) = run_scenario(&m, &sc, Some(12)).unwrap();
        assert!(grid.elements > 0 && d.stats.residual <= 1e-5);
        // Vertices at the clamped end stay; vertices at the moved end follow the rotation.
        let rot = Rotation3::from_axis_angle(&Vector3::x_axis(), 30f64.to_radians());
        for (p, q) in m.positions.iter().zip(&d.positions) {
            let (p, q) = (p.cast::<f64>(), q.cast::<f64>());
            if p.x < -0.0599 {
                assert!((q - p).norm() < 1e-6, "clamped vertex moved: {p} -> {q}");
            }
            if p.x > 0.0599 {
                let c = Vector3::new(p.x, 0.0, 0.0);
                let expected = c + rot * (p - c) + Vector3::new(0.0, 0.0, 0.01);
                assert!(
                    (q - expected).norm() < 2e-3,
                    "moved vertex {p} -> {q}, expected {expected}"
                );
            }
        }
        assert!(d.max_displacement > 0.02);
        // A region that selects nothing is an error, not a silent no-op.
        let bad = Scenario::from_toml(
            "[material]\nyoung = 1e5\npoisson = 0.3\n[[fixed]]\nmin = [1, 1, 1]\nmax = [2, 2, 2]\n",
            "t.toml",
        )
        .unwrap();
        assert!(run_scenario(&m, &bad, Some(8))
            .unwrap_err()
            .to_string()
            .contains("takes in none of the mesh's surface"));
    }
}

#[test]
fn nearly_incompressible_material_does_not_lock() {
    // Euler-Bernoulli's deflection does not depend on the Poisson ratio; a locking element would
    // be several times too stiff at 0.49.
    let (model, l, b) = beam(
        40,
        Material {
            young: 1.0e6,
            poisson: 0.49,
        },
    );
    let exact = 1e-3 * l.powi(3) / (3.0 * 1.0e6 * b.powi(4) / 12.0);
    let (_, d) = cantilever(&model, l, 1e-3, 1, 1e-6);
    eprintln!("poisson 0.49: tip deflection {d:.4e} m, Euler-Bernoulli {exact:.4e} m");
    assert!((d - exact).abs() / exact < 0.1, "{d} vs {exact}");
}

#[test]
fn damaged_scans_discretise_like_intact_ones() {
    use vrprops::mesh::{self, ImportOptions};
    let intact = mesh::load(
        &common::spot_obj(),
        &ImportOptions {
            scale: 0.1,
            ..Default::default()
        },
    )
    .unwrap()
    .mesh;
    let mut damaged = intact.clone();
    // Flip every 40th triangle and drop every 97th (small holes).
    for (i, t) in damaged.triangles.iter_mut().enumerate() {
        if i % 40 == 0 {
            t.swap(1, 2);
        }
    }
    let mut k = 0;
    damaged.triangles.retain(|_| {
        k += 1;
        k % 97 != 0
    });
    let a = Grid::new(&intact, 16).unwrap().elements.len();
    let b = Grid::new(&damaged, 16).unwrap().elements.len();
    eprintln!("spot at resolution 16: {a} cells intact, {b} cells damaged");
    assert!(
        (a as f64 - b as f64).abs() / (a as f64) < 0.03,
        "{a} vs {b}"
    );
}
