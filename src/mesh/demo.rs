//! Built-in demo objects, so the pipeline has a default that needs no file.
//!
//! Both are boxes centred at the origin, coloured like the paper's props: each face in one of four
//! colours (blue, red, yellow, purple), arranged so that no rotation of the box onto itself maps
//! the colouring onto itself (opposite faces always differ). The surface is a regular grid (shared
//! positions along edges, render vertices split per face for flat colours and normals).

use super::{unorm8, Mesh};
use crate::math::Vec3;
use std::collections::HashMap;

/// The built-in objects.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DemoObject {
    /// A rigid box, 0.10 x 0.07 x 0.05 m, 1 cm grid.
    Box,
    /// A soft sponge block, 0.12 x 0.08 x 0.04 m, 5 mm grid so it bends smoothly.
    Sponge,
}

impl DemoObject {
    /// All demo objects.
    pub const ALL: [DemoObject; 2] = [DemoObject::Box, DemoObject::Sponge];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            DemoObject::Box => "box",
            DemoObject::Sponge => "sponge",
        }
    }

    /// Parses a command-line name.
    pub fn from_name(name: &str) -> Option<DemoObject> {
        DemoObject::ALL.into_iter().find(|d| d.name() == name)
    }

    /// Size along x, y, z in metres.
    pub fn size(self) -> Vec3 {
        match self {
            DemoObject::Box => Vec3::new(0.10, 0.07, 0.05),
            DemoObject::Sponge => Vec3::new(0.12, 0.08, 0.04),
        }
    }

    /// Grid cells along x, y, z.
    pub fn cells(self) -> [u32; 3] {
        match self {
            DemoObject::Box => [10, 7, 5],
            DemoObject::Sponge => [24, 16, 8],
        }
    }

    /// The mesh.
    pub fn mesh(self) -> Mesh {
        grid_box(self.size(), self.cells(), FACE_COLOURS)
    }
}

const fn rgb(r: u8, g: u8, b: u8) -> [u8; 3] {
    [r, g, b]
}

/// Blue, red, yellow, purple (8-bit sRGB).
pub const PALETTE: [[u8; 3]; 4] = [
    rgb(30, 80, 220),
    rgb(210, 30, 35),
    rgb(240, 200, 20),
    rgb(130, 40, 160),
];

/// Colours of the faces +x, -x, +y, -y, +z, -z (indices into [`PALETTE`]).
pub const FACE_COLOURS: [usize; 6] = [0, 1, 2, 3, 1, 0];

