//! Scenes of the synthetic source: `studio`, the prop alone in front of a green wall at 1.5 m
//! (the paper's set-up), and `room`, the prop held in a lived-in room as a user films it.
//!
//! The room ([`Room`]), all seeded, camera fixed (a D435 on a stand or a desk):
//! - **Background**: a textured back wall at 2.6-3.0 m turned by up to 15 deg, a floor plane
//!   1.0-1.6 m below the camera's axis (planks), a side wall, and ten cluttered fronto-parallel
//!   boxes and panels at 0.8-2.4 m, 8-45 cm across. Three of them take the prop's own colours
//!   (the palette's albedos), the rest household colours (mid-grey, white, near-black, beige,
//!   dull red, wood); one is a near thing at 0.8-1.0 m. Surfaces carry value-noise texture
//!   (5 cm and 1 cm cells, +-15% albedo) and a fixed shading factor of 0.45-1.0.
//! - **Hands**: one hand on every sequence, a second on half of them
//!   ([`crate::dataset::augment::Hand`], the dataset's occluder): skin tones from light to dark,
//!   palm beside the prop, fingers across it covering 10-40% of its visible pixels (the
//!   figure is measured per frame: [`RoomFrameStats::hand_cover`]), 15-35 mm nearer than the
//!   prop's nearest point, in depth too; the grip sways by +-0.3 rad. Thin fingers over a
//!   saturated prop take its hue after the JPEG's chroma subsampling, so colour alone does not
//!   exclude them: the tracker's occlusion test does ([`crate::track`]).
//! - **Light**: a key light whose direction circles at 35 deg from the view axis (0.3 rad/s),
//!   a colour cast of 3,200-7,500 K for the whole sequence, the camera's auto-exposure drifting
//!   by +-25% (periods of 9-15 s) and its white balance by +-5% per channel, and Blinn-Phong
//!   highlights on the prop (strength 0.1-0.25, exponent 24).
//! - **Camera**: motion blur along the prop's image motion over a 20 ms exposure (0.6 of a
//!   frame at 30 fps), row noise (rolling-shutter banding, 1.2 levels s.d. per row) and shot
//!   noise (2 levels s.d. at mid grey, growing with the square root of the level), then a JPEG
//!   round trip at quality 80 (a webcam-grade stream).
//! - **Depth** ([`d435_depth`]), after Intel's D435 depth-quality figures (RMS error
//!   `z^2 * subpixel / (f * B)` with subpixel 0.08, baseline 50 mm; invalid bands beside near
//!   edges; fill rate falling on dark surfaces): IR shadow on the left of every near edge,
//!   `f B (1/z_near - 1/z_far)` pixels wide (about 50 px for the prop at 0.5 m before the wall);
//!   flying pixels at depth edges (half of the edge pixels take a depth between the two sides);
//!   holes (2% everywhere, up to 65% on dark pixels, 60% on saturated highlights, and blobs of
//!   about 10 px over 1.5% of the image); noise of s.d. [`super::synthetic::depth_sigma_mm`]
//!   (`1 + 2 z^2` mm, at least Intel's RMS figure), four fifths of it spatially correlated over
//!   8 px; 1 mm quantisation.
//!
//! The trajectory of a room sequence is the studio one with a wider sideways sweep, so the prop
//! is half out of view at its extremes ([`super::synthetic::Trajectory`]).
//!
//! Threading: a [`Room`] is immutable after [`Room::new`] and `Sync`; composing a frame runs on
//! the caller's thread.

use super::CaptureError;
use crate::camera::Intrinsics;
use crate::dataset::augment::{kelvin_to_linear_gain, Hand};
use crate::math::{Vec2, Vec3};
use crate::render::{decode_srgb8, encode_srgb8, Frame, RenderOptions};
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// Where the synthetic prop is filmed. Written as `studio`, `room` or `wall:COLOUR` (COLOUR:
/// `grey`, `white`, `black`, `beige`, or `RRGGBB` in hex).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(into = "String", try_from = "String")]
pub enum Scene {
    /// The prop alone before a flat green wall at 1.5 m, constant light, independent depth noise.
    #[default]
    Studio,
    /// The prop held in a cluttered room under changing light, with D435 artefacts (module doc).
    Room,
    /// The studio with a plain wall of another colour (sRGB) in place of the green one.
    Wall([u8; 3]),
}

/// The named plain walls of [`Scene::Wall`].
pub const WALLS: [(&str, [u8; 3]); 4] = [
    ("grey", [128, 128, 128]),
    ("white", [235, 235, 232]),
    ("black", [22, 22, 24]),
    ("beige", [222, 204, 172]),
];

