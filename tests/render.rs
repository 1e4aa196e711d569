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

/// Signed distance (pixels) of `p` from the convex polygon `poly` (counter-clockwise or
/// clockwise): negative inside.
fn signed_distance(poly: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let n = poly.len();
    let area: f64 = (0..n)
        .map(|i| {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            a[0] * b[1] - b[0] * a[1]
        })
        .sum();
    let orient = area.signum();
    let mut inside = true;
    let mut best = f64::INFINITY;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        let (ex, ey) = (b[0] - a[0], b[1] - a[1]);
        let len = (ex * ex + ey * ey).sqrt();
        let cross = orient * (ex * (p[1] - a[1]) - ey * (p[0] - a[0])) / len;
        if cross < 0.0 {
            inside = false;
        }
        // Distance to the segment.
        let t = (((p[0] - a[0]) * ex + (p[1] - a[1]) * ey) / (len * len)).clamp(0.0, 1.0);
        let (dx, dy) = (p[0] - a[0] - t * ex, p[1] - a[1] - t * ey);
        best = best.min((dx * dx + dy * dy).sqrt());
    }
    if inside {
        -best
    } else {
        best
    }
}

fn convex_hull(mut pts: Vec<[f64; 2]>) -> Vec<[f64; 2]> {
    pts.sort_by(|a, b| a.partial_cmp(b).unwrap());
    let cross = |o: [f64; 2], a: [f64; 2], b: [f64; 2]| {
        (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])
    };
    let mut hull: Vec<[f64; 2]> = Vec::new();
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &[f64; 2]>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

#[test]
fn box_silhouette_and_depth_match_the_analytic_projection() {
    let m = DemoObject::Box.mesh();
    let k = Intrinsics::d435_colour();
    let half = [0.05f64, 0.035, 0.025];
    for (i, (rot, t)) in [
        (
            Quat::from_euler_angles(0.4, 0.6, 0.25),
            Vec3::new(0.02, -0.01, 0.45),
        ),
        (
            Quat::from_euler_angles(-0.9, 0.2, 1.3),
            Vec3::new(-0.08, 0.05, 0.7),
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let pose = Pose {
            rotation: rot,
            translation: t,
        };
        let f = render(&m, None, &pose, &k, &RenderOptions::default()).unwrap();
        // Projected corners and their convex hull: the analytic silhouette.
        let r = rot.to_rotation_matrix();
        let r64 = r.matrix().map(f64::from);
        let t64 = t.map(f64::from);
        let mut corners = Vec::new();
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let p = nalgebra::Vector3::new(sx * half[0], sy * half[1], sz * half[2]);
                    let c = r64 * p + t64;
                    corners.push([
                        f64::from(k.fx) * c.x / c.z + f64::from(k.cx),
                        f64::from(k.fy) * c.y / c.z + f64::from(k.cy),
                    ]);
                }
            }
        }
        let hull = convex_hull(corners);
        let (mut checked, mut worst_depth) = (0usize, 0f64);
        for y in 0..k.height as usize {
            for x in 0..k.width as usize {
                let d = signed_distance(&hull, [x as f64, y as f64]);
                let masked = f.mask[y * 848 + x] != 0;
                if d < -1.0 {
                    assert!(
                        masked,
                        "pose {i}: pixel ({x}, {y}) {d:.2} px inside is not drawn"
                    );
                } else if d > 1.0 {
                    assert!(
                        !masked,
                        "pose {i}: pixel ({x}, {y}) {d:.2} px outside is drawn"
                    );
                }
                if masked {
                    // Ray-box slab intersection in the box frame: the analytic depth.
                    let dir_cam = nalgebra::Vector3::new(
                        (x as f64 - f64::from(k.cx)) / f64::from(k.fx),
                        (y as f64 - f64::from(k.cy)) / f64::from(k.fy),
                        1.0,
                    );
                    let o = r64.transpose() * (-t64);
                    let dir = r64.transpose() * dir_cam;
                    let (mut tn, mut tf) = (f64::NEG_INFINITY, f64::INFINITY);
                    for a in 0..3 {
                        let (t1, t2) = ((-half[a] - o[a]) / dir[a], (half[a] - o[a]) / dir[a]);
                        tn = tn.max(t1.min(t2));
                        tf = tf.min(t1.max(t2));
                    }
                    if tn <= tf {
                        let err = (f64::from(f.depth[y * 848 + x]) - 1000.0 * tn).abs();
                        worst_depth = worst_depth.max(err);
                        checked += 1;
                    }
                }
            }
        }
        eprintln!("pose {i}: {checked} depth pixels, worst depth error {worst_depth:.3} mm");
        assert!(checked > 5000);
        assert!(
            worst_depth <= 1.0,
            "pose {i}: depth off by {worst_depth} mm"
        );
    }
}

