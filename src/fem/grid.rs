//! The volumetric discretisation: a regular grid of boxes over the mesh's bounding box, keeping
//! the cells whose centre is inside the surface (generalised winding number > 1/2, robust to small
//! holes, duplicate vertices and a few flipped triangles) or that hold a surface vertex, so that
//! every vertex is embedded in a kept cell (trilinear weights), as SOFA's sparse grid does.
//!
//! The cells are as close to cubes of side `longest side / resolution` as fits the bounding box
//! exactly: each axis gets a whole number of cells and its own spacing (at most that side). A
//! grid of cubes would overhang a box-like body by up to a cell on each side, and the overhang
//! is material: a beam two cells thick whose section is 80% of them is 2.4 times too stiff.

use super::element::{weights, CORNERS};
use super::FemError;
use crate::mesh::Mesh;
use nalgebra::Vector3;
use rayon::prelude::*;
use std::collections::HashMap;

/// Largest number of cells accepted.
pub const MAX_CELLS: usize = 1 << 21;

/// A sparse regular grid of hexahedral elements embedding a surface mesh.
#[derive(Debug, Clone)]
pub struct Grid {
    /// Minimum corner of cell (0, 0, 0), metres, mesh frame.
    pub origin: Vector3<f64>,
    /// Nominal cell side (the spacing along the longest side, the largest), metres.
    pub h: f64,
    /// Cell sides along x, y, z, metres (each at most `h`, at least `h / 4`).
    pub spacing: Vector3<f64>,
    /// Cells along x, y, z of the full grid.
    pub dims: [usize; 3],
    /// Rest positions of the nodes used by kept cells, metres.
    pub nodes: Vec<Vector3<f64>>,
    /// Kept cells as 8 node indices ([`CORNERS`] order).
    pub elements: Vec<[u32; 8]>,
    /// For each mesh position: its element and trilinear weights of that element's nodes.
    pub embedding: Vec<(u32, [f64; 8])>,
    /// Element of each kept cell (by linear cell index).
    element_of_cell: HashMap<usize, u32>,
}

/// Generalised winding number of the closed-or-not triangle soup at `p` (1 inside, 0 outside).
pub fn winding_number(p: &Vector3<f64>, tris: &[[Vector3<f64>; 3]]) -> f64 {
    let mut sum = 0.0;
    for t in tris {
        let (a, b, c) = (t[0] - p, t[1] - p, t[2] - p);
        let (la, lb, lc) = (a.norm(), b.norm(), c.norm());
        let num = a.dot(&b.cross(&c));
        let den = la * lb * lc + a.dot(&b) * lc + b.dot(&c) * la + c.dot(&a) * lb;
        sum += 2.0 * num.atan2(den);
    }
    sum / (4.0 * std::f64::consts::PI)
}

impl Grid {
    /// Discretises `mesh` with `resolution` cells along its longest side.
    pub fn new(mesh: &Mesh, resolution: usize) -> Result<Grid, FemError> {
        if !(1..=512).contains(&resolution) {
            return Err(FemError::Invalid(format!(
                "resolution {resolution} must be between 1 and 512"
            )));
        }
        let bbox = mesh
            .bounding_box()
            .ok_or_else(|| FemError::Invalid("the mesh is empty".into()))?;
        let size = bbox.size().cast::<f64>();
        let longest = size.max();
        if longest <= 0.0 || !longest.is_finite() {
            return Err(FemError::Invalid("the mesh has no extent".into()));
        }
        let h = longest / resolution as f64;
        // A small margin so that a side of a whole number of cells does not get one more.
        let dims: [usize; 3] =
            std::array::from_fn(|k| ((size[k] / h - 1e-3).ceil() as usize).max(1));
        // Thinner than a quarter cell (a flat or nearly flat side): cells of h / 4 overhanging.
        let spacing = Vector3::from_fn(|k, _| (size[k] / dims[k] as f64).max(0.25 * h));
        let cells_total = dims[0] * dims[1] * dims[2];
        if cells_total > MAX_CELLS {
            return Err(FemError::Invalid(format!(
                "{cells_total} grid cells exceed the limit of {MAX_CELLS}; lower the resolution"
            )));
        }
        let extent =
            Vector3::new(dims[0] as f64, dims[1] as f64, dims[2] as f64).component_mul(&spacing);
        let origin = bbox.centre().cast::<f64>() - extent * 0.5;
        let pos: Vec<Vector3<f64>> = mesh.positions.iter().map(|p| p.cast::<f64>()).collect();
        let tris: Vec<[Vector3<f64>; 3]> = mesh
            .triangles
            .iter()
            .map(|t| t.map(|v| pos[mesh.vertex_position[v as usize] as usize]))
            .collect();
        let cell_of = |p: &Vector3<f64>| -> [usize; 3] {
            std::array::from_fn(|k| {
                (((p[k] - origin[k]) / spacing[k]).floor().max(0.0) as usize).min(dims[k] - 1)
            })
        };
        let index = |c: [usize; 3]| c[0] + dims[0] * (c[1] + dims[1] * c[2]);
        let mut keep: Vec<bool> = (0..cells_total)
            .into_par_iter()
            .map(|i| {
                let c = [
                    i % dims[0],
                    (i / dims[0]) % dims[1],
                    i / (dims[0] * dims[1]),
                ];
                let centre = origin
                    + Vector3::new(c[0] as f64 + 0.5, c[1] as f64 + 0.5, c[2] as f64 + 0.5)
                        .component_mul(&spacing);
                winding_number(&centre, &tris) > 0.5
            })
            .collect();
        for p in &pos {
            keep[index(cell_of(p))] = true;
        }
        let mut node_index: HashMap<[usize; 3], u32> = HashMap::new();
        let mut nodes = Vec::new();
        let mut elements = Vec::new();
        let mut element_of_cell: HashMap<usize, u32> = HashMap::new();
        for (i, &k) in keep.iter().enumerate() {
            if !k {
                continue;
            }
            let c = [
                i % dims[0],
                (i / dims[0]) % dims[1],
                i / (dims[0] * dims[1]),
            ];
            let e: [u32; 8] = std::array::from_fn(|a| {
                let n = [
                    c[0] + CORNERS[a][0] as usize,
                    c[1] + CORNERS[a][1] as usize,
                    c[2] + CORNERS[a][2] as usize,
                ];
                *node_index.entry(n).or_insert_with(|| {
                    nodes.push(
                        origin
                            + Vector3::new(n[0] as f64, n[1] as f64, n[2] as f64)
                                .component_mul(&spacing),
                    );
                    (nodes.len() - 1) as u32
                })
            });
            element_of_cell.insert(i, elements.len() as u32);
            elements.push(e);
        }
        let embedding = pos
            .iter()
            .map(|p| {
                let c = cell_of(p);
                let e = element_of_cell[&index(c)];
                let t: [f64; 3] = std::array::from_fn(|k| {
                    ((p[k] - origin[k]) / spacing[k] - c[k] as f64).clamp(0.0, 1.0)
                });
                (e, weights(t))
            })
            .collect();
        Ok(Grid {
            origin,
            h,
            spacing,
            dims,
            nodes,
            elements,
            embedding,
            element_of_cell,
        })
    }

