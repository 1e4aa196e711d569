//! The shared preprocessing on rendered frames with what real frames have: noise, blur, a colour
//! cast. The segmentation must match the renderer's mask, the centroid its centroid, and the
//! adaptive crop must keep the object's apparent size whatever its distance.

use vrprops::camera::Intrinsics;
use vrprops::math::{Quat, Vec3};
use vrprops::mesh::demo::DemoObject;
use vrprops::render::{render, Frame, Pose, RenderOptions};
use vrprops::vision::{
    calibrate_from_frame, calibrate_from_mesh, preprocess, segment, CalibrateOptions, Classifier,
    CropRule, Paint, Palette,
};

mod common;

/// Noise (+-12 per channel, deterministic), a 3x3 box blur and a warm colour cast.
fn degrade(f: &Frame) -> Vec<u8> {
    let (w, h) = (f.width as usize, f.height as usize);
    let mut s = 7u64;
    let noisy: Vec<f32> = f
        .rgb
        .iter()
        .map(|&v| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            v as f32 + ((s >> 40) % 25) as f32 - 12.0
        })
        .collect();
    let cast = [1.08f32, 0.97, 0.9];
    let mut out = vec![0u8; noisy.len()];
    for y in 0..h {
        for x in 0..w {
            for k in 0..3 {
                let mut acc = 0.0;
                let mut n = 0.0;
                for dy in -1i64..=1 {
                    for dx in -1i64..=1 {
                        let (xx, yy) = (x as i64 + dx, y as i64 + dy);
                        if xx >= 0 && yy >= 0 && (xx as usize) < w && (yy as usize) < h {
                            acc += noisy[3 * (yy as usize * w + xx as usize) + k];
                            n += 1.0;
                        }
                    }
                }
                out[3 * (y * w + x) + k] = (acc / n * cast[k]).clamp(0.0, 255.0) as u8;
            }
        }
    }
    out
}

fn iou(a: &[u8], b: &[u8]) -> f64 {
    let (mut inter, mut union) = (0usize, 0usize);
    for (&x, &y) in a.iter().zip(b) {
        inter += usize::from(x != 0 && y != 0);
        union += usize::from(x != 0 || y != 0);
    }
    inter as f64 / union.max(1) as f64
}

fn spot() -> vrprops::mesh::Mesh {
    vrprops::mesh::load(
        &common::spot_obj(),
        &vrprops::mesh::ImportOptions {
            scale: 0.12,
            recentre: true,
            texture: Some(common::spot_texture()),
        },
    )
    .unwrap()
    .mesh
}

#[test]
fn segmentation_matches_the_rendered_mask_under_noise_blur_cast_and_light() {
    let k = Intrinsics::d435_colour();
    let demo = Classifier::new(&Palette::demo()).unwrap();
    let spot = spot();
    let spot_palette = calibrate_from_mesh(&spot, &CalibrateOptions::default()).unwrap();
    eprintln!("spot palette: {:?}", spot_palette.palette.classes);
    let spot_cls = Classifier::new(&spot_palette.palette).unwrap();
    let lights = [
        RenderOptions::default(),
        RenderOptions {
            light: Vec3::new(0.7, 0.2, -0.5),
            ambient: 0.25,
            diffuse: 0.9,
            light_colour: [1.05, 1.0, 0.85],
            ..RenderOptions::default()
        },
    ];
    for (obj, mesh, cls, rot) in [
        (
            "box",
            DemoObject::Box.mesh(),
            &demo,
            Quat::from_euler_angles(0.5, 0.7, 0.2),
        ),
        (
            "sponge",
            DemoObject::Sponge.mesh(),
            &demo,
            Quat::from_euler_angles(-0.6, 0.3, 1.1),
        ),
        (
            "spot",
            spot.clone(),
            &spot_cls,
            Quat::from_euler_angles(0.3, 2.2, 0.4),
        ),
    ] {
        for light in &lights {
            let pose = Pose {
                rotation: rot,
                translation: Vec3::new(0.03, -0.02, 0.5),
            };
            let f = render(&mesh, None, &pose, &k, light).unwrap();
            let rgb = degrade(&f);
            let p = preprocess(
                &rgb,
                f.width,
                f.height,
                cls,
                CropRule::Fixed(384),
                Paint::Flat,
                128,
            )
            .unwrap();
            let ours = segment(&rgb, cls);
            let iou = iou(&ours, &f.mask);
            let c = f.mask_centroid().unwrap();
            let truth = f.mask.iter().filter(|&&m| m != 0).count();
            eprintln!(
                "{obj}: IoU {iou:.4} over {truth} object pixels, centroid off by {:.2} px",
                (p.centroid - c).norm()
            );
            assert!(iou > 0.98, "{obj}: IoU {iou}");
            assert!((p.centroid - c).norm() < 1.0);
            assert_eq!((p.size, p.image.len()), (128, 128 * 128 * 3));
            // The crop is centred on the object: its centre pixel is painted, its corner black.
            let mid = 3 * (64 * 128 + 64);
            assert_ne!(&p.image[mid..mid + 3], &[0, 0, 0]);
            assert_eq!(&p.image[..3], &[0, 0, 0]);
        }
    }
}

