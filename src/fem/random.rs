//! Random handling scenarios (the paper's random mode, made physical): what a hand does to a
//! held prop. Each draw picks one of grip-and-push/pull, squeeze between opposite sides, bend,
//! twist or poke, at random places, directions and magnitudes scaled to the object's size and
//! stiffness, from subtle to large. Every draw prescribes a *relative* motion of regions (a
//! motion that only moves the object rigidly is never drawn), which also keeps the solve
//! displacement-driven and robust.
//!
//! Reproducible: draw `j` of seed `s` uses ChaCha8 seeded with `s` on stream `j`, whatever the
//! thread that runs it.

use super::{Loads, Model};
use nalgebra::{Rotation3, Unit, Vector3};
use rand_chacha::rand_core::{RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

type V3 = Vector3<f64>;

/// How large random deformations get.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intensity {
    /// The force of a firm one-handed grip, newtons: with the material's stiffness it caps the
    /// displacement a hand can impose (stiff objects deform less).
    pub hand_force: f64,
    /// Cap on an imposed displacement as a fraction of the bounding-box diagonal.
    pub max_fraction: f64,
}

impl Default for Intensity {
    fn default() -> Self {
        Intensity {
            hand_force: 40.0,
            max_fraction: 0.25,
        }
    }
}

/// The kinds of handling.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Handling {
    /// One region held, another pushed or pulled.
    PushPull,
    /// Two opposite regions pressed together.
    Squeeze,
    /// The two ends along an axis rotated like a bent bar.
    Bend,
    /// The two ends rotated in opposite senses about the axis joining them.
    Twist,
    /// A small region pressed in while the opposite side is held.
    Poke,
}

/// Every kind of handling, in the order a draw picks from.
pub const HANDLINGS: [Handling; 5] = [
    Handling::PushPull,
    Handling::Squeeze,
    Handling::Bend,
    Handling::Twist,
    Handling::Poke,
];

/// What one draw did (recorded per sample in `simulate.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Draw {
    /// The handling.
    pub kind: Handling,
    /// Region centres, metres.
    pub centres: Vec<[f64; 3]>,
    /// Region radius, metres.
    pub radius: f64,
    /// Imposed displacement, metres (push, squeeze, poke).
    pub magnitude: f64,
    /// Imposed angle, degrees (bend, twist).
    pub degrees: f64,
}

struct Rand(ChaCha8Rng);

impl Rand {
    fn uniform(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }
    fn index(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64) as usize).min(n.saturating_sub(1))
    }
    fn unit(&mut self) -> V3 {
        loop {
            let v = V3::new(
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
                self.range(-1.0, 1.0),
            );
            let n = v.norm();
            if n > 1e-3 && n <= 1.0 {
                return v / n;
            }
        }
    }
}

/// The surface a sampler draws on: positions and outward unit normals (metres, mesh frame).
#[derive(Debug, Clone)]
pub struct Surface {
    /// Mesh positions.
    pub points: Vec<V3>,
    /// Outward normals at the positions.
    pub normals: Vec<V3>,
}

fn nodes_near(model: &Model, c: &V3, r: f64) -> Vec<usize> {
    (0..model.grid.nodes.len())
        .filter(|&i| (model.grid.nodes[i] - c).norm() <= r)
        .collect()
}

fn extreme(points: &[V3], dir: &V3) -> usize {
    let mut best = 0;
    for (i, p) in points.iter().enumerate() {
        if p.dot(dir) > points[best].dot(dir) {
            best = i;
        }
    }
    best
}