/// A box of `size` centred at the origin, `cells` grid cells per axis, face `f` coloured
/// `PALETTE[colours[f]]` in the face order +x, -x, +y, -y, +z, -z.
pub fn grid_box(size: Vec3, cells: [u32; 3], colours: [usize; 6]) -> Mesh {
    let cells = cells.map(|c| c.max(1));
    let mut mesh = Mesh {
        normals: Some(Vec::new()),
        colours: Some(Vec::new()),
        ..Default::default()
    };
    let mut lattice: HashMap<[u32; 3], u32> = HashMap::new();
    // (axis, positive side, u axis, v axis) with u x v pointing outwards.
    let faces = [
        (0, true, 1, 2),
        (0, false, 2, 1),
        (1, true, 2, 0),
        (1, false, 0, 2),
        (2, true, 0, 1),
        (2, false, 1, 0),
    ];
    for (f, &(axis, positive, u, v)) in faces.iter().enumerate() {
        let colour = PALETTE[colours[f] % PALETTE.len()].map(unorm8);
        let mut normal = Vec3::zeros();
        normal[axis] = if positive { 1.0 } else { -1.0 };
        let base = mesh.vertex_position.len() as u32;
        let (nu, nv) = (cells[u], cells[v]);
        for j in 0..=nv {
            for i in 0..=nu {
                let mut l = [0u32; 3];
                l[axis] = if positive { cells[axis] } else { 0 };
                l[u] = i;
                l[v] = j;
                let next = mesh.positions.len() as u32;
                let p = *lattice.entry(l).or_insert(next);
                if p == next {
                    let pos = Vec3::from_fn(|k, _| (l[k] as f32 / cells[k] as f32 - 0.5) * size[k]);
                    mesh.positions.push(pos);
                }
                mesh.vertex_position.push(p);
                if let Some(n) = &mut mesh.normals {
                    n.push(normal);
                }
                if let Some(c) = &mut mesh.colours {
                    c.push(colour);
                }
            }
        }
        let idx = |i: u32, j: u32| base + j * (nu + 1) + i;
        for j in 0..nv {
            for i in 0..nu {
                mesh.triangles
                    .push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                mesh.triangles
                    .push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::Topology;

    #[test]
    fn demo_objects_are_closed_boxes_of_the_right_size() {
        for d in DemoObject::ALL {
            let m = d.mesh();
            m.validate().unwrap();
            let t = Topology::of(&m);
            assert!(t.watertight && t.consistently_oriented, "{d:?}: {t:?}");
            assert_eq!(t.degenerate_triangles, 0);
            let b = m.bounding_box().unwrap();
            assert!((b.size() - d.size()).norm() < 1e-6);
            // Normals agree with the winding (outward).
            let computed = {
                let mut c = m.clone();
                c.normals = None;
                c
            };
            for t in &computed.triangles {
                let p = t.map(|v| m.positions[m.vertex_position[v as usize] as usize]);
                let n = (p[1] - p[0]).cross(&(p[2] - p[0]));
                assert!(n.dot(&m.normals.as_ref().unwrap()[t[0] as usize]) > 0.0);
            }
        }
        let [nx, ny, nz] = DemoObject::Sponge.cells();
        let expected = 2 * (nx * ny + ny * nz + nx * nz) + 2;
        assert_eq!(DemoObject::Sponge.mesh().positions.len() as u32, expected);
    }

    #[test]
    fn no_rotation_of_the_box_onto_itself_preserves_the_colouring() {
        // Rotations mapping the axis-aligned box onto itself are signed permutation matrices with
        // determinant +1 that keep each edge length. Face index of (axis, sign): 2*axis + (sign<0).
        let size = DemoObject::Box.size();
        let perms = [
            [0, 1, 2],
            [0, 2, 1],
            [1, 0, 2],
            [1, 2, 0],
            [2, 0, 1],
            [2, 1, 0],
        ];
        let mut symmetries = 0;
        for p in perms {
            for signs in 0..8u32 {
                let s: [f32; 3] =
                    std::array::from_fn(|k| if signs >> k & 1 == 1 { -1.0 } else { 1.0 });
                let m = nalgebra::Matrix3::from_fn(|r, c| if p[r] == c { s[r] } else { 0.0 });
                if (m.determinant() - 1.0).abs() > 1e-6 {
                    continue;
                }
                let mapped = (m * size).abs();
                if (mapped - size).norm() > 1e-9 {
                    continue;
                }
                symmetries += 1;
                // Face (axis c, sign) goes to (axis r where p[r]==c, sign*s[r]).
                let mut preserved = true;
                for c in 0..3 {
                    let r = (0..3).find(|&r| p[r] == c).unwrap();
                    for sign in [1.0f32, -1.0] {
                        let from = 2 * c + usize::from(sign < 0.0);
                        let to = 2 * r + usize::from(sign * s[r] < 0.0);
                        preserved &= FACE_COLOURS[from] == FACE_COLOURS[to];
                    }
                }
                let identity = m == nalgebra::Matrix3::identity();
                assert_eq!(preserved, identity, "rotation {m} preserves the colouring");
            }
        }
        assert_eq!(
            symmetries, 4,
            "a box with three distinct edge lengths has 4 rotational symmetries"
        );
    }
}