impl std::str::FromStr for Scene {
    type Err = CaptureError;
    fn from_str(s: &str) -> Result<Scene, CaptureError> {
        let bad = || {
            CaptureError::Invalid(format!(
                "unknown scene '{s}': use studio, room or wall:COLOUR (grey, white, black, beige \
                 or RRGGBB hex)"
            ))
        };
        match s {
            "studio" => Ok(Scene::Studio),
            "room" => Ok(Scene::Room),
            _ => {
                let c = s.strip_prefix("wall:").ok_or_else(bad)?;
                if let Some((_, rgb)) = WALLS.iter().find(|(n, _)| *n == c) {
                    return Ok(Scene::Wall(*rgb));
                }
                if c.len() != 6 || !c.is_ascii() {
                    return Err(bad());
                }
                let byte = |i: usize| u8::from_str_radix(&c[i..i + 2], 16).map_err(|_| bad());
                Ok(Scene::Wall([byte(0)?, byte(2)?, byte(4)?]))
            }
        }
    }
}

impl std::fmt::Display for Scene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scene::Studio => f.write_str("studio"),
            Scene::Room => f.write_str("room"),
            Scene::Wall(c) => match WALLS.iter().find(|(_, rgb)| rgb == c) {
                Some((n, _)) => write!(f, "wall:{n}"),
                None => write!(f, "wall:{:02x}{:02x}{:02x}", c[0], c[1], c[2]),
            },
        }
    }
}

impl From<Scene> for String {
    fn from(s: Scene) -> String {
        s.to_string()
    }
}

impl TryFrom<String> for Scene {
    type Error = CaptureError;
    fn try_from(s: String) -> Result<Scene, CaptureError> {
        s.parse()
    }
}

/// D435 stereo baseline, metres.
const BASELINE_M: f32 = 0.05;
/// Camera exposure as a fraction of the frame interval (motion blur length).
const EXPOSURE_FRACTION: f32 = 0.6;
/// Palm (and finger) size factor of each hand when two hold the prop.
const TWO_HAND_SCALE: f32 = 0.6;
/// JPEG quality of the colour stream.
const JPEG_QUALITY: u8 = 80;

/// A rectangle in the room: a plane through `origin` with normal `normal`, bounded along `u`
/// and `v` by half sizes (infinite when `None`).
#[derive(Debug, Clone)]
struct Surface {
    origin: Vec3,
    normal: Vec3,
    u: Vec3,
    v: Vec3,
    half: Option<[f32; 2]>,
    albedo: [f32; 3],
    shade: f32,
    /// Plank stripes along `u` (floors, shelves): stripe width, metres.
    stripes: Option<f32>,
    seed: u64,
}

impl Surface {
    /// Distance along the ray `d` (with `d.z = 1`, so it is the depth) and the surface point's
    /// plane coordinates, when the ray hits.
    fn hit(&self, d: &Vec3) -> Option<(f32, [f32; 2])> {
        let den = d.dot(&self.normal);
        if den.abs() < 1e-6 {
            return None;
        }
        let t = self.origin.dot(&self.normal) / den;
        if t <= 0.05 {
            return None;
        }
        let p = d * t - self.origin;
        let (a, b) = (p.dot(&self.u), p.dot(&self.v));
        match self.half {
            Some([hu, hv]) if a.abs() > hu || b.abs() > hv => None,
            _ => Some((t, [a, b])),
        }
    }

    /// The linear radiance at plane coordinates `c` under the room's white light.
    fn radiance(&self, c: [f32; 2]) -> [f32; 3] {
        let mut g = 1.0
            + 0.10 * value_noise(c[0] / 0.05, c[1] / 0.05, self.seed)
            + 0.05 * value_noise(c[0] / 0.01, c[1] / 0.01, self.seed ^ 0x9e37);
        if let Some(w) = self.stripes {
            let k = (c[1] / w).floor();
            g *= 0.85 + 0.15 * hash01(k as i64, 7, self.seed);
        }
        self.albedo.map(|a| (a * g * self.shade).clamp(0.0, 1.0))
    }
}

/// One step of xorshift64 (13, 7, 17): the per-pixel random stream of the camera and depth
/// models (a full RNG draw per pixel would cost more than the rest of the model).
fn xorshift(x: &mut u64) {
    *x ^= *x << 13;
    *x ^= *x >> 7;
    *x ^= *x << 17;
}

/// Smooth noise in [-1, 1]: bilinear interpolation of hashed lattice values.
fn value_noise(x: f32, y: f32, seed: u64) -> f32 {
    let (x0, y0) = (x.floor(), y.floor());
    let (tx, ty) = (x - x0, y - y0);
    let (ix, iy) = (x0 as i64, y0 as i64);
    let h = |a: i64, b: i64| 2.0 * hash01(a, b, seed) - 1.0;
    let top = h(ix, iy) + (h(ix + 1, iy) - h(ix, iy)) * tx;
    let bot = h(ix, iy + 1) + (h(ix + 1, iy + 1) - h(ix, iy + 1)) * tx;
    top + (bot - top) * ty
}