#[test]
fn a_palette_calibrated_from_a_frame_segments_the_object() {
    let k = Intrinsics::d435_colour();
    let spot = spot();
    let pose = Pose {
        rotation: Quat::from_euler_angles(0.1, 2.6, 0.2),
        translation: Vec3::new(0.0, 0.0, 0.45),
    };
    let f = render(&spot, None, &pose, &k, &RenderOptions::default()).unwrap();
    let rgb = degrade(&f);
    let cal =
        calibrate_from_frame(&rgb, f.width, f.height, None, &CalibrateOptions::default()).unwrap();
    eprintln!("from frame: {:?}", cal.palette.classes);
    let cls = Classifier::new(&cal.palette).unwrap();
    // A different view of the same object.
    let pose2 = Pose {
        rotation: Quat::from_euler_angles(-0.4, 1.0, 0.3),
        translation: Vec3::new(0.05, 0.02, 0.6),
    };
    let f2 = render(&spot, None, &pose2, &k, &RenderOptions::default()).unwrap();
    let rgb2 = degrade(&f2);
    let iou = iou(&segment(&rgb2, &cls), &f2.mask);
    eprintln!("IoU with the frame-calibrated palette: {iou:.4}");
    assert!(iou > 0.97, "{iou}");
}

#[test]
fn adaptive_crop_keeps_the_apparent_size() {
    let k = Intrinsics::d435_colour();
    let palette = Classifier::new(&Palette::demo()).unwrap();
    let m = DemoObject::Sponge.mesh();
    let mut fills = Vec::new();
    for z in [0.35f32, 0.7] {
        let pose = Pose {
            rotation: Quat::from_euler_angles(0.2, 0.3, 0.1),
            translation: Vec3::new(0.0, 0.0, z),
        };
        let f = render(&m, None, &pose, &k, &RenderOptions::default()).unwrap();
        let adaptive = preprocess(
            &f.rgb,
            f.width,
            f.height,
            &palette,
            CropRule::Adaptive(1.2),
            Paint::Flat,
            96,
        )
        .unwrap();
        let fixed = preprocess(
            &f.rgb,
            f.width,
            f.height,
            &palette,
            CropRule::Fixed(384),
            Paint::Flat,
            96,
        )
        .unwrap();
        let fill = |p: &vrprops::vision::Preprocessed| {
            p.image.chunks_exact(3).filter(|c| c != &[0, 0, 0]).count() as f64 / (96.0 * 96.0)
        };
        fills.push((z, fill(&adaptive), fill(&fixed), adaptive.crop_side));
    }
    eprintln!("{fills:?}");
    let (near, far) = (fills[0], fills[1]);
    assert!(
        (near.1 - far.1).abs() < 0.05,
        "adaptive crops keep the object's share of the image: {near:?} vs {far:?}"
    );
    assert!(near.2 > 2.5 * far.2, "fixed crops do not");
    assert!(
        near.3 > 1.8 * far.3,
        "the crop side (scale label) follows the distance"
    );
}

