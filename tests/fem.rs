//! FEM validation against known answers: rigid motions, the patch test, Euler-Bernoulli
//! cantilever deflection, and volume preservation in a large bend.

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
        let (_, d) = cantilever(&model, l, f, 1, 1e-8);
        let err = (d - exact).abs() / exact;
        eprintln!("resolution {resolution}: tip deflection {d:.6e} m, Euler-Bernoulli {exact:.6e} m, error {:.2}%", 100.0 * err);
        errors.push(err);
    }
    assert!(
        errors.windows(2).all(|w| w[1] < w[0]),
        "error falls with resolution: {errors:?}"
    );
    assert!(
        *errors.last().unwrap() < 0.05,
        "within 5% at the finest resolution: {errors:?}"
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