/// A hash of a lattice point to [0, 1).
fn hash01(a: i64, b: i64, seed: u64) -> f32 {
    let mut x = (a as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15)
        ^ (b as u64).wrapping_mul(0xc2b2_ae3d_27d4_eb4f)
        ^ seed.wrapping_mul(0x1656_67b1_9e37_79f9);
    x ^= x >> 33;
    x = x.wrapping_mul(0xff51_afd7_ed55_8ccd);
    x ^= x >> 33;
    (x >> 40) as f32 / (1u64 << 24) as f32
}

/// One hand of a room sequence: the grip, and how it sways.
#[derive(Debug, Clone, Copy)]
struct HandTrack {
    hand: Hand,
    sway_phase: f32,
    sway_hz: f32,
}

/// The room's light and the camera's gains at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoomLight {
    /// Direction towards the key light, camera frame.
    pub light: Vec3,
    /// Colour of the light (the cast), linear RGB gains.
    pub cast: [f32; 3],
    /// The camera's exposure gain.
    pub exposure: f32,
    /// The camera's white-balance gains, linear RGB.
    pub white_balance: [f32; 3],
    /// Highlight strength on the prop.
    pub specular: f32,
}

/// One prop of a room frame ([`Room::compose`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// Which prop of the scene (0: the first, held by all of the room's hands).
    pub prop: usize,
    /// Inclusive box `[x0, y0, x1, y1]` of its visible pixels.
    pub bbox: [usize; 4],
    /// Its visible pixels.
    pub pixels: usize,
    /// Its image motion over one frame, pixels.
    pub motion_px: Vec2,
}

/// What the room did to one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RoomFrameStats {
    /// Fraction of the props' rendered pixels the hands cover.
    pub hand_cover: f32,
    /// Motion blur length, pixels (the longest of the props').
    pub blur_px: f32,
    /// Props in view with a hand drawn on them (in front of some of their pixels or not).
    pub props_held: usize,
}

/// A seeded room (module doc). Immutable, `Sync`.
#[derive(Debug, Clone)]
pub struct Room {
    camera: Intrinsics,
    /// The room's linear radiance per pixel under white light (before the cast and gains).
    radiance: Vec<[f32; 3]>,
    /// The room's true depth per pixel, millimetres.
    depth_mm: Vec<u16>,
    hands: Vec<HandTrack>,
    cast: [f32; 3],
    specular: f32,
    phases: [f32; 6],
    periods: [f32; 2],
}

/// Household colours of the clutter, sRGB: mid-grey, white, near-black, beige, dull red, wood.
const HOUSEHOLD: [[u8; 3]; 6] = [
    [128, 128, 128],
    [232, 232, 228],
    [28, 28, 30],
    [222, 204, 172],
    [140, 52, 48],
    [150, 105, 70],
];

