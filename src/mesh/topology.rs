//! Surface checks reported by `vrprops info`: counts, bounds, edge-manifoldness, watertightness,
//! boundary loops, orientation and degenerate triangles. Topology is computed on positions (so
//! UV seams are not holes).

use super::Mesh;
use crate::math::Vec3;
use serde::Serialize;
use std::collections::HashMap;

/// Topological facts about a mesh, over its positions.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Topology {
    /// Distinct undirected edges.
    pub edges: usize,
    /// Edges used by exactly one triangle.
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Closed chains of boundary edges (holes), counted as connected components of the boundary.
    pub boundary_loops: usize,
    /// No edge is used by more than two triangles.
    pub edge_manifold: bool,
    /// Edge-manifold with no boundary: the surface encloses a volume.
    pub watertight: bool,
    /// Every interior edge is traversed in opposite directions by its two triangles.
    pub consistently_oriented: bool,
    /// Triangles with a repeated position or (near) zero area.
    pub degenerate_triangles: usize,
    /// Connected components of the surface.
    pub components: usize,
    /// Positions that have exactly the same coordinates as an earlier one (unwelded duplicates).
    pub duplicate_positions: usize,
}

/// What `vrprops info` prints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MeshReport {
    /// Unique positions.
    pub positions: usize,
    /// Render vertices (split at UV/normal/colour seams).
    pub render_vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Bounding-box minimum, metres.
    pub bbox_min: [f32; 3],
    /// Bounding-box maximum, metres.
    pub bbox_max: [f32; 3],
    /// Bounding-box size, metres.
    pub size: [f32; 3],
    /// Has texture coordinates.
    pub has_uvs: bool,
    /// Has normals.
    pub has_normals: bool,
    /// Has per-vertex colours.
    pub has_colours: bool,
    /// Texture size in pixels, if there is a texture.
    pub texture: Option<[u32; 2]>,
    /// Morph target names.
    pub morph_targets: Vec<String>,
    /// Topology over positions.
    pub topology: Topology,
}

fn find(parent: &mut [u32], mut x: u32) -> u32 {
    while parent[x as usize] != x {
        parent[x as usize] = parent[parent[x as usize] as usize];
        x = parent[x as usize];
    }
    x
}

fn union(parent: &mut [u32], a: u32, b: u32) {
    let (ra, rb) = (find(parent, a), find(parent, b));
    if ra != rb {
        parent[ra.max(rb) as usize] = ra.min(rb);
    }
}

impl Topology {
    /// Computes the topology of `mesh`.
    pub fn of(mesh: &Mesh) -> Topology {
        let np = mesh.positions.len();
        let diag = mesh.bounding_box().map_or(0.0, |b| b.diagonal());
        let area_eps = (diag * 1e-7).powi(2);
        // Undirected edge -> (uses, uses in a->b direction with a<b).
        let mut edges: HashMap<(u32, u32), (u32, u32)> =
            HashMap::with_capacity(mesh.triangles.len() * 3 / 2 + 1);
        let mut degenerate = 0;
        let mut parent: Vec<u32> = (0..np as u32).collect();
        for t in &mesh.triangles {
            let p = t.map(|v| mesh.vertex_position[v as usize]);
            let (a, b, c) = (
                mesh.positions[p[0] as usize],
                mesh.positions[p[1] as usize],
                mesh.positions[p[2] as usize],
            );
            let area2 = (b - a).cross(&(c - a)).norm_squared() / 4.0;
            if p[0] == p[1] || p[1] == p[2] || p[0] == p[2] || area2 <= area_eps {
                degenerate += 1;
            }
            for k in 0..3 {
                let (u, v) = (p[k], p[(k + 1) % 3]);
                if u == v {
                    continue;
                }
                let e = edges.entry((u.min(v), u.max(v))).or_insert((0, 0));
                e.0 += 1;
                if u < v {
                    e.1 += 1;
                }
                union(&mut parent, u, v);
            }
        }
        let mut boundary = 0;
        let mut non_manifold = 0;
        let mut oriented = true;
        let mut bparent: Vec<u32> = (0..np as u32).collect();
        let mut on_boundary = vec![false; np];
        for (&(u, v), &(uses, forward)) in &edges {
            match uses {
                1 => {
                    boundary += 1;
                    union(&mut bparent, u, v);
                    on_boundary[u as usize] = true;
                    on_boundary[v as usize] = true;
                }
                2 => oriented &= forward == 1,
                _ => non_manifold += 1,
            }
        }
        let loops = (0..np as u32)
            .filter(|&i| on_boundary[i as usize] && find(&mut bparent, i) == i)
            .count();
        let components = (0..np as u32)
            .filter(|&i| find(&mut parent, i) == i)
            .count();
        let mut seen: HashMap<[u32; 3], ()> = HashMap::with_capacity(np);
        let duplicates = mesh
            .positions
            .iter()
            .filter(|p| seen.insert(p.map(f32::to_bits).into(), ()).is_some())
            .count();
        Topology {
            edges: edges.len(),
            boundary_edges: boundary,
            non_manifold_edges: non_manifold,
            boundary_loops: loops,
            edge_manifold: non_manifold == 0,
            watertight: non_manifold == 0 && boundary == 0,
            consistently_oriented: oriented,
            degenerate_triangles: degenerate,
            components,
            duplicate_positions: duplicates,
        }
    }
}

