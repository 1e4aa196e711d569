//! Palette calibration: the object's colour classes found by clustering its colours, from the
//! prop's texture or vertex colours, or from one captured frame of the real object.
//!
//! Colours are clustered (seeded k-means++, then merging of near-identical clusters) in a space
//! matched to the classifier of [`super::palette`]: the direction of the linear RGB vector (which
//! shading does not change) plus a weakly weighted log intensity (which tells white from grey).
//! Each cluster becomes a class whose albedo is its mean colour, whose angular tolerance covers
//! its members, and whose paint is its albedo, so natural-colour objects flatten to their own
//! colours and painted objects to their paints.

use super::palette::{angle_deg, linear, visible_paint, ColourClass, Palette};
use super::VisionError;
use crate::mesh::{linear_to_srgb, Mesh};
use crate::rng::Rng;
use image::RgbImage;
use serde::{Deserialize, Serialize};

/// Settings of palette calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrateOptions {
    /// Most object classes kept.
    pub max_classes: usize,
    /// Colour samples drawn from the surface (area-weighted).
    pub samples: usize,
    /// Clusters whose albedos are closer than this angle (degrees) and within an intensity
    /// ratio of 2 merge into one class.
    pub merge_deg: f32,
    /// Clusters covering less than this share of the surface are dropped.
    pub min_share: f32,
    /// The background (green screen) colour under full light, sRGB 8-bit.
    pub background: [u8; 3],
    /// Seed of the sampling and of k-means++.
    pub seed: u64,
}

impl Default for CalibrateOptions {
    fn default() -> Self {
        CalibrateOptions {
            max_classes: 8,
            samples: 20_000,
            merge_deg: 12.0,
            min_share: 0.005,
            background: crate::render::RenderOptions::default().background,
            seed: 0,
        }
    }
}

/// What calibration found besides the palette.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The palette.
    pub palette: Palette,
    /// Share of the samples (surface area or object pixels) per class.
    pub shares: Vec<f32>,
    /// Problems a user should know about (a class near the background colour, say).
    pub warnings: Vec<String>,
}

/// Weight of log intensity against direction (radians) in the clustering metric.
const LOG_I_WEIGHT: f32 = 0.15;

fn feature(p: [f32; 3]) -> [f32; 4] {
    let n = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt().max(1e-6);
    let i = ((p[0] + p[1] + p[2]) / 3.0).max(1e-4);
    [p[0] / n, p[1] / n, p[2] / n, LOG_I_WEIGHT * i.ln()]
}

fn dist2(a: &[f32; 4], b: &[f32; 4]) -> f32 {
    a.iter().zip(b).map(|(x, y)| (x - y) * (x - y)).sum()
}

/// Colour samples (linear RGB) of the mesh surface, area-weighted, from its texture or vertex
/// colours.
fn surface_colours(mesh: &Mesh, n: usize, seed: u64) -> Result<Vec<[f32; 3]>, VisionError> {
    let tex = mesh.texture.as_ref().zip(mesh.uvs.as_ref());
    if tex.is_none() && mesh.colours.is_none() {
        return Err(VisionError::Invalid(
            "the mesh has neither a texture with UVs nor vertex colours: give the palette by hand \
             or calibrate from a captured frame (--frame)"
                .into(),
        ));
    }
    let rp = mesh.render_positions();
    let mut cum = Vec::with_capacity(mesh.triangles.len());
    let mut total = 0f64;
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|v| rp[v as usize]);
        total += f64::from((b - a).cross(&(c - a)).norm() / 2.0);
        cum.push(total);
    }
    if total.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return Err(VisionError::Invalid("the mesh has no surface area".into()));
    }
    let mut rng = Rng::new(seed, 0);
    let mut out = Vec::with_capacity(n);
    for _ in 0..n {
        let x = rng.uniform() * total;
        let ti = cum
            .partition_point(|&c| c < x)
            .min(mesh.triangles.len() - 1);
        let t = mesh.triangles[ti].map(|v| v as usize);
        let (mut u, mut v) = (rng.uniform() as f32, rng.uniform() as f32);
        if u + v > 1.0 {
            (u, v) = (1.0 - u, 1.0 - v);
        }
        let bary = [1.0 - u - v, u, v];
        let srgb: [f32; 3] = if let Some((img, uv)) = tex {
            let uu: f32 = (0..3).map(|k| uv[t[k]][0] * bary[k]).sum();
            let vv: f32 = (0..3).map(|k| uv[t[k]][1] * bary[k]).sum();
            img.sample_bilinear(uu, vv)
        } else if let Some(c) = &mesh.colours {
            std::array::from_fn(|ch| (0..3).map(|k| c[t[k]][ch] * bary[k]).sum())
        } else {
            [0.5; 3]
        };
        out.push(linear(
            srgb.map(|c| (c * 255.0).round().clamp(0.0, 255.0) as u8),
        ));
    }
    Ok(out)
}

