//! Deterministic load cases read from TOML (`vrprops simulate MESH --scenario S.toml`):
//!
//! ```toml
//! resolution = 16          # cells along the longest side (optional)
//! [material]
//! young = 1.0e5            # Pa
//! poisson = 0.3
//! [[fixed]]                # grid nodes inside the box are held in place
//! min = [-0.07, -0.05, -0.03]
//! max = [-0.05, 0.05, 0.03]
//! [[load]]                 # total force (N) spread over the surface vertices inside the box
//! min = [0.05, -0.05, -0.03]
//! max = [0.07, 0.05, 0.03]
//! force = [0.0, 0.0, -2.0]
//! [[displace]]             # grid nodes inside the box are rotated, then translated (metres)
//! min = [0.05, -0.05, -0.03]
//! max = [0.07, 0.05, 0.03]
//! translation = [0.0, 0.0, 0.01]
//! rotation = { axis = [1.0, 0.0, 0.0], degrees = 30.0 }   # about the region's centre
//! ```
//! Boxes are in the mesh frame, metres.

use super::{FemError, Loads, Material, Model, SolveOptions};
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
    /// Pivot, metres; default: the centre of the selected nodes.
    #[serde(default)]
    pub centre: Option<[f64; 3]>,
}

/// A prescribed motion of the nodes inside a region.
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
    /// Cells along the longest side (the CLI's `--resolution` overrides it).
    #[serde(default)]
    pub resolution: Option<usize>,
    /// The material.
    pub material: Material,
    /// Regions held in place.
    #[serde(default)]
    pub fixed: Vec<Region>,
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
        for (what, r) in s
            .fixed
            .iter()
            .map(|r| ("fixed", *r))
            .chain(s.load.iter().map(|l| {
                (
                    "load",
                    Region {
                        min: l.min,
                        max: l.max,
                    },
                )
            }))
            .chain(s.displace.iter().map(|d| {
                (
                    "displace",
                    Region {
                        min: d.min,
                        max: d.max,
                    },
                )
            }))
        {
            if (0..3)
                .any(|k| !(r.min[k].is_finite() && r.max[k].is_finite()) || r.min[k] > r.max[k])
            {
                return Err(FemError::Invalid(format!(
                    "{source}: a [[{what}]] box has min {:?} not below max {:?}",
                    r.min, r.max
                )));
            }
        }
        Ok(s)
    }

    /// The loads this scenario puts on `model`, whose grid embeds `surface` (mesh positions).
    pub fn loads(&self, model: &Model, surface: &[Vector3<f64>]) -> Result<Loads, FemError> {
        let nodes = &model.grid.nodes;
        let n = nodes.len();
        let mut loads = Loads {
            fixed: vec![false; n],
            forces: vec![Vector3::zeros(); n],
            ..Default::default()
        };
        for (i, r) in self.fixed.iter().enumerate() {
            let sel: Vec<usize> = (0..n).filter(|&k| r.contains(&nodes[k])).collect();
            if sel.is_empty() {
                return Err(FemError::Invalid(format!("[[fixed]] number {} selects no grid node; check its box against the mesh's bounding box", i + 1)));
            }
            for k in sel {
                loads.fixed[k] = true;
            }
        }
        for (i, l) in self.load.iter().enumerate() {
            let r = Region {
                min: l.min,
                max: l.max,
            };
            let verts: Vec<usize> = (0..surface.len())
                .filter(|&v| r.contains(&surface[v]))
                .collect();
            if verts.is_empty() {
                return Err(FemError::Invalid(format!(
                    "[[load]] number {} contains no surface vertex; check its box",
                    i + 1
                )));
            }
            let per = Vector3::from(l.force) / verts.len() as f64;
            for v in verts {
                let (e, w) = model.grid.embedding[v];
                for (a, &node) in model.grid.elements[e as usize].iter().enumerate() {
                    loads.forces[node as usize] += per * w[a];
                }
            }
        }
        for (i, d) in self.displace.iter().enumerate() {
            let r = Region {
                min: d.min,
                max: d.max,
            };
            let sel: Vec<usize> = (0..n).filter(|&k| r.contains(&nodes[k])).collect();
            if sel.is_empty() {
                return Err(FemError::Invalid(format!(
                    "[[displace]] number {} selects no grid node; check its box",
                    i + 1
                )));
            }
            let centre = sel.iter().map(|&k| nodes[k]).sum::<Vector3<f64>>() / sel.len() as f64;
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
    }
}