impl MeshReport {
    /// The report for `mesh`.
    pub fn of(mesh: &Mesh) -> MeshReport {
        let b = mesh.bounding_box();
        let (min, max) = b.map_or((Vec3::zeros(), Vec3::zeros()), |b| (b.min, b.max));
        MeshReport {
            positions: mesh.positions.len(),
            render_vertices: mesh.render_vertex_count(),
            triangles: mesh.triangles.len(),
            bbox_min: min.into(),
            bbox_max: max.into(),
            size: (max - min).into(),
            has_uvs: mesh.uvs.is_some(),
            has_normals: mesh.normals.is_some(),
            has_colours: mesh.colours.is_some(),
            texture: mesh
                .texture
                .as_ref()
                .map(|t| [t.image.width(), t.image.height()]),
            morph_targets: mesh.morph_targets.iter().map(|t| t.name.clone()).collect(),
            topology: Topology::of(mesh),
        }
    }

    /// A human-readable rendering, one fact per line.
    pub fn to_text(&self) -> String {
        let t = &self.topology;
        let yes = |b: bool| if b { "yes" } else { "no" };
        let mut s = String::new();
        s += &format!("positions:          {}\n", self.positions);
        s += &format!("render vertices:    {}\n", self.render_vertices);
        s += &format!("triangles:          {}\n", self.triangles);
        s += &format!(
            "bounding box (m):   [{:.4}, {:.4}, {:.4}] .. [{:.4}, {:.4}, {:.4}]\n",
            self.bbox_min[0],
            self.bbox_min[1],
            self.bbox_min[2],
            self.bbox_max[0],
            self.bbox_max[1],
            self.bbox_max[2]
        );
        s += &format!(
            "size (m):           {:.4} x {:.4} x {:.4}\n",
            self.size[0], self.size[1], self.size[2]
        );
        s += &format!("uvs:                {}\n", yes(self.has_uvs));
        s += &format!("normals:            {}\n", yes(self.has_normals));
        s += &format!("vertex colours:     {}\n", yes(self.has_colours));
        s += &format!(
            "texture:            {}\n",
            self.texture
                .map_or("none".to_string(), |[w, h]| format!("{w}x{h}"))
        );
        s += &format!(
            "morph targets:      {}\n",
            if self.morph_targets.is_empty() {
                "none".to_string()
            } else {
                self.morph_targets.join(", ")
            }
        );
        s += &format!(
            "edge-manifold:      {} ({} non-manifold edges)\n",
            yes(t.edge_manifold),
            t.non_manifold_edges
        );
        s += &format!(
            "watertight:         {} ({} boundary edges in {} loops)\n",
            yes(t.watertight),
            t.boundary_edges,
            t.boundary_loops
        );
        s += &format!("oriented:           {}\n", yes(t.consistently_oriented));
        s += &format!("components:         {}\n", t.components);
        s += &format!("degenerate tris:    {}\n", t.degenerate_triangles);
        s += &format!("duplicate positions: {}\n", t.duplicate_positions);
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetra(drop_last: bool) -> Mesh {
        let mut m = Mesh {
            positions: vec![Vec3::zeros(), Vec3::x(), Vec3::y(), Vec3::z()],
            vertex_position: vec![0, 1, 2, 3],
            triangles: vec![[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]],
            ..Default::default()
        };
        if drop_last {
            m.triangles.pop();
        }
        m
    }

    #[test]
    fn closed_tetrahedron_is_watertight() {
        let t = Topology::of(&tetra(false));
        assert!(t.watertight && t.edge_manifold && t.consistently_oriented);
        assert_eq!(
            (
                t.edges,
                t.boundary_loops,
                t.components,
                t.degenerate_triangles
            ),
            (6, 0, 1, 0)
        );
    }

    #[test]
    fn open_tetrahedron_has_one_hole() {
        let t = Topology::of(&tetra(true));
        assert!(!t.watertight && t.edge_manifold);
        assert_eq!((t.boundary_edges, t.boundary_loops), (3, 1));
    }

    #[test]
    fn flipped_triangle_breaks_orientation() {
        let mut m = tetra(false);
        m.triangles[0] = [0, 1, 2];
        assert!(!Topology::of(&m).consistently_oriented);
    }
}
