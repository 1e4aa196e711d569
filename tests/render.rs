//! The rasteriser against geometry we can compute by hand: the demo box at known poses, depth in
//! millimetres, the face colour the camera must see, mask centroids, morph-target deformation,
//! and a textured mesh.

mod common;

use vrprops::camera::Intrinsics;
use vrprops::math::{Quat, Vec3};
use vrprops::mesh::demo::{DemoObject, FACE_COLOURS, PALETTE};
use vrprops::mesh::{self, ImportOptions, MorphTarget};
use vrprops::render::{deform, render, render_batch, Job, Pose, RenderOptions};

fn px(f: &vrprops::render::Frame, x: usize, y: usize) -> [u8; 3] {
    let i = 3 * (y * f.width as usize + x);
    [f.rgb[i], f.rgb[i + 1], f.rgb[i + 2]]
}

/// The dominant channel order of a colour (which of r, g, b is largest, then next).
fn hue_order(c: [u8; 3]) -> [usize; 3] {
    let mut o = [0, 1, 2];
    o.sort_by(|&a, &b| c[b].cmp(&c[a]));
    o
}

#[test]
fn box_front_face_depth_colour_and_centroid() {
    let m = DemoObject::Box.mesh();
    let k = Intrinsics::d435_colour();
    let opt = RenderOptions::default();
    let pose = Pose {
        rotation: Quat::identity(),
        translation: Vec3::new(0.0, 0.0, 0.5),
    };
    let f = render(&m, None, &pose, &k, &opt).unwrap();
    let (cx, cy) = (k.cx.round() as usize, k.cy.round() as usize);
    let i = cy * 848 + cx;
    // The -z face (0.025 m in front of the centre) faces the camera.
    assert_eq!(f.depth[i], 475);
    assert_eq!(f.mask[i], 255);
    let expected = PALETTE[FACE_COLOURS[5]];
    assert_eq!(
        hue_order(px(&f, cx, cy)),
        hue_order(expected),
        "{:?} vs {:?}",
        px(&f, cx, cy),
        expected
    );
    // Background and no depth outside; the mask is a rectangle of the projected size.
    assert_eq!(px(&f, 5, 5), opt.background);
    assert_eq!(f.depth[5 * 848 + 5], 0);
    let c = f.mask_centroid().unwrap();
    assert!((c.x - k.cx).abs() < 1.0 && (c.y - k.cy).abs() < 1.0, "{c}");
    let area = f.mask.iter().filter(|&&v| v != 0).count() as f32;
    let expected_area = (0.10 * k.fx / 0.475) * (0.07 * k.fy / 0.475);
    assert!(
        (area / expected_area - 1.0).abs() < 0.03,
        "{area} vs {expected_area}"
    );
    // Turned 180 degrees about y, the +z face (another colour) faces the camera.
    let back = Pose {
        rotation: Quat::from_axis_angle(&Vec3::y_axis(), std::f32::consts::PI),
        ..pose
    };
    let g = render(&m, None, &back, &k, &opt).unwrap();
    assert_eq!(
        hue_order(px(&g, cx, cy)),
        hue_order(PALETTE[FACE_COLOURS[4]])
    );
}

#[test]
fn morph_targets_move_the_rendered_object() {
    let mut m = DemoObject::Sponge.mesh();
    m.morph_targets = vec![MorphTarget {
        name: "shift".into(),
        deltas: vec![Vec3::new(0.05, 0.0, 0.0); m.positions.len()],
    }];
    let k = Intrinsics::d435_colour();
    let pose = Pose {
        rotation: Quat::identity(),
        translation: Vec3::new(0.0, 0.0, 0.6),
    };
    let jobs = [
        Job {
            weights: vec![0.0],
            pose,
        },
        Job {
            weights: vec![1.0],
            pose,
        },
    ];
    let frames = render_batch(&m, &jobs, &k, &RenderOptions::default()).unwrap();
    let (a, b) = (
        frames[0].mask_centroid().unwrap(),
        frames[1].mask_centroid().unwrap(),
    );
    let expected = k.fx * 0.05 / 0.58;
    assert!(
        ((b.x - a.x) - expected).abs() < 1.5,
        "shift {} vs {expected}",
        b.x - a.x
    );
    assert!(deform(&m, &[1.0, 2.0]).is_err());
}

#[test]
fn textured_mesh_shows_its_texture() {
    let m = mesh::load(
        &common::bob_obj(),
        &ImportOptions {
            scale: 0.08,
            recentre: true,
            ..Default::default()
        },
    )
    .unwrap()
    .mesh;
    let k = Intrinsics::d435_colour();
    let pose = Pose {
        rotation: Quat::from_axis_angle(&Vec3::x_axis(), 0.3),
        translation: Vec3::new(0.02, -0.01, 0.45),
    };
    let f = render(&m, None, &pose, &k, &RenderOptions::default()).unwrap();
    let mut colours = std::collections::HashSet::new();
    for (i, &v) in f.mask.iter().enumerate() {
        if v != 0 {
            colours.insert([
                f.rgb[3 * i] / 16,
                f.rgb[3 * i + 1] / 16,
                f.rgb[3 * i + 2] / 16,
            ]);
        }
    }
    let covered = f.mask.iter().filter(|&&v| v != 0).count();
    assert!(covered > 5_000, "{covered} pixels");
    assert!(
        colours.len() > 20,
        "only {} colour bins: texture not applied",
        colours.len()
    );
    // Depth on the object lies within the object's extent around its distance.
    let d: Vec<u16> = f.depth.iter().copied().filter(|&d| d != 0).collect();
    assert!(
        d.iter().all(|&d| (350..=550).contains(&d)),
        "{:?}",
        (d.iter().min(), d.iter().max())
    );
}