/// Draw `attempt` of `seed`: a handling and the loads that realise it on `model`.
pub fn draw(
    model: &Model,
    surface: &Surface,
    intensity: &Intensity,
    seed: u64,
    attempt: u64,
) -> (Draw, Loads) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(attempt);
    let mut rng = Rand(rng);
    let pts = &surface.points;
    let lo = pts.iter().fold(V3::repeat(f64::INFINITY), |a, p| a.inf(p));
    let hi = pts
        .iter()
        .fold(V3::repeat(f64::NEG_INFINITY), |a, p| a.sup(p));
    let size = hi - lo;
    let diag = size.norm();
    let h = model.grid.h;
    let kind = HANDLINGS[rng.index(HANDLINGS.len())];
    let radius = (rng.range(0.12, 0.22) * diag).max(1.5 * h);
    let cap =
        (intensity.max_fraction * diag).min(intensity.hand_force / (model.material.young * radius));
    let magnitude = cap * rng.range(0.1, 1.0);
    let n = model.grid.nodes.len();
    let mut loads = Loads {
        fixed: vec![false; n],
        ..Default::default()
    };
    let centres: Vec<[f64; 3]>;
    let mut degrees = 0.0;
    let region = |c: &V3, r: f64| -> (Vec<usize>, V3) {
        let mut r = r;
        loop {
            let sel = nodes_near(model, c, r);
            if sel.len() >= 4 || r > diag {
                let centre =
                    sel.iter().map(|&i| model.grid.nodes[i]).sum::<V3>() / sel.len().max(1) as f64;
                return (sel, centre);
            }
            r *= 1.5;
        }
    };
    // A direction biased towards the long axes (bars bend and twist along their length).
    let long_axis = |rng: &mut Rand| -> V3 {
        let g = V3::new(
            rng.range(-1.0, 1.0) * size.x,
            rng.range(-1.0, 1.0) * size.y,
            rng.range(-1.0, 1.0) * size.z,
        );
        g.try_normalize(1e-12).unwrap_or_else(V3::x)
    };
    let move_region =
        |loads: &mut Loads, sel: &[usize], centre: V3, new_centre: V3, rot: Rotation3<f64>| {
            for &i in sel {
                loads
                    .prescribed
                    .push((i as u32, new_centre + rot * (model.grid.nodes[i] - centre)));
            }
        };
    match kind {
        Handling::PushPull => {
            let a = rng.index(pts.len());
            let mut b = rng.index(pts.len());
            for _ in 0..20 {
                if (pts[b] - pts[a]).norm() > 0.5 * diag {
                    break;
                }
                b = rng.index(pts.len());
            }
            let (sa, _) = region(&pts[a], radius);
            let (sb, cb) = region(&pts[b], radius);
            let dir = if rng.uniform() < 0.5 {
                surface.normals[b] * if rng.uniform() < 0.6 { -1.0 } else { 1.0 }
            } else {
                rng.unit()
            };
            for &i in &sa {
                loads.fixed[i] = true;
            }
            let sb: Vec<usize> = sb.into_iter().filter(|&i| !loads.fixed[i]).collect();
            move_region(
                &mut loads,
                &sb,
                cb,
                cb + dir * magnitude,
                Rotation3::identity(),
            );
            centres = vec![pts[a].into(), pts[b].into()];
        }
        Handling::Squeeze | Handling::Bend | Handling::Twist => {
            let u = if kind == Handling::Squeeze {
                rng.unit()
            } else {
                long_axis(&mut rng)
            };
            let p = extreme(pts, &u);
            let q = extreme(pts, &-u);
            let (sp, cp) = region(&pts[p], radius);
            let (sq, cq) = region(&pts[q], radius);
            let sq: Vec<usize> = sq.into_iter().filter(|i| !sp.contains(i)).collect();
            let axis = (cp - cq).try_normalize(1e-12).unwrap_or(u);
            let length = (cp - cq).norm();
            match kind {
                Handling::Squeeze => {
                    move_region(
                        &mut loads,
                        &sp,
                        cp,
                        cp - axis * (magnitude / 2.0),
                        Rotation3::identity(),
                    );
                    move_region(
                        &mut loads,
                        &sq,
                        cq,
                        cq + axis * (magnitude / 2.0),
                        Rotation3::identity(),
                    );
                }
                Handling::Bend => {
                    let theta = (60f64.to_radians()).min(8.0 * cap / length.max(1e-9))
                        * rng.range(0.1, 1.0);
                    let side = (rng.unit() - axis * rng.unit().dot(&axis))
                        .try_normalize(1e-9)
                        .unwrap_or_else(|| axis.cross(&V3::z()).normalize());
                    let side = (side - axis * side.dot(&axis)).normalize();
                    let w = Unit::new_normalize(axis.cross(&side));
                    let rho = length / theta;
                    let mid = (cp + cq) / 2.0;
                    let off = |s: f64| {
                        axis * (rho * (s * theta / 2.0).sin())
                            + side * (rho * (1.0 - (theta / 2.0).cos()))
                    };
                    move_region(
                        &mut loads,
                        &sp,
                        cp,
                        mid + off(1.0),
                        Rotation3::from_axis_angle(&w, theta / 2.0),
                    );
                    move_region(
                        &mut loads,
                        &sq,
                        cq,
                        mid + off(-1.0),
                        Rotation3::from_axis_angle(&w, -theta / 2.0),
                    );
                    degrees = theta.to_degrees();
                }
                _ => {
                    let cross_radius = (size.norm_squared() - (size.dot(&axis.abs())).powi(2))
                        .max(0.0)
                        .sqrt()
                        / 2.0;
                    let phi = (60f64.to_radians()).min(2.0 * cap / cross_radius.max(h))
                        * rng.range(0.1, 1.0);
                    let a = Unit::new_normalize(axis);
                    move_region(
                        &mut loads,
                        &sp,
                        cp,
                        cp,
                        Rotation3::from_axis_angle(&a, phi / 2.0),
                    );
                    move_region(
                        &mut loads,
                        &sq,
                        cq,
                        cq,
                        Rotation3::from_axis_angle(&a, -phi / 2.0),
                    );
                    degrees = phi.to_degrees();
                }
            }
            centres = vec![pts[p].into(), pts[q].into()];
        }
        Handling::Poke => {
            let p = rng.index(pts.len());
            let np = surface.normals[p];
            let q = extreme(pts, &-np);
            let (sq, _) = region(&pts[q], radius);
            for &i in &sq {
                loads.fixed[i] = true;
            }
            let small = (rng.range(0.05, 0.1) * diag).max(1.5 * h);
            let (sp, cp) = region(&pts[p], small);
            let sp: Vec<usize> = sp.into_iter().filter(|&i| !loads.fixed[i]).collect();
            move_region(
                &mut loads,
                &sp,
                cp,
                cp - np * magnitude,
                Rotation3::identity(),
            );
            centres = vec![pts[p].into(), pts[q].into()];
        }
    }
    let magnitude = if matches!(kind, Handling::Bend | Handling::Twist) {
        0.0
    } else {
        magnitude
    };
    (
        Draw {
            kind,
            centres,
            radius,
            magnitude,
            degrees,
        },
        loads,
    )
}

/// Outward normals per position (area-weighted over the triangles), for `mesh`.
pub fn position_normals(mesh: &crate::mesh::Mesh) -> Vec<V3> {
    let mut acc = vec![V3::zeros(); mesh.positions.len()];
    for t in &mesh.triangles {
        let p = t.map(|v| mesh.vertex_position[v as usize] as usize);
        let a = mesh.positions[p[0]].cast::<f64>();
        let n = (mesh.positions[p[1]].cast::<f64>() - a)
            .cross(&(mesh.positions[p[2]].cast::<f64>() - a));
        for &i in &p {
            acc[i] += n;
        }
    }
    acc.into_iter()
        .map(|n| n.try_normalize(1e-30).unwrap_or_else(V3::z))
        .collect()
}