impl Room {
    /// A room seen by `camera`, with clutter in `prop_colours` (sRGB albedos of the prop's
    /// palette classes) among household colours; everything drawn from `seed`.
    pub fn new(camera: &Intrinsics, prop_colours: &[[u8; 3]], seed: u64) -> Room {
        let mut rng = Rng::new(seed, 0x726f_6f6d);
        let lin = |c: [u8; 3]| c.map(decode_srgb8);
        let mut surfaces = Vec::new();
        // Back wall, turned about the vertical axis.
        let yaw = rng.range(-0.26, 0.26);
        let wall_z = rng.range(2.6, 3.0);
        let wall_colour = HOUSEHOLD[[0usize, 1, 3][rng.index(3)]];
        surfaces.push(Surface {
            origin: Vec3::new(0.0, 0.0, wall_z),
            normal: Vec3::new(yaw.sin(), 0.0, -yaw.cos()),
            u: Vec3::new(yaw.cos(), 0.0, yaw.sin()),
            v: Vec3::y(),
            half: None,
            albedo: lin(wall_colour),
            shade: rng.range(0.7, 0.9),
            stripes: None,
            seed: rng.next_u64(),
        });
        // Side wall on one side.
        let side = if rng.chance(0.5) { -1.0 } else { 1.0 };
        surfaces.push(Surface {
            origin: Vec3::new(side * rng.range(1.2, 1.6), 0.0, 2.0),
            normal: Vec3::new(-side, 0.0, 0.0),
            u: Vec3::z(),
            v: Vec3::y(),
            half: None,
            albedo: lin(HOUSEHOLD[rng.index(HOUSEHOLD.len())]),
            shade: rng.range(0.45, 0.7),
            stripes: None,
            seed: rng.next_u64(),
        });
        // Floor (OpenCV: y points down).
        surfaces.push(Surface {
            origin: Vec3::new(0.0, rng.range(1.0, 1.6), 0.0),
            normal: Vec3::new(0.0, -1.0, 0.0),
            u: Vec3::x(),
            v: Vec3::z(),
            half: None,
            albedo: lin(HOUSEHOLD[5]),
            shade: rng.range(0.6, 0.85),
            stripes: Some(0.15),
            seed: rng.next_u64(),
        });
        // Clutter: boxes, books, panels; three in the prop's colours, one near thing.
        for i in 0..10 {
            let z = if i == 0 {
                rng.range(0.8, 1.0)
            } else {
                rng.range(0.9, 2.4)
            };
            let (hw, hh) = (rng.range(0.04, 0.22), rng.range(0.04, 0.22));
            // Anywhere in the view at that depth.
            let u = rng.range(0.0, camera.width as f32);
            let v = rng.range(0.0, camera.height as f32);
            let centre = Vec3::new(
                (u - camera.cx) * z / camera.fx,
                (v - camera.cy) * z / camera.fy,
                z,
            );
            let colour = if (1..=3).contains(&i) && !prop_colours.is_empty() {
                prop_colours[rng.index(prop_colours.len())]
            } else {
                HOUSEHOLD[rng.index(HOUSEHOLD.len())]
            };
            surfaces.push(Surface {
                origin: centre,
                normal: -Vec3::z(),
                u: Vec3::x(),
                v: Vec3::y(),
                half: Some([hw, hh]),
                albedo: lin(colour),
                shade: rng.range(0.55, 1.0),
                stripes: rng.chance(0.3).then_some(0.03),
                seed: rng.next_u64(),
            });
        }
        let (w, h) = (camera.width as usize, camera.height as usize);
        let mut radiance = vec![[0.0f32; 3]; w * h];
        let mut depth_mm = vec![0u16; w * h];
        for y in 0..h {
            for x in 0..w {
                let d = Vec3::new(
                    (x as f32 - camera.cx) / camera.fx,
                    (y as f32 - camera.cy) / camera.fy,
                    1.0,
                );
                let best = surfaces
                    .iter()
                    .filter_map(|s| s.hit(&d).map(|(t, c)| (t, c, s)))
                    .min_by(|a, b| a.0.total_cmp(&b.0));
                if let Some((t, c, s)) = best {
                    radiance[y * w + x] = s.radiance(c);
                    depth_mm[y * w + x] = (t * 1000.0).round().clamp(1.0, 65535.0) as u16;
                }
            }
        }
        let mut hands = vec![HandTrack {
            hand: grip(&mut rng),
            sway_phase: rng.range(0.0, std::f32::consts::TAU),
            sway_hz: rng.range(0.1, 0.3),
        }];
        if rng.chance(0.5) {
            // Two hands share the 10-40%: each grips with smaller fingers over the prop.
            hands[0].hand.size *= TWO_HAND_SCALE;
            let mut second = grip(&mut rng);
            second.size *= TWO_HAND_SCALE;
            // The other hand holds the opposite side.
            second.angle = hands[0].hand.angle + std::f32::consts::PI + rng.range(-0.5, 0.5);
            hands.push(HandTrack {
                hand: second,
                sway_phase: rng.range(0.0, std::f32::consts::TAU),
                sway_hz: rng.range(0.1, 0.3),
            });
        }
        let cast = kelvin_to_linear_gain(rng.range(3200.0, 7500.0));
        let specular = rng.range(0.1, 0.25);
        let phases = std::array::from_fn(|_| rng.range(0.0, std::f32::consts::TAU));
        let periods = [rng.range(9.0, 15.0), rng.range(9.0, 15.0)];
        Room {
            camera: *camera,
            radiance,
            depth_mm,
            hands,
            cast,
            specular,
            phases,
            periods,
        }
    }

    /// Hands holding the prop in this room (1 or 2).
    pub fn hands(&self) -> usize {
        self.hands.len()
    }

    /// The light and the camera's gains at time `t` seconds.
    pub fn light_at(&self, t: f32) -> RoomLight {
        let tau = std::f32::consts::TAU;
        let ph = &self.phases;
        let (a, phi) = (35f32.to_radians(), 0.3 * t + ph[0]);
        let light = Vec3::new(a.sin() * phi.cos(), a.sin() * phi.sin(), -a.cos());
        let exposure = 1.0 + 0.25 * (tau * t / self.periods[0] + ph[1]).sin();
        let white_balance =
            std::array::from_fn(|k| 1.0 + 0.05 * (tau * t / self.periods[1] + ph[2 + k]).sin());
        RoomLight {
            light,
            cast: self.cast,
            exposure,
            white_balance,
            specular: self.specular,
        }
    }

    /// How to render the prop at time `t`: the key light, its cast and the highlights.
    pub fn render_options(&self, t: f32) -> RenderOptions {
        let l = self.light_at(t);
        RenderOptions {
            light: l.light,
            ambient: 0.3,
            diffuse: 0.7,
            light_colour: l.cast,
            specular: l.specular,
            shininess: 24.0,
            ..RenderOptions::default()
        }
    }

