//! The paper's Figure 3: a symmetric box coloured in four colours, rotated about its axis of
//! symmetry, defeats plain ICP (right translation, wrong rotation) but not ICP-colour. And the
//! same on Spot with its texture under a random rotation up to 60 degrees plus noise.

mod common;

use nalgebra::{Rotation3, Vector3};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use vrprops::align::{icp, Cloud, IcpOptions};
use vrprops::math::Vec3;
use vrprops::mesh::{self, demo::grid_box, ImportOptions};

fn rotated(c: &Cloud, r: &Rotation3<f64>, t: Vector3<f64>) -> Cloud {
    Cloud {
        points: c.points.iter().map(|p| r * p + t).collect(),
        colours: c.colours.clone(),
    }
}

#[test]
fn figure_3_symmetric_box_needs_colour() {
    // A square prism (symmetric under 90 degree turns about z), sides in four colours.
    let mut m = grid_box(Vec3::new(0.1, 0.1, 0.05), [10, 10, 5], [0, 1, 2, 3, 0, 0]);
    // Top and bottom (which the turns map onto themselves) in a neutral grey.
    let normals = m.normals.clone().unwrap();
    for (c, n) in m.colours.as_mut().unwrap().iter_mut().zip(&normals) {
        if n.z.abs() > 0.5 {
            *c = [0.5; 3];
        }
    }
    let source = Cloud::from_mesh(&m);
    for degrees in [90.0f64, 180.0] {
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), degrees.to_radians());
        let t = Vector3::new(0.3, -0.1, 0.5);
        let target = rotated(&source, &r, t);
        let plain = icp(
            &source,
            &target,
            &IcpOptions {
                beta: 0.0,
                ..Default::default()
            },
        )
        .unwrap();
        let colour = icp(&source, &target, &IcpOptions::default()).unwrap();
        let err = |x: &vrprops::align::Rigid| {
            vrprops::align::Rigid {
                rotation: x.rotation * r.inverse().into_inner(),
                translation: Vector3::zeros(),
            }
            .angle_degrees()
        };
        eprintln!("{degrees} deg: plain ICP rotation error {:.2} deg (translation error {:.2e} m), ICP-colour {:.3} deg in {} iterations", err(&plain.transform), (plain.transform.translation - t).norm(), err(&colour.transform), colour.iterations);
        assert!(
            err(&plain.transform) > 45.0,
            "plain ICP should be fooled by the symmetry"
        );
        assert!(
            (plain.transform.translation - t).norm() < 1e-6,
            "but get the translation right"
        );
        assert!(
            err(&colour.transform) < 1.0,
            "ICP-colour recovers the rotation"
        );
        assert!(colour.rms < 1e-6 && colour.fitness > 0.99);
    }
}

#[test]
fn spot_with_texture_under_random_rotation_and_noise() {
    let m = mesh::load(
        &common::spot_obj(),
        &ImportOptions {
            scale: 0.1,
            texture: Some(common::spot_texture()),
            ..Default::default()
        },
    )
    .unwrap()
    .mesh;
    let source = Cloud::from_mesh(&m);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut u = || (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
    for k in 0..3 {
        let axis = nalgebra::Unit::new_normalize(Vector3::new(u() - 0.5, u() - 0.5, u() - 0.5));
        let angle = if k == 2 {
            60f64.to_radians()
        } else {
            (20.0 + 40.0 * u()).to_radians()
        };
        let r = Rotation3::from_axis_angle(&axis, angle);
        let t = Vector3::new(u(), u(), u()) * 0.2;
        let mut target = rotated(&source, &r, t);
        for p in &mut target.points {
            *p += Vector3::new(u() - 0.5, u() - 0.5, u() - 0.5) * 0.002; // +-1 mm noise
        }
        let res = icp(&source, &target, &IcpOptions::default()).unwrap();
        let err =
            Rotation3::from_matrix_unchecked(res.transform.rotation * r.inverse().into_inner())
                .angle()
                .to_degrees();
        eprintln!("spot: true rotation {:.1} deg, ICP-colour error {err:.3} deg, rms {:.2} mm, {} iterations", angle.to_degrees(), 1000.0 * res.rms, res.iterations);
        assert!(err < 1.0, "rotation error {err} deg");
    }
}

#[test]
fn coloured_ply_point_clouds_align_to_meshes() {
    let dir = tempfile::tempdir().unwrap();
    let mut m = grid_box(Vec3::new(0.1, 0.1, 0.05), [10, 10, 5], [0, 1, 2, 3, 0, 0]);
    let normals = m.normals.clone().unwrap();
    for (c, n) in m.colours.as_mut().unwrap().iter_mut().zip(&normals) {
        if n.z.abs() > 0.5 {
            *c = [0.5; 3];
        }
    }
    let mesh_path = dir.path().join("prism.glb");
    mesh::save(&m, &mesh_path).unwrap();
    // A scanner-style cloud: vertices only, rotated 90 degrees, 8-bit colours.
    let source = Cloud::from_mesh(&m);
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), 90f64.to_radians());
    let mut ply = format!("ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n", source.points.len());
    for (p, c) in source.points.iter().zip(&source.colours) {
        let q = r * p;
        ply += &format!(
            "{} {} {} {} {} {}\n",
            q.x as f32,
            q.y as f32,
            q.z as f32,
            (c[0] * 255.0).round(),
            (c[1] * 255.0).round(),
            (c[2] * 255.0).round()
        );
    }
    let cloud_path = dir.path().join("scan.ply");
    std::fs::write(&cloud_path, ply).unwrap();
    let cloud = Cloud::load(&cloud_path, &ImportOptions::default()).unwrap();
    assert_eq!(cloud.points.len(), source.points.len());
    assert_eq!(cloud.colours.len(), cloud.points.len());
    let target = Cloud::load(&mesh_path, &ImportOptions::default()).unwrap();
    let res = icp(&cloud, &target, &IcpOptions::default()).unwrap();
    // The cloud was the prism turned by +90 degrees; aligning it back is a -90 degree turn.
    let err = vrprops::align::Rigid {
        rotation: res.transform.rotation * r.into_inner(),
        translation: Vector3::zeros(),
    }
    .angle_degrees();
    assert!(err < 1.0, "rotation error {err} deg");
}