    /// The element holding point `p` (metres) and the trilinear weights of its nodes there;
    /// `None` outside the kept cells.
    pub fn locate(&self, p: &Vector3<f64>) -> Option<(u32, [f64; 8])> {
        let mut c = [0usize; 3];
        let mut t = [0.0; 3];
        for k in 0..3 {
            let f = (p[k] - self.origin[k]) / self.spacing[k];
            // Points on the grid's outer faces (within rounding) belong to the last cell.
            if !(f > -1e-9 && f < self.dims[k] as f64 + 1e-9) {
                return None;
            }
            c[k] = (f.floor().max(0.0) as usize).min(self.dims[k] - 1);
            t[k] = (f - c[k] as f64).clamp(0.0, 1.0);
        }
        let i = c[0] + self.dims[0] * (c[1] + self.dims[1] * c[2]);
        self.element_of_cell.get(&i).map(|&e| (e, weights(t)))
    }

    /// Positions of the embedded mesh for node positions `x` (metres), one per mesh position.
    pub fn surface(&self, x: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        self.embedding
            .iter()
            .map(|(e, w)| {
                let el = &self.elements[*e as usize];
                (0..8).map(|a| x[el[a] as usize] * w[a]).sum()
            })
            .collect()
    }

    /// Volume of the elements at node positions `x` (trilinear hexes, 2x2x2 Gauss), m^3.
    pub fn volume(&self, x: &[Vector3<f64>]) -> f64 {
        let q = [0.5 - 0.5 / 3f64.sqrt(), 0.5 + 0.5 / 3f64.sqrt()];
        let mut v = 0.0;
        for el in &self.elements {
            for &a in &q {
                for &b in &q {
                    for &c in &q {
                        let g = super::element::gradients([a, b, c], &self.spacing);
                        let mut f = nalgebra::Matrix3::zeros();
                        for n in 0..8 {
                            f += x[el[n] as usize] * g[n].transpose();
                        }
                        v += f.determinant() * self.spacing.product() / 8.0;
                    }
                }
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::demo::DemoObject;

    #[test]
    fn box_grid_fills_the_box_and_embeds_every_vertex() {
        let m = DemoObject::Box.mesh();
        let g = Grid::new(&m, 10).unwrap();
        assert_eq!(g.dims, [10, 7, 5]);
        assert_eq!(g.elements.len(), 350);
        let s = g.surface(&g.nodes);
        for (p, q) in m.positions.iter().zip(&s) {
            assert!((p.cast::<f64>() - q).norm() < 1e-9);
        }
        assert!((g.volume(&g.nodes) - 0.1 * 0.07 * 0.05).abs() < 1e-9);
    }

    #[test]
    fn winding_number_inside_outside_and_with_a_hole() {
        let mut m = DemoObject::Box.mesh();
        let pos: Vec<Vector3<f64>> = m.positions.iter().map(|p| p.cast()).collect();
        let soup = |m: &Mesh| -> Vec<[Vector3<f64>; 3]> {
            m.triangles
                .iter()
                .map(|t| t.map(|v| pos[m.vertex_position[v as usize] as usize]))
                .collect()
        };
        assert!((winding_number(&Vector3::zeros(), &soup(&m)) - 1.0).abs() < 1e-9);
        assert!(winding_number(&Vector3::new(0.2, 0.0, 0.0), &soup(&m)).abs() < 1e-9);
        m.triangles.truncate(m.triangles.len() - 6); // a small hole
        assert!(winding_number(&Vector3::zeros(), &soup(&m)) > 0.9);
    }
}
