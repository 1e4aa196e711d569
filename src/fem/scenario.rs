//! Deterministic load cases read from TOML (`vrprops simulate MESH --scenario S.toml`):
//!
//! ```toml
//! resolution = 16          # cells along the longest side (optional; see below)
//! [material]
//! young = 1.0e5            # Pa
//! poisson = 0.3
//! [[fixed]]                # the surface inside the box is held in place
//! min = [-0.07, -0.05, -0.03]
//! max = [-0.05, 0.05, 0.03]
//! axes = [true, true, true]  # optional: which displacement components are held (a roller
//!                            # on a face of normal z: [false, false, true])
//! [[load]]                 # total force (N) spread evenly over the surface area inside the box
//! min = [0.05, -0.05, -0.03]
//! max = [0.07, 0.05, 0.03]
//! force = [0.0, 0.0, -2.0]
//! [[displace]]             # the surface inside the box is rotated, then translated (metres)
//! min = [0.05, -0.05, -0.03]
//! max = [0.07, 0.05, 0.03]
//! translation = [0.0, 0.0, 0.01]
//! rotation = { axis = [1.0, 0.0, 0.0], degrees = 30.0 }   # about the region's centre
//! ```
//! Boxes are in the mesh frame, metres, boundary included, and select what a user sees: the
//! mesh's surface (its triangles, sampled finer than the grid), not grid nodes, which may lie
//! outside the surface by up to a cell. A `[[fixed]]` or `[[displace]]` box constrains, for
//! each surface point in it, the nearest corner of the grid cell the point lies in: a box around
//! a flat end face of a box-like mesh holds just that face's plane of nodes (the grid is fitted
//! to the bounding box, so such a face lies on one), even when the box also takes in a sliver
//! of the side faces; a box around a curved patch holds the nodes along it. A box that takes in
//! no surface is an error naming it. The rotation's default centre is the centroid of the surface area in the box.
//!
//! Resolution: without one (here or `--resolution`), 16 cells along the longest side, raised so
//! that the thinnest side of the bounding box gets at least [`super::MIN_CELLS_ACROSS`] cells
//! (capped at [`super::MAX_AUTO_CELLS`] cells; a warning says when the cap left it short). A
//! resolution given is used as is, with a warning when it leaves fewer cells across.

use super::{FemError, Loads, Material, Model, SolveOptions};
use crate::mesh::Mesh;
use nalgebra::{Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

/// An axis-aligned box region, metres, mesh frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Minimum corner.
    pub min: [f64; 3],
    /// Maximum corner.
    pub max: [f64; 3],
}

impl Region {
    /// True when `p` lies inside (boundary included).
    pub fn contains(&self, p: &Vector3<f64>) -> bool {
        (0..3).all(|k| p[k] >= self.min[k] && p[k] <= self.max[k])
    }

    fn overlaps(&self, lo: &Vector3<f64>, hi: &Vector3<f64>) -> bool {
        (0..3).all(|k| hi[k] >= self.min[k] && lo[k] <= self.max[k])
    }
}

fn all_axes() -> [bool; 3] {
    [true; 3]
}

/// A region of the surface held in place (along `axes`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fixed {
    /// Minimum corner, metres.
    pub min: [f64; 3],
    /// Maximum corner, metres.
    pub max: [f64; 3],
    /// The displacement components held (x, y, z); default all: a clamp.
    #[serde(default = "all_axes")]
    pub axes: [bool; 3],
}

/// A total force on the surface inside a region.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoadCase {
    /// Minimum corner, metres.
    pub min: [f64; 3],
    /// Maximum corner, metres.
    pub max: [f64; 3],
    /// Total force, newtons.
    pub force: [f64; 3],
}

/// A rotation about an axis through the region's centre (or `centre`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RotationSpec {
    /// Axis direction (normalised here).
    pub axis: [f64; 3],
    /// Angle, degrees, right-handed about `axis`.
    pub degrees: f64,
    /// Pivot, metres; default: the centroid of the surface area in the box.
    #[serde(default)]
    pub centre: Option<[f64; 3]>,
}