/// The palette of a prop from its texture or vertex colours.
pub fn calibrate_from_mesh(
    mesh: &Mesh,
    opt: &CalibrateOptions,
) -> Result<Calibration, VisionError> {
    let samples = surface_colours(mesh, opt.samples.clamp(100, 1_000_000), opt.seed)?;
    cluster(&samples, opt)
}

/// The palette of the object in one captured frame on the green screen. The object's pixels are
/// those of `mask` (non-zero) when given, else every pixel that the background class (of the
/// median colour of the frame's 4-pixel border) does not accept and that is not black.
pub fn calibrate_from_frame(
    rgb: &[u8],
    width: u32,
    height: u32,
    mask: Option<&[u8]>,
    opt: &CalibrateOptions,
) -> Result<Calibration, VisionError> {
    let (w, h) = (width as usize, height as usize);
    if w < 9 || h < 9 || rgb.len() != 3 * w * h {
        return Err(VisionError::Invalid(format!(
            "{} bytes are not a {width}x{height} RGB8 image (at least 9x9)",
            rgb.len()
        )));
    }
    if mask.is_some_and(|m| m.len() != w * h) {
        return Err(VisionError::Invalid(format!(
            "the mask has {} pixels, the frame {}",
            mask.map_or(0, |m| m.len()),
            w * h
        )));
    }
    let mut border: [Vec<u8>; 3] = Default::default();
    for y in 0..h {
        for x in 0..w {
            if x < 4 || y < 4 || x + 4 >= w || y + 4 >= h {
                for (k, b) in border.iter_mut().enumerate() {
                    b.push(rgb[3 * (y * w + x) + k]);
                }
            }
        }
    }
    let bg: [u8; 3] = std::array::from_fn(|k| {
        let b = &mut border[k];
        b.sort_unstable();
        b[b.len() / 2]
    });
    let bg_class = ColourClass::background(bg);
    let probe = Palette {
        background: bg_class.clone(),
        exclude: Vec::new(),
        classes: vec![ColourClass::around("probe", [128, 128, 128])],
        min_intensity: 0.004,
    };
    let mut samples = Vec::new();
    for i in 0..w * h {
        let c = [rgb[3 * i], rgb[3 * i + 1], rgb[3 * i + 2]];
        let object = match mask {
            Some(m) => m[i] != 0,
            None => {
                let p = linear(c);
                (p[0] + p[1] + p[2]) / 3.0 >= probe.min_intensity && !background_accepts(&probe, c)
            }
        };
        if object {
            samples.push(linear(c));
        }
    }
    if samples.len() < 50 {
        return Err(VisionError::Invalid(format!(
            "only {} object pixels in the frame: hold the object in view in front of the green \
             screen, or give a mask",
            samples.len()
        )));
    }
    // Subsample deterministically to the sample budget.
    let step = (samples.len() / opt.samples.max(100)).max(1);
    let samples: Vec<[f32; 3]> = samples.into_iter().step_by(step).collect();
    let opt = CalibrateOptions {
        background: bg,
        ..opt.clone()
    };
    cluster(&samples, &opt)
}

fn background_accepts(p: &Palette, c: [u8; 3]) -> bool {
    p.background.score(linear(c)).is_some()
}