/// Intensity (sum of channels) statistics of the painted pixels of one paint colour's class in
/// a crop: `(count, mean, s.d.)`, the class picked as the one the flat crop paints at `mid`.
fn class_intensity(flat: &[u8], shaded: &[u8], mid: usize) -> (usize, f64, f64) {
    let paint = &flat[mid..mid + 3];
    let v: Vec<f64> = flat
        .chunks_exact(3)
        .zip(shaded.chunks_exact(3))
        .filter(|(f, _)| *f == paint)
        .map(|(_, s)| s.iter().map(|&c| f64::from(c)).sum())
        .collect();
    let n = v.len().max(1) as f64;
    let mean = v.iter().sum::<f64>() / n;
    let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
    (v.len(), mean, var.sqrt())
}

#[test]
fn shaded_paint_shows_a_bend_that_flat_paint_hides() {
    let k = Intrinsics::d435_colour();
    let cls = Classifier::new(&Palette::demo()).unwrap();
    let mesh = DemoObject::Sponge.mesh();
    // Bent like a bar: z += c x^2 (metres), so the +z face curves away from the camera.
    let half = mesh
        .positions
        .iter()
        .map(|p| p.x.abs())
        .fold(0f32, f32::max);
    let bent: Vec<Vec3> = mesh
        .positions
        .iter()
        .map(|p| Vec3::new(p.x, p.y, p.z + 0.6 * (p.x / half).powi(2) * 0.02))
        .collect();
    // The -z face (blue) towards the camera, seen from 0.45 m, lit from the upper left.
    let pose = Pose {
        rotation: Quat::from_euler_angles(std::f32::consts::PI, 0.0, 0.0),
        translation: Vec3::new(0.0, 0.0, 0.45),
    };
    let light = RenderOptions {
        light: Vec3::new(-0.4, -0.3, -1.0),
        ..RenderOptions::default()
    };
    let mut spread = Vec::new();
    for positions in [None, Some(&bent)] {
        let f = render(&mesh, positions.map(|p| p.as_slice()), &pose, &k, &light).unwrap();
        let rule = CropRule::Adaptive(1.3);
        let flat = preprocess(&f.rgb, f.width, f.height, &cls, rule, Paint::Flat, 128).unwrap();
        let shaded = preprocess(&f.rgb, f.width, f.height, &cls, rule, Paint::Shaded, 128).unwrap();
        // The same mask, and nothing painted black.
        for (a, b) in flat.image.chunks_exact(3).zip(shaded.image.chunks_exact(3)) {
            assert_eq!(a == [0, 0, 0], b == [0, 0, 0]);
        }
        let mid = 3 * (64 * 128 + 64);
        let (n, mean, sd) = class_intensity(&flat.image, &shaded.image, mid);
        let (_, _, flat_sd) = class_intensity(&flat.image, &flat.image, mid);
        eprintln!(
            "bent {}: {n} pixels of the facing class, shaded intensity {mean:.1} +- {sd:.2}",
            positions.is_some()
        );
        assert!(n > 3000, "{n} pixels");
        assert_eq!(flat_sd, 0.0, "flat paint is one colour per class");
        spread.push(sd);
    }
    assert!(
        spread[0] < 3.0,
        "a flat face is evenly shaded: s.d. {}",
        spread[0]
    );
    assert!(
        spread[1] > 4.0 * spread[0].max(1.0),
        "the bend shows in the shading: s.d. {} (flat face {})",
        spread[1],
        spread[0]
    );
}