    /// Turns `frame` (the props rendered with [`Room::render_options`] at time `t` and
    /// composited by depth: colour, mask and depth) into what the D435 delivers: the room
    /// behind, the hands, the camera's gains, motion blur, sensor noise, JPEG; returns the
    /// colour image and the D435 depth (u16 mm) with its artefacts. `held` gives each prop's
    /// visible box and image motion over one frame, pixels ([`held_props`]): the first prop is
    /// held by all of the room's hands, each other prop by one of them (prop `k` by hand
    /// `k mod hands`, its sway out of phase), and each prop's box is blurred along its own
    /// motion. The stats are over all props: the hidden share of their pixels, the longest
    /// blur. Deterministic in `rng`'s state.
    pub fn compose(
        &self,
        frame: &mut Frame,
        t: f32,
        held: &[Held],
        rng: &mut Rng,
    ) -> Result<(Vec<u8>, Vec<u16>, RoomFrameStats), CaptureError> {
        let (w, h) = (frame.width as usize, frame.height as usize);
        if w != self.camera.width as usize || h != self.camera.height as usize {
            return Err(CaptureError::Invalid(format!(
                "a {w}x{h} frame for a room seen at {}x{}",
                self.camera.width, self.camera.height
            )));
        }
        if let Some(b) = held.iter().find(|p| p.bbox[2] >= w || p.bbox[3] >= h) {
            return Err(CaptureError::Invalid(format!(
                "a prop's box {:?} outside the {w}x{h} frame",
                b.bbox
            )));
        }
        let light = self.light_at(t);
        self.fill_background(frame, &light);
        let mut stats = RoomFrameStats::default();
        let mut hidden = 0;
        for p in held {
            hidden += self.draw_hands(frame, p.bbox, t, p.prop);
            stats.props_held += usize::from(!self.hands.is_empty());
            let blur = p.motion_px * EXPOSURE_FRACTION;
            stats.blur_px = stats.blur_px.max(blur.norm());
            motion_blur(frame, p.bbox, blur);
        }
        let object_px: usize = held.iter().map(|p| p.pixels).sum();
        if !held.is_empty() {
            stats.hand_cover = hidden as f32 / object_px.max(1) as f32;
        }
        camera_gains(&mut frame.rgb, &light);
        sensor_noise(&mut frame.rgb, w, rng);
        let depth = d435_depth(&frame.depth, &frame.rgb, &self.camera, rng);
        let rgb = jpeg_round_trip(&frame.rgb, frame.width, frame.height)?;
        Ok((rgb, depth, stats))
    }

    /// The room behind the prop: where the mask is 0, the room's colour under the cast light
    /// and its depth.
    fn fill_background(&self, frame: &mut Frame, light: &RoomLight) {
        for (i, &m) in frame.mask.iter().enumerate() {
            if m != 0 {
                continue;
            }
            let r = self.radiance[i];
            for ((o, v), c) in frame.rgb[3 * i..3 * i + 3]
                .iter_mut()
                .zip(r)
                .zip(light.cast)
            {
                *o = encode_srgb8(v * c);
            }
            frame.depth[i] = self.depth_mm[i];
        }
    }

    /// The hands over prop `prop`'s box `obj` at time `t` (all of them for the first prop, one
    /// for each other); returns the prop pixels hidden.
    fn draw_hands(&self, frame: &mut Frame, obj: [usize; 4], t: f32, prop: usize) -> usize {
        let roi = [0, 0, frame.width as usize - 1, frame.height as usize - 1];
        let n = self.hands.len().max(1);
        self.hands
            .iter()
            .enumerate()
            .filter(|&(i, _)| prop == 0 || i == prop % n)
            .map(|(_, ht)| {
                let phase = ht.sway_phase + prop as f32;
                let sway = 0.3 * (std::f32::consts::TAU * ht.sway_hz * t + phase).sin();
                Hand {
                    angle: ht.hand.angle + sway,
                    ..ht.hand
                }
                .draw(frame, obj, roi)
            })
            .sum()
    }
}

/// A hand gripping the prop from one side: the palm beside it (its centre 1.0-1.4 radii plus a
/// palm radius from the prop's centre), palm radius 0.25-0.4 of the prop's, the four fingers
/// across its front ending a little past its centre (10-40% of its pixels: the figure is
/// measured per frame), 15-35 mm in front of its nearest point.
fn grip(rng: &mut Rng) -> Hand {
    let size = rng.range(0.25, 0.4);
    let mut hand = Hand::random(rng, size);
    hand.reach = rng.range(1.0, 1.4);
    hand.gap_mm = 15 + rng.index(20) as u16;
    hand
}