fn cluster(samples: &[[f32; 3]], opt: &CalibrateOptions) -> Result<Calibration, VisionError> {
    if opt.max_classes == 0 || opt.max_classes > 254 {
        return Err(VisionError::Invalid(format!(
            "max_classes {} must be between 1 and 254",
            opt.max_classes
        )));
    }
    let samples: Vec<[f32; 3]> = samples
        .iter()
        .copied()
        .filter(|p| p.iter().all(|v| v.is_finite()) && (p[0] + p[1] + p[2]) > 1e-4)
        .collect();
    if samples.is_empty() {
        return Err(VisionError::Invalid(
            "no usable colour samples (all black)".into(),
        ));
    }
    let feats: Vec<[f32; 4]> = samples.iter().map(|&p| feature(p)).collect();
    let k = opt.max_classes.min(feats.len());
    // k-means++ initialisation.
    let mut rng = Rng::new(opt.seed, 1);
    let mut centres = vec![feats[rng.index(feats.len())]];
    let mut d2: Vec<f32> = feats.iter().map(|f| dist2(f, &centres[0])).collect();
    while centres.len() < k {
        let total: f64 = d2.iter().map(|&d| f64::from(d)).sum();
        if total <= 0.0 {
            break;
        }
        let mut x = rng.uniform() * total;
        let mut pick = feats.len() - 1;
        for (i, &d) in d2.iter().enumerate() {
            x -= f64::from(d);
            if x <= 0.0 {
                pick = i;
                break;
            }
        }
        centres.push(feats[pick]);
        for (d, f) in d2.iter_mut().zip(&feats) {
            *d = d.min(dist2(f, &feats[pick]));
        }
    }
    let mut assign = vec![0usize; feats.len()];
    for _ in 0..30 {
        let mut changed = false;
        for (a, f) in assign.iter_mut().zip(&feats) {
            let best = nearest(&centres, f);
            changed |= best != *a;
            *a = best;
        }
        let mut sum = vec![[0f64; 4]; centres.len()];
        let mut cnt = vec![0usize; centres.len()];
        for (&a, f) in assign.iter().zip(&feats) {
            for j in 0..4 {
                sum[a][j] += f64::from(f[j]);
            }
            cnt[a] += 1;
        }
        for (c, (s, &n)) in centres.iter_mut().zip(sum.iter().zip(&cnt)) {
            if n > 0 {
                *c = std::array::from_fn(|j| (s[j] / n as f64) as f32);
            }
        }
        if !changed {
            break;
        }
    }
    // Groups of samples per cluster: linear mean colour and count.
    let mut groups: Vec<Group> = (0..centres.len())
        .map(|_| Group {
            sum: [0.0; 3],
            n: 0,
        })
        .collect();
    for (&a, p) in assign.iter().zip(&samples) {
        for (s, &v) in groups[a].sum.iter_mut().zip(p) {
            *s += f64::from(v);
        }
        groups[a].n += 1;
    }
    groups.retain(|g| g.n > 0);
    // Merge near-identical clusters (k-means splits one colour's shading gradient).
    loop {
        let mut best: Option<(usize, usize, f32)> = None;
        for i in 0..groups.len() {
            for j in i + 1..groups.len() {
                let (a, b) = (groups[i].mean(), groups[j].mean());
                let ang = angle_deg(a, b);
                let (ia, ib) = (a.iter().sum::<f32>(), b.iter().sum::<f32>());
                let ratio = ia.max(ib) / ia.min(ib).max(1e-6);
                if ang < opt.merge_deg && ratio < 2.0 && best.is_none_or(|b| ang < b.2) {
                    best = Some((i, j, ang));
                }
            }
        }
        let Some((i, j, _)) = best else { break };
        let g = groups.remove(j);
        for c in 0..3 {
            groups[i].sum[c] += g.sum[c];
        }
        groups[i].n += g.n;
    }
    let total = samples.len() as f32;
    let min_n = (opt.min_share * total).ceil() as usize;
    groups.retain(|g| g.n >= min_n.max(1));
    groups.sort_by_key(|g| std::cmp::Reverse(g.n));
    // Drop small clusters that are mixtures of two others (texels filtered across a colour
    // boundary): as classes they would flicker between their neighbours under noise.
    let mut i = groups.len();
    while i > 0 {
        i -= 1;
        let share = groups[i].n as f32 / total;
        if share < 0.15 && groups.len() > 2 && is_mixture(&groups, i) {
            groups.remove(i);
        }
    }
    // Final assignment by albedo angle, to size the tolerances and shade ranges.
    let albedos: Vec<[f32; 3]> = groups.iter().map(Group::mean).collect();
    let mut angles: Vec<Vec<f32>> = vec![Vec::new(); groups.len()];
    let mut shades: Vec<Vec<f32>> = vec![Vec::new(); groups.len()];
    for p in &samples {
        let f = feature(*p);
        let af: Vec<[f32; 4]> = albedos.iter().map(|&a| feature(a)).collect();
        let g = nearest(&af, &f);
        let a = albedos[g];
        angles[g].push(angle_deg(*p, a));
        let aa: f32 = a.iter().map(|v| v * v).sum();
        shades[g].push(p.iter().zip(&a).map(|(x, y)| x * y).sum::<f32>() / aa.max(1e-9));
    }
    let background = ColourClass::background(opt.background);
    let bg_lin = linear(opt.background);
    let mut classes = Vec::new();
    let mut shares = Vec::new();
    let mut warnings = Vec::new();
    for (i, g) in groups.iter().enumerate() {
        let lin = albedos[i];
        // Albedo at full light: the brightest 'typical' shade is 1.
        let t_hi = percentile(&mut shades[i], 0.9).max(1e-3);
        let albedo_lin = lin.map(|v| (v * t_hi).min(1.0));
        let albedo = albedo_lin.map(|v| (linear_to_srgb(v) * 255.0).round() as u8);
        let albedo = if albedo == [0, 0, 0] {
            [8, 8, 8]
        } else {
            albedo
        };
        let tol = (percentile(&mut angles[i], 0.95) + 12.0).clamp(22.0, 32.0);
        let name = colour_name(albedo);
        let ang_bg = angle_deg(albedo_lin, bg_lin);
        if ang_bg < tol + background.tolerance_deg {
            warnings.push(format!(
                "class {} ({name}) is {ang_bg:.0} deg from the background colour: parts of that \
                 colour may be lost to the green screen; use a background of another colour",
                i + 1
            ));
        }
        classes.push(ColourClass {
            name: format!("{} {name}", i + 1),
            albedo,
            tolerance_deg: tol,
            shade: [0.12, 2.0],
            paint: visible_paint(albedo),
        });
        shares.push(g.n as f32 / total);
    }
    // Skin is excluded unless the object has a skin-like colour of its own.
    let skin = ColourClass::skin();
    let skin_lin = linear(skin.albedo);
    let mut exclude = vec![skin.clone()];
    for c in &classes {
        let a = angle_deg(linear(c.albedo), skin_lin);
        if a < skin.tolerance_deg + 2.0 {
            warnings.push(format!(
                "class '{}' is skin-coloured ({a:.0} deg from skin): hands holding the object \
                 will be taken for it",
                c.name
            ));
            exclude.clear();
        }
    }
    let palette = Palette {
        background,
        exclude,
        classes,
        min_intensity: 0.004,
    };
    palette.validate().map_err(VisionError::Palette)?;
    Ok(Calibration {
        palette,
        shares,
        warnings,
    })
}