#[test]
fn textured_quad_reproduces_its_texture() {
    // A fronto-parallel quad that maps its 256x256 texture one texel per pixel, texel centres
    // on pixel centres, lit with ambient 1 only: the image must be the texture.
    let k = Intrinsics::d435_colour();
    let tex = image::imageops::resize(
        &image::open(common::spot_texture()).unwrap().to_rgb8(),
        256,
        256,
        image::imageops::FilterType::Triangle,
    );
    let z = 0.5f32;
    let (left, top) = (300.0 - 0.5, 100.0 - 0.5);
    let xw = |px: f32| (px - k.cx) * z / k.fx;
    let yw = |py: f32| (py - k.cy) * z / k.fy;
    let (x0, x1, y0, y1) = (xw(left), xw(left + 256.0), yw(top), yw(top + 256.0));
    let quad = mesh::Mesh {
        positions: vec![
            Vec3::new(x0, y0, 0.0),
            Vec3::new(x1, y0, 0.0),
            Vec3::new(x1, y1, 0.0),
            Vec3::new(x0, y1, 0.0),
        ],
        vertex_position: vec![0, 1, 2, 3],
        // Counter-clockwise seen from the camera (at -z in the quad's frame): y is down.
        triangles: vec![[0, 2, 1], [0, 3, 2]],
        normals: None,
        uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
        colours: None,
        texture: Some(mesh::Texture { image: tex.clone() }),
        morph_targets: vec![],
    };
    let opt = RenderOptions {
        ambient: 1.0,
        diffuse: 0.0,
        ..RenderOptions::default()
    };
    let pose = Pose {
        rotation: Quat::identity(),
        translation: Vec3::new(0.0, 0.0, z),
    };
    let f = render(&quad, None, &pose, &k, &opt).unwrap();
    let mut se = 0f64;
    for v in 0..256u32 {
        for u in 0..256u32 {
            let p = px(&f, 300 + u as usize, 100 + v as usize);
            let t = tex.get_pixel(u, v).0;
            for c in 0..3 {
                se += (f64::from(p[c]) - f64::from(t[c])).powi(2);
            }
        }
    }
    let mse = se / (256.0 * 256.0 * 3.0);
    let psnr = 10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10();
    eprintln!("textured quad: MSE {mse:.4}, PSNR {psnr:.1} dB");
    assert!(psnr > 45.0, "PSNR {psnr} dB");
    assert_eq!(f.depth[(100 + 128) * 848 + 300 + 128], 500);
}

/// Rendering only the window the object covers (`covered_window`, `Intrinsics::window`) draws
/// exactly the full frame's pixels there, and nothing of the object lies outside it: the
/// tracker's occlusion and acquisition checks rely on this to render a small window per frame.
#[test]
fn the_covered_window_renders_the_same_pixels_as_the_full_frame() {
    use vrprops::render::covered_window;
    let m = DemoObject::Sponge.mesh();
    let k = Intrinsics::d435_colour();
    let opt = RenderOptions::default();
    for (i, (x, turn)) in [(0.0f32, 0.4f32), (0.21, 1.3), (-0.26, 2.2)]
        .iter()
        .enumerate()
    {
        let pose = Pose {
            rotation: Quat::from_euler_angles(*turn, 0.3 * i as f32, 0.2),
            translation: Vec3::new(*x, 0.05, 0.55),
        };
        let full = render(&m, None, &pose, &k, &opt).unwrap();
        let [x0, y0, w, h] = covered_window(&m.positions, &pose, &k, 1).expect("in view");
        let win = render(&m, None, &pose, &k.window(x0, y0, w, h), &opt).unwrap();
        let (fw, (w, h)) = (k.width as usize, (w as usize, h as usize));
        let mut inside = 0;
        for y in 0..k.height as usize {
            for x in 0..fw {
                let i = y * fw + x;
                let (wx, wy) = (x.wrapping_sub(x0 as usize), y.wrapping_sub(y0 as usize));
                if wx < w && wy < h {
                    let j = wy * w + wx;
                    assert_eq!(full.mask[i], win.mask[j], "mask at {x},{y}");
                    assert_eq!(full.depth[i], win.depth[j], "depth at {x},{y}");
                    assert_eq!(full.rgb[3 * i..3 * i + 3], win.rgb[3 * j..3 * j + 3]);
                    inside += usize::from(full.mask[i] != 0);
                } else {
                    assert_eq!(full.mask[i], 0, "object pixel {x},{y} outside the window");
                }
            }
        }
        assert!(inside > 1000, "{inside} object pixels");
    }
    // Wholly out of view: no window.
    let away = Pose {
        rotation: Quat::identity(),
        translation: Vec3::new(3.0, 0.0, 0.5),
    };
    assert!(covered_window(&m.positions, &away, &k, 1).is_none());
}

#[test]
fn the_depth_only_render_has_the_colour_render_s_depth_and_mask() {
    use vrprops::render::{render_depth_into, render_into, Frame};
    let bob = mesh::load(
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
    let opt = RenderOptions::default();
    let (mut a, mut b, mut za, mut zb) = (Frame::default(), Frame::default(), vec![], vec![]);
    for (m, turn) in [(DemoObject::Sponge.mesh(), 0.7f32), (bob, 2.1)] {
        let pose = Pose {
            rotation: Quat::from_euler_angles(turn, 0.4, -0.3),
            translation: Vec3::new(0.03, -0.02, 0.5),
        };
        render_into(&m, None, &pose, &k, &opt, &mut a, &mut za).unwrap();
        // Reused buffers: a frame of another prop first.
        render_depth_into(&m, None, &pose, &k.scaled(424, 240), &mut b, &mut zb).unwrap();
        render_depth_into(&m, None, &pose, &k, &mut b, &mut zb).unwrap();
        assert!(a.mask.iter().filter(|&&v| v != 0).count() > 2000);
        assert_eq!(a.mask, b.mask);
        assert_eq!(a.depth, b.depth);
        assert!(b.rgb.is_empty());
        assert_eq!((b.width, b.height), (k.width, k.height));
    }
}