/// The props of a composited room frame: `owner` holds `k + 1` where prop `k` is the visible
/// surface (0: none; row width `w`), `motions[k]` prop `k`'s image motion. Props with no
/// visible pixel are left out.
pub fn held_props(owner: &[u8], w: usize, motions: &[Vec2]) -> Vec<Held> {
    let n = motions.len();
    let mut boxes = vec![[usize::MAX, usize::MAX, 0, 0]; n];
    let mut pixels = vec![0usize; n];
    for (y, row) in owner.chunks_exact(w.max(1)).enumerate() {
        for (x, &o) in row.iter().enumerate() {
            let Some(k) = (o as usize).checked_sub(1).filter(|&k| k < n) else {
                continue;
            };
            let b = &mut boxes[k];
            *b = [b[0].min(x), b[1].min(y), b[2].max(x), b[3].max(y)];
            pixels[k] += 1;
        }
    }
    (0..n)
        .filter(|&k| pixels[k] > 0)
        .map(|k| Held {
            prop: k,
            bbox: boxes[k],
            pixels: pixels[k],
            motion_px: motions[k],
        })
        .collect()
}

/// Averages the region around `obj` (grown by the blur and a hand's reach) along `blur`
/// pixels: the image motion during the exposure.
fn motion_blur(frame: &mut Frame, obj: [usize; 4], blur: Vec2) {
    let len = blur.norm();
    if len < 0.5 {
        return;
    }
    let (w, h) = (frame.width as usize, frame.height as usize);
    let steps = (len.ceil() as usize + 1).min(24);
    let grow = ((obj[2] - obj[0]).max(obj[3] - obj[1]) / 2) + len.ceil() as usize + 2;
    let x0 = obj[0].saturating_sub(grow);
    let y0 = obj[1].saturating_sub(grow);
    let x1 = (obj[2] + grow).min(w - 1);
    let y1 = (obj[3] + grow).min(h - 1);
    let src = frame.rgb.clone();
    for y in y0..=y1 {
        for x in x0..=x1 {
            let mut acc = [0f32; 3];
            for s in 0..steps {
                let f = s as f32 / (steps - 1) as f32 - 0.5;
                let sx = (x as f32 + f * blur.x).round().clamp(0.0, (w - 1) as f32) as usize;
                let sy = (y as f32 + f * blur.y).round().clamp(0.0, (h - 1) as f32) as usize;
                let p = &src[3 * (sy * w + sx)..3 * (sy * w + sx) + 3];
                for (a, &c) in acc.iter_mut().zip(p) {
                    *a += decode_srgb8(c);
                }
            }
            let out = &mut frame.rgb[3 * (y * w + x)..3 * (y * w + x) + 3];
            for (o, a) in out.iter_mut().zip(acc) {
                *o = encode_srgb8(a / steps as f32);
            }
        }
    }
}

/// The camera's exposure and white balance, per channel in linear light.
fn camera_gains(rgb: &mut [u8], light: &RoomLight) {
    let tables: [[u8; 256]; 3] = std::array::from_fn(|c| {
        std::array::from_fn(|v| {
            encode_srgb8(decode_srgb8(v as u8) * light.exposure * light.white_balance[c])
        })
    });
    for px in rgb.chunks_exact_mut(3) {
        for c in 0..3 {
            px[c] = tables[c][px[c] as usize];
        }
    }
}

/// Row banding (a rolling-shutter sensor's row noise) and shot noise.
fn sensor_noise(rgb: &mut [u8], w: usize, rng: &mut Rng) {
    for row in rgb.chunks_exact_mut(3 * w) {
        let offset = 1.2 * rng.normal();
        let mut x = rng.next_u64() | 1;
        for c in row.iter_mut() {
            xorshift(&mut x);
            // Sum of four uniforms: a cheap near-normal of unit s.d.
            let u = ((x & 0xffff) + ((x >> 16) & 0xffff) + ((x >> 32) & 0xffff) + (x >> 48)) as f32
                / 65536.0;
            let n = (u - 2.0) * 3.0f32.sqrt();
            let sd = 2.0 * (f32::from(*c).max(4.0) / 128.0).sqrt();
            *c = (f32::from(*c) + offset + sd * n).round().clamp(0.0, 255.0) as u8;
        }
    }
}

/// Encodes RGB8 as JPEG at [`JPEG_QUALITY`] and decodes it again.
fn jpeg_round_trip(rgb: &[u8], w: u32, h: u32) -> Result<Vec<u8>, CaptureError> {
    let fail = |e: &dyn std::fmt::Display| CaptureError::Invalid(format!("JPEG stream: {e}"));
    let mut buf = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut buf, JPEG_QUALITY)
        .encode(rgb, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| fail(&e))?;
    let img = image::load_from_memory_with_format(&buf, image::ImageFormat::Jpeg)
        .map_err(|e| fail(&e))?
        .to_rgb8();
    if img.width() != w || img.height() != h {
        return Err(fail(&"the decoded size differs"));
    }
    Ok(img.into_raw())
}