struct Group {
    sum: [f64; 3],
    n: usize,
}

impl Group {
    fn mean(&self) -> [f32; 3] {
        self.sum.map(|s| (s / self.n.max(1) as f64) as f32)
    }
}

/// True when the mean of `groups[i]` is `t m_a + (1 - t) m_b` for two other groups, `t` in
/// `[0.15, 0.85]`, within 4% of its norm.
fn is_mixture(groups: &[Group], i: usize) -> bool {
    let c = groups[i].mean();
    let norm = c.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
    for a in 0..groups.len() {
        for b in a + 1..groups.len() {
            if a == i || b == i {
                continue;
            }
            let (ma, mb) = (groups[a].mean(), groups[b].mean());
            let d: [f32; 3] = std::array::from_fn(|k| ma[k] - mb[k]);
            let dd: f32 = d.iter().map(|v| v * v).sum();
            if dd <= 1e-9 {
                continue;
            }
            let t = (0..3).map(|k| (c[k] - mb[k]) * d[k]).sum::<f32>() / dd;
            if !(0.15..=0.85).contains(&t) {
                continue;
            }
            let r: f32 = (0..3)
                .map(|k| (c[k] - mb[k] - t * d[k]).powi(2))
                .sum::<f32>()
                .sqrt();
            if r <= 0.04 * norm {
                return true;
            }
        }
    }
    false
}