/// A prescribed motion of the surface inside a region.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Displacement {
    /// Minimum corner, metres.
    pub min: [f64; 3],
    /// Maximum corner, metres.
    pub max: [f64; 3],
    /// Translation applied after the rotation, metres.
    #[serde(default)]
    pub translation: [f64; 3],
    /// Optional rotation.
    #[serde(default)]
    pub rotation: Option<RotationSpec>,
}

/// A deterministic load case.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Cells along the longest side (wins over the CLI's `--resolution`).
    #[serde(default)]
    pub resolution: Option<usize>,
    /// The material.
    pub material: Material,
    /// Regions held in place.
    #[serde(default)]
    pub fixed: Vec<Fixed>,
    /// Forces.
    #[serde(default)]
    pub load: Vec<LoadCase>,
    /// Prescribed motions.
    #[serde(default)]
    pub displace: Vec<Displacement>,
    /// Solver settings.
    #[serde(default)]
    pub solver: Option<SolveOptions>,
}

/// Points sampling the surface inside a box: positions and the surface area each stands for.
struct Samples {
    points: Vec<Vector3<f64>>,
    area: Vec<f64>,
}

/// Surface samples one box may take (40 MB of points and areas); a box over a mesh of many
/// long triangles could otherwise ask for 10^6 samples each.
pub const MAX_SURFACE_SAMPLES: usize = 1 << 20;

/// Samples the triangles of `mesh` that reach into `r`, about `step` apart (each edge split in at
/// most 1,000): the centroids of an even subdivision of each (weighted by their area) and the
/// mesh's vertices (weight 0, so that a box around a lone vertex still selects it), keeping those
/// inside `r`. `what` names the box in the error when it takes more than
/// [`MAX_SURFACE_SAMPLES`].
fn surface_in(mesh: &Mesh, r: &Region, step: f64, what: &str) -> Result<Samples, FemError> {
    let too_many = || {
        FemError::Invalid(format!(
            "{what} (min {:?}, max {:?}) takes in more than {MAX_SURFACE_SAMPLES} surface samples at this resolution; make the box smaller or lower the resolution",
            r.min, r.max
        ))
    };
    let pos: Vec<Vector3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
    let mut s = Samples {
        points: Vec::new(),
        area: Vec::new(),
    };
    for p in &pos {
        if r.contains(p) {
            if s.points.len() >= MAX_SURFACE_SAMPLES {
                return Err(too_many());
            }
            s.points.push(*p);
            s.area.push(0.0);
        }
    }
    for t in &mesh.triangles {
        let [a, b, c] = t.map(|v| pos[mesh.vertex_position[v as usize] as usize]);
        if !r.overlaps(&a.inf(&b).inf(&c), &a.sup(&b).sup(&c)) {
            continue;
        }
        let longest = (b - a).norm().max((c - b).norm()).max((a - c).norm());
        let n = ((longest / step).ceil() as usize).clamp(1, 1000);
        let area = (b - a).cross(&(c - a)).norm() / 2.0 / (n * n) as f64;
        let (u, v) = ((b - a) / n as f64, (c - a) / n as f64);
        for i in 0..n {
            for j in 0..n - i {
                let (fi, fj) = (i as f64, j as f64);
                let mut add = |di: f64, dj: f64| {
                    let p = a + u * (fi + di) + v * (fj + dj);
                    if r.contains(&p) {
                        s.points.push(p);
                        s.area.push(area);
                    }
                };
                add(1.0 / 3.0, 1.0 / 3.0);
                if i + j + 1 < n {
                    add(2.0 / 3.0, 2.0 / 3.0);
                }
            }
            if s.points.len() > MAX_SURFACE_SAMPLES {
                return Err(too_many());
            }
        }
    }
    Ok(s)
}

/// The mesh's bounding box, for messages.
fn bounds(mesh: &Mesh) -> String {
    mesh.bounding_box().map_or_else(
        || "empty".into(),
        |b| {
            let (lo, hi) = (b.min.cast::<f64>(), b.max.cast::<f64>());
            format!(
                "[{:.4}, {:.4}, {:.4}] to [{:.4}, {:.4}, {:.4}]",
                lo.x, lo.y, lo.z, hi.x, hi.y, hi.z
            )
        },
    )
}