/// The D435's depth of a scene whose true depth is `truth` (u16 mm, every pixel) and whose
/// colour is `rgb` (module doc): IR shadows, flying pixels, holes, correlated noise, 1 mm
/// steps. Deterministic in `rng`'s state.
pub fn d435_depth(truth: &[u16], rgb: &[u8], camera: &Intrinsics, rng: &mut Rng) -> Vec<u16> {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut z: Vec<f32> = truth.iter().map(|&d| f32::from(d)).collect();
    ir_shadow(&mut z, w, camera.fx * BASELINE_M * 1000.0);
    flying_pixels(&mut z, truth, w, h, rng);
    let field_seed = rng.next_u64();
    let mut x = rng.next_u64() | 1;
    let blob_seed = rng.next_u64();
    let mut out = vec![0u16; w * h];
    for (i, o) in out.iter_mut().enumerate() {
        xorshift(&mut x);
        let zi = z[i];
        if zi <= 0.0 {
            continue;
        }
        let (px, py) = ((i % w) as f32, (i / w) as f32);
        let p = &rgb[3 * i..3 * i + 3];
        let lum = p.iter().map(|&c| decode_srgb8(c)).sum::<f32>() / 3.0;
        let saturated = p.iter().all(|&c| c >= 250);
        let p_hole =
            0.02 + 0.63 * ((0.02 - lum) / 0.02).clamp(0.0, 1.0) + if saturated { 0.6 } else { 0.0 };
        let u1 = (x >> 40) as f32 / (1u64 << 24) as f32;
        let blob = value_noise(px / 10.0, py / 10.0, blob_seed) > 0.82;
        if u1 < p_hole || blob {
            continue;
        }
        let sigma = super::synthetic::depth_sigma_mm(zi / 1000.0);
        let smooth = 1.7 * value_noise(px / 8.0, py / 8.0, field_seed);
        let u2 = ((x & 0xffff) + ((x >> 16) & 0xffff)) as f32 / 65536.0 - 1.0;
        let white = u2 * 6f32.sqrt();
        let d = zi + sigma * (0.8 * smooth + 0.6 * white);
        *o = d.round().clamp(0.0, 65535.0) as u16;
    }
    out
}

/// Invalidates the pixels that the right IR imager cannot see (occluded by something nearer on
/// their right): scanning each row from the right, a pixel whose position in the right image
/// (`x - f B / z`, `fb_px_mm = f B` in pixel millimetres) is not left of every nearer pixel's
/// to its right is in shadow.
fn ir_shadow(z: &mut [f32], w: usize, fb_px_mm: f32) {
    for row in z.chunks_exact_mut(w) {
        let mut min_right = f32::INFINITY;
        for x in (0..w).rev() {
            let d = row[x];
            if d <= 0.0 {
                continue;
            }
            let xr = x as f32 - fb_px_mm / d;
            if xr >= min_right + 0.5 {
                row[x] = 0.0;
            } else {
                min_right = min_right.min(xr);
            }
        }
    }
}