fn nearest(centres: &[[f32; 4]], f: &[f32; 4]) -> usize {
    let mut best = (0, f32::INFINITY);
    for (i, c) in centres.iter().enumerate() {
        let d = dist2(c, f);
        if d < best.1 {
            best = (i, d);
        }
    }
    best.0
}

fn percentile(v: &mut [f32], q: f32) -> f32 {
    crate::stats::quantile(v, f64::from(q)).unwrap_or(0.0)
}

/// A plain English name of an sRGB colour (for palettes and swatches).
pub fn colour_name(c: [u8; 3]) -> &'static str {
    let [r, g, b] = c.map(|v| f32::from(v) / 255.0);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let s = if max > 0.0 { (max - min) / max } else { 0.0 };
    if s < 0.2 {
        return if max > 0.75 {
            "white"
        } else if max > 0.3 {
            "grey"
        } else {
            "black"
        };
    }
    let d = max - min;
    let h = if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    match h {
        h if h < 15.0 => "red",
        h if h < 45.0 => {
            if max < 0.65 {
                "brown"
            } else {
                "orange"
            }
        }
        h if h < 70.0 => "yellow",
        h if h < 160.0 => "green",
        h if h < 200.0 => "cyan",
        h if h < 260.0 => "blue",
        h if h < 300.0 => "purple",
        h if h < 340.0 => "pink",
        _ => "red",
    }
}

/// A swatch image of a palette: one 64-pixel column per class (background first), the top half
/// the albedo, the bottom half the paint.
pub fn swatch(p: &Palette) -> RgbImage {
    let n = p.classes.len() as u32 + 1;
    RgbImage::from_fn(64 * n, 128, |x, y| {
        let i = (x / 64) as usize;
        let c = if i == 0 {
            &p.background
        } else {
            &p.classes[i - 1]
        };
        let edge = x % 64 < 2;
        if edge {
            image::Rgb([255, 255, 255])
        } else if y < 64 {
            image::Rgb(c.albedo)
        } else {
            image::Rgb(c.paint)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn demo_sponge_calibrates_to_its_four_paints() {
        let m = crate::mesh::demo::DemoObject::Sponge.mesh();
        let cal = calibrate_from_mesh(&m, &CalibrateOptions::default()).unwrap();
        assert_eq!(cal.palette.classes.len(), 4, "{:#?}", cal.palette.classes);
        for &c in &crate::mesh::demo::PALETTE {
            let lin = linear(c);
            assert!(
                cal.palette
                    .classes
                    .iter()
                    .any(|k| angle_deg(linear(k.albedo), lin) < 2.0),
                "{c:?} not found"
            );
        }
        assert!(cal.warnings.is_empty(), "{:?}", cal.warnings);
        assert!((cal.shares.iter().sum::<f32>() - 1.0).abs() < 1e-3);
    }

    #[test]
    fn a_mesh_without_colours_is_refused() {
        let mut m = crate::mesh::demo::DemoObject::Box.mesh();
        m.colours = None;
        m.texture = None;
        assert!(calibrate_from_mesh(&m, &CalibrateOptions::default()).is_err());
        assert!(calibrate_from_frame(&[0; 27], 3, 3, None, &CalibrateOptions::default()).is_err());
    }

    #[test]
    fn names() {
        assert_eq!(colour_name([240, 240, 240]), "white");
        assert_eq!(colour_name([30, 80, 220]), "blue");
        assert_eq!(colour_name([210, 30, 35]), "red");
        assert_eq!(colour_name([240, 200, 20]), "yellow");
        assert_eq!(colour_name([40, 170, 60]), "green");
    }
}