impl Scenario {
    /// Parses TOML; errors name the line and column.
    pub fn from_toml(text: &str, source: &str) -> Result<Scenario, FemError> {
        let s: Scenario = toml::from_str(text).map_err(|e| {
            let line = e
                .span()
                .map(|sp| text[..sp.start.min(text.len())].matches('\n').count() + 1);
            FemError::Invalid(format!(
                "{source}{}: {}",
                line.map_or(String::new(), |l| format!(", line {l}")),
                e.message()
            ))
        })?;
        s.material.validate()?;
        for (what, r) in s.regions() {
            if (0..3)
                .any(|k| !(r.min[k].is_finite() && r.max[k].is_finite()) || r.min[k] > r.max[k])
            {
                return Err(FemError::Invalid(format!(
                    "{source}: a [[{what}]] box has min {:?} not below max {:?}",
                    r.min, r.max
                )));
            }
        }
        for (i, f) in s.fixed.iter().enumerate() {
            if !f.axes.iter().any(|&a| a) {
                return Err(FemError::Invalid(format!(
                    "{source}: [[fixed]] number {} holds no axis; set at least one of `axes` true or remove it",
                    i + 1
                )));
            }
        }
        Ok(s)
    }

    /// Every box with its table's name.
    fn regions(&self) -> impl Iterator<Item = (&'static str, Region)> + '_ {
        let fixed = self.fixed.iter().map(|r| {
            (
                "fixed",
                Region {
                    min: r.min,
                    max: r.max,
                },
            )
        });
        let load = self.load.iter().map(|l| {
            (
                "load",
                Region {
                    min: l.min,
                    max: l.max,
                },
            )
        });
        let displace = self.displace.iter().map(|d| {
            (
                "displace",
                Region {
                    min: d.min,
                    max: d.max,
                },
            )
        });
        fixed.chain(load).chain(displace)
    }

    /// The loads this scenario puts on `model`, whose grid embeds `mesh`.
    pub fn loads(&self, model: &Model, mesh: &Mesh) -> Result<Loads, FemError> {
        let grid = &model.grid;
        let nodes = &grid.nodes;
        let n = nodes.len();
        let mut loads = Loads {
            fixed: vec![false; n],
            forces: vec![Vector3::zeros(); n],
            ..Default::default()
        };
        let step = 0.5 * grid.spacing.min();
        let empty = |what: &str, i: usize, r: &Region| {
            FemError::Invalid(format!(
                "[[{what}]] number {} (min {:?}, max {:?}) takes in none of the mesh's surface (its bounding box is {}); move or grow the box so that it encloses part of the surface, e.g. a whole end face",
                i + 1,
                r.min,
                r.max,
                bounds(mesh)
            ))
        };
        // The grid node nearest to each sample (of the corners of its cell). Not every node
        // with a weight there: a box around an end face also takes in a sliver of the side
        // faces, whose points hang partly on the next plane of nodes, a cell into the body;
        // holding those would clamp a cell's length more than the user drew.
        let nodes_of = |s: &Samples| -> Vec<usize> {
            let mut sel = vec![false; n];
            for p in &s.points {
                if let Some((e, w)) = grid.locate(p) {
                    let a = (0..8).fold(0, |b, a| if w[a] > w[b] { a } else { b });
                    sel[grid.elements[e as usize][a] as usize] = true;
                }
            }
            (0..n).filter(|&k| sel[k]).collect()
        };
        let mut held = vec![[false; 3]; n];
        for (i, f) in self.fixed.iter().enumerate() {
            let r = Region {
                min: f.min,
                max: f.max,
            };
            let sel = nodes_of(&surface_in(
                mesh,
                &r,
                step,
                &format!("[[fixed]] {}", i + 1),
            )?);
            if sel.is_empty() {
                return Err(empty("fixed", i, &r));
            }
            for k in sel {
                for (h, a) in held[k].iter_mut().zip(f.axes) {
                    *h |= a;
                }
            }
        }
        for (k, h) in held.iter().enumerate() {
            if *h == [true; 3] {
                loads.fixed[k] = true;
            } else if h.iter().any(|&a| a) {
                loads.held.push((k as u32, *h));
            }
        }
        for (i, l) in self.load.iter().enumerate() {
            let r = Region {
                min: l.min,
                max: l.max,
            };
            let s = surface_in(mesh, &r, step, &format!("[[load]] {}", i + 1))?;
            if s.points.is_empty() {
                return Err(empty("load", i, &r));
            }
            // Only the samples inside kept cells carry force; their areas go with them.
            let located: Vec<(usize, [f64; 8], f64)> = s
                .points
                .iter()
                .zip(&s.area)
                .filter_map(|(p, &a)| grid.locate(p).map(|(e, w)| (e as usize, w, a)))
                .collect();
            if located.is_empty() {
                return Err(FemError::Invalid(format!(
                    "[[load]] {} (min {:?}, max {:?}): its surface lies in no cell of the grid; enlarge the box into the body or raise the resolution",
                    i + 1,
                    r.min,
                    r.max
                )));
            }
            let total: f64 = located.iter().map(|l| l.2).sum();
            // Evenly over the area; a box around vertices only (no area): over those vertices.
            for &(e, w, area) in &located {
                let w_p = if total > 0.0 {
                    area / total
                } else {
                    1.0 / located.len() as f64
                };
                for (a, &node) in grid.elements[e].iter().enumerate() {
                    loads.forces[node as usize] += Vector3::from(l.force) * (w_p * w[a]);
                }
            }
        }
        for (i, d) in self.displace.iter().enumerate() {
            let r = Region {
                min: d.min,
                max: d.max,
            };
            let s = surface_in(mesh, &r, step, &format!("[[displace]] {}", i + 1))?;
            let sel = nodes_of(&s);
            if sel.is_empty() {
                return Err(empty("displace", i, &r));
            }
            let total: f64 = s.area.iter().sum();
            let centre = if total > 0.0 {
                s.points
                    .iter()
                    .zip(&s.area)
                    .map(|(p, a)| p * *a)
                    .sum::<Vector3<f64>>()
                    / total
            } else {
                s.points.iter().sum::<Vector3<f64>>() / s.points.len() as f64
            };
            let rot = match d.rotation {
                Some(rs) => {
                    let axis = Unit::try_new(Vector3::from(rs.axis), 1e-12).ok_or_else(|| {
                        FemError::Invalid(format!(
                            "[[displace]] number {}: the rotation axis is zero",
                            i + 1
                        ))
                    })?;
                    (
                        Rotation3::from_axis_angle(&axis, rs.degrees.to_radians()),
                        rs.centre.map_or(centre, Vector3::from),
                    )
                }
                None => (Rotation3::identity(), centre),
            };
            for k in sel {
                let target = rot.1 + rot.0 * (nodes[k] - rot.1) + Vector3::from(d.translation);
                loads.prescribed.push((k as u32, target));
            }
        }
        // A node both fixed and prescribed: the prescribed motion wins.
        let mut moved = vec![false; n];
        for &(k, _) in &loads.prescribed {
            loads.fixed[k as usize] = false;
            moved[k as usize] = true;
        }
        loads.held.retain(|(k, _)| !moved[*k as usize]);
        Ok(loads)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_errors_name_the_line() {
        let e = Scenario::from_toml(
            "[material]\nyoung = 1e5\npoisson = 0.3\n[[fixed]]\nmin = [0, 0]\nmax = [1, 1, 1]\n",
            "s.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("line 5"), "{e}");
        let e =
            Scenario::from_toml("[material]\nyoung = 1e5\npoisson = 0.6\n", "s.toml").unwrap_err();
        assert!(e.to_string().contains("Poisson"), "{e}");
        let e = Scenario::from_toml(
            "[material]\nyoung = 1e5\npoisson = 0.3\n[[fixed]]\nmin = [1, 0, 0]\nmax = [0, 1, 1]\n",
            "s.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("not below"), "{e}");
        let e = Scenario::from_toml(
            "[material]\nyoung = 1e5\npoisson = 0.3\n[[fixed]]\nmin = [0, 0, 0]\nmax = [1, 1, 1]\naxes = [false, false, false]\n",
            "s.toml",
        )
        .unwrap_err();
        assert!(e.to_string().contains("holds no axis"), "{e}");
        let s = Scenario::from_toml(
            "[material]\nyoung = 1e5\npoisson = 0.3\n[[fixed]]\nmin = [0, 0, 0]\nmax = [1, 1, 1]\n",
            "s.toml",
        )
        .unwrap();
        assert_eq!(s.fixed[0].axes, [true; 3], "a clamp by default");
    }
}