/// At depth edges (a step of more than 25 mm to a neighbour), half of the far side's edge
/// pixels take a depth between the two sides.
fn flying_pixels(z: &mut [f32], truth: &[u16], w: usize, h: usize, rng: &mut Rng) {
    let mut x = rng.next_u64() | 1;
    for y in 1..h - 1 {
        for xx in 1..w - 1 {
            let i = y * w + xx;
            if z[i] <= 0.0 {
                continue;
            }
            let here = f32::from(truth[i]);
            let near = [i - 1, i + 1, i - w, i + w]
                .into_iter()
                .map(|j| f32::from(truth[j]))
                .filter(|&n| n > 0.0)
                .fold(here, f32::min);
            if here - near > 25.0 {
                xorshift(&mut x);
                let u = (x >> 40) as f32 / (1u64 << 24) as f32;
                if u < 0.5 {
                    z[i] = near + (here - near) * (2.0 * u);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_props_are_boxed_by_owner_and_unseen_ones_left_out() {
        // 4 x 3 frame: prop 0 at (0..=1, 0), prop 2 at (3, 1..=2), prop 1 unseen.
        let owner = [1, 1, 0, 0, 0, 0, 0, 3, 0, 0, 0, 3];
        let m = [
            Vec2::new(1.0, 0.0),
            Vec2::new(2.0, 0.0),
            Vec2::new(0.0, 3.0),
        ];
        let held = held_props(&owner, 4, &m);
        assert_eq!(held.len(), 2);
        assert_eq!(
            (held[0].prop, held[0].bbox, held[0].pixels),
            (0, [0, 0, 1, 0], 2)
        );
        assert_eq!(
            (held[1].prop, held[1].bbox, held[1].pixels),
            (2, [3, 1, 3, 2], 2)
        );
        assert_eq!(held[1].motion_px, m[2]);
        // Owner numbers past the props given are nobody's.
        assert!(held_props(&[5, 5], 2, &m).is_empty());
    }

    #[test]
    fn scenes_parse_and_print() {
        assert_eq!("room".parse::<Scene>().unwrap(), Scene::Room);
        assert_eq!("studio".parse::<Scene>().unwrap().to_string(), "studio");
        assert_eq!(
            "wall:grey".parse::<Scene>().unwrap(),
            Scene::Wall([128, 128, 128])
        );
        let red: Scene = "wall:c83228".parse().unwrap();
        assert_eq!(red, Scene::Wall([200, 50, 40]));
        assert_eq!(red.to_string(), "wall:c83228");
        for bad in ["garden", "wall:", "wall:zzzzzz", "wall:12345"] {
            assert!(bad.parse::<Scene>().is_err(), "{bad}");
        }
    }

    #[test]
    fn the_ir_shadow_lies_left_of_a_near_edge_with_the_stereo_width() {
        // A row: wall at 2 m, a near thing at 0.5 m over pixels 100..200.
        let w = 300;
        let mut z: Vec<f32> = (0..w)
            .map(|x| {
                if (100..200).contains(&x) {
                    500.0
                } else {
                    2000.0
                }
            })
            .collect();
        let fb = 622.0 * 50.0;
        ir_shadow(&mut z, w, fb);
        let band = fb / 500.0 - fb / 2000.0; // 46.7 px
        let shadow: Vec<usize> = (0..w).filter(|&x| z[x] == 0.0).collect();
        assert!(!shadow.is_empty());
        assert!(shadow.iter().all(|&x| x < 100), "{shadow:?}");
        let width = shadow.len() as f32;
        assert!((width - band).abs() <= 1.5, "{width} vs {band}");
        // Nothing on the right of the near thing, nor on it.
        assert!((100..w).all(|x| z[x] > 0.0));
    }

    #[test]
    fn room_depth_noise_grows_with_distance_and_is_quantised() {
        let cam = Intrinsics::d435_colour();
        let (w, h) = (cam.width as usize, cam.height as usize);
        let mut rng = Rng::new(3, 0);
        let grey = vec![128u8; 3 * w * h];
        for (z, lo, hi) in [(500u16, 0.8f64, 2.5f64), (2000, 5.0, 14.0)] {
            let truth = vec![z; w * h];
            let d = d435_depth(&truth, &grey, &cam, &mut rng);
            // f64 sums: 390,000 depths of 500 overflow an f32's exact range.
            let valid: Vec<f64> = d
                .iter()
                .filter(|&&v| v > 0)
                .map(|&v| f64::from(v))
                .collect();
            let fill = valid.len() as f64 / d.len() as f64;
            assert!(fill > 0.9 && fill < 0.99, "fill {fill}");
            let mean = valid.iter().sum::<f64>() / valid.len() as f64;
            let sd =
                (valid.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / valid.len() as f64).sqrt();
            assert!((mean - f64::from(z)).abs() < 0.5, "z {z}: mean {mean}");
            assert!(sd > lo && sd < hi, "z {z}: s.d. {sd} mm");
        }
        // Dark surfaces lose most of their depth.
        let truth = vec![600u16; w * h];
        let black = vec![2u8; 3 * w * h];
        let d = d435_depth(&truth, &black, &cam, &mut rng);
        let fill = d.iter().filter(|&&v| v > 0).count() as f32 / d.len() as f32;
        assert!(fill < 0.45, "dark fill {fill}");
    }

    #[test]
    fn a_room_is_cluttered_deep_and_seeded() {
        let cam = Intrinsics::d435_colour();
        let colours = [[200u8, 40, 40], [40, 60, 200]];
        let a = Room::new(&cam, &colours, 11);
        let b = Room::new(&cam, &colours, 11);
        assert_eq!(a.depth_mm, b.depth_mm);
        let depths: Vec<u16> = a.depth_mm.clone();
        assert!(depths.iter().all(|&d| d > 0));
        let near = depths.iter().filter(|&&d| d < 2500).count() as f32 / depths.len() as f32;
        assert!(near > 0.05, "clutter nearer than the wall covers {near}");
        assert!(depths.iter().any(|&d| d < 1100), "a near thing");
        assert!(depths.iter().any(|&d| d > 2500), "the wall");
        // The light drifts.
        let (l0, l1) = (a.light_at(0.0), a.light_at(4.0));
        assert!((l0.exposure - l1.exposure).abs() > 1e-3);
        assert!((l0.light - l1.light).norm() > 0.1);
    }
}
