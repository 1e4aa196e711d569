//! The prop's render mesh through the C API: what `model.glb` holds, per render vertex (a
//! position shared by vertices split at texture seams appears once per vertex), in the pose's
//! object frame (metres; the camera convention of docs/design.md: a right-handed frame, so an
//! engine with another handedness converts positions and flips the winding).

use super::api::{err, VrpProp};
use super::{boundary, VrpStatus};
use std::panic::AssertUnwindSafe;

/// Sizes of a prop's render mesh, for [`vrp_prop_mesh_copy`] and friends.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct VrpMeshCounts {
    /// Render vertices.
    pub vertices: usize,
    /// Triangles (3 indices each, counter-clockwise seen from outside).
    pub triangles: usize,
    /// Morph targets (the blendshapes `pc1+`, `pc1-`, ... in [`vrp_prop_blendshape_name`]
    /// order).
    pub morph_targets: usize,
    /// 1 when the mesh has normals.
    pub has_normals: i32,
    /// 1 when it has texture coordinates.
    pub has_uvs: i32,
    /// Base-colour texture size, pixels (0 x 0 without one).
    pub texture_width: u32,
    /// See `texture_width`.
    pub texture_height: u32,
}

fn prop<'a>(p: *const VrpProp, what: &str) -> Result<&'a crate::prop::Prop, super::FfiError> {
    // SAFETY: NULL or live by the caller's contract.
    match unsafe { p.as_ref() } {
        Some(p) => Ok(&p.inner),
        None => Err(err(
            VrpStatus::NullArgument,
            format!("{what}: prop is NULL"),
        )),
    }
}

/// Writes `src` to `dst` (NULL-checked) when it holds at least `src.len()` values.
///
/// # Safety
/// `dst` NULL or `capacity` writable values.
unsafe fn put<T: Copy>(
    src: &[T],
    dst: *mut T,
    capacity: usize,
    what: &str,
) -> Result<(), super::FfiError> {
    if src.is_empty() {
        return Ok(());
    }
    if dst.is_null() {
        return Err(err(VrpStatus::NullArgument, format!("{what} is NULL")));
    }
    if capacity < src.len() {
        return Err(err(
            VrpStatus::BufferTooSmall,
            format!("{what} holds {capacity} values, {} are needed", src.len()),
        ));
    }
    // SAFETY: `capacity >= src.len()` writable values by contract.
    unsafe { std::ptr::copy_nonoverlapping(src.as_ptr(), dst, src.len()) };
    Ok(())
}

/// The sizes of the prop's render mesh into `*out`. Thread-safe.
///
/// # Safety
/// `prop` NULL or live; `out` NULL or writable.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_mesh_counts(
    prop: *const VrpProp,
    out: *mut VrpMeshCounts,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, out));
    boundary(move || {
        let (p, out) = *a;
        let m = &self::prop(p, "vrp_prop_mesh_counts")?.mesh;
        if out.is_null() {
            return Err(err(
                VrpStatus::NullArgument,
                "vrp_prop_mesh_counts: out is NULL",
            ));
        }
        let (w, h) = m
            .texture
            .as_ref()
            .map_or((0, 0), |t| (t.image.width(), t.image.height()));
        // SAFETY: checked non-null; writable by contract.
        unsafe {
            *out = VrpMeshCounts {
                vertices: m.vertex_position.len(),
                triangles: m.triangles.len(),
                morph_targets: m.morph_targets.len(),
                has_normals: i32::from(m.normals.is_some()),
                has_uvs: i32::from(m.uvs.is_some()),
                texture_width: w,
                texture_height: h,
            }
        };
        Ok(())
    })
}

/// Copies the render mesh: `positions` (3 floats a vertex, metres), `normals` (3 a vertex;
/// NULL skips them, and must be NULL-able when the mesh has none), `uvs` (2 a vertex, glTF's
/// convention: v down; NULL skips them) and `indices` (3 a triangle). Capacities are in
/// vertices and triangles. Errors: `VRP_STATUS_BUFFER_TOO_SMALL` when a capacity is under the
/// counts of [`vrp_prop_mesh_counts`] (nothing written). Thread-safe.
///
/// # Safety
/// `prop` NULL or live; each array NULL or as large as its capacity says.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_mesh_copy(
    prop: *const VrpProp,
    positions: *mut f32,
    normals: *mut f32,
    uvs: *mut f32,
    indices: *mut u32,
    vertex_capacity: usize,
    triangle_capacity: usize,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, positions, normals, uvs, indices));
    boundary(move || {
        let (p, pos, nrm, uv, idx) = *a;
        let m = &self::prop(p, "vrp_prop_mesh_copy")?.mesh;
        let v = m.vertex_position.len();
        if vertex_capacity < v || triangle_capacity < m.triangles.len() {
            return Err(err(
                VrpStatus::BufferTooSmall,
                format!(
                    "the buffers hold {vertex_capacity} vertices and {triangle_capacity} \
                     triangles; the mesh has {v} and {}",
                    m.triangles.len()
                ),
            ));
        }
        let flat_pos: Vec<f32> = m
            .render_positions()
            .iter()
            .flat_map(|p| [p.x, p.y, p.z])
            .collect();
        let flat_idx: Vec<u32> = m.triangles.iter().flatten().copied().collect();
        // SAFETY (all puts): the capacities were checked above; the arrays' sizes by contract.
        unsafe {
            put(&flat_pos, pos, 3 * vertex_capacity, "positions")?;
            put(&flat_idx, idx, 3 * triangle_capacity, "indices")?;
            if let (Some(n), false) = (&m.normals, nrm.is_null()) {
                let f: Vec<f32> = n.iter().flat_map(|n| [n.x, n.y, n.z]).collect();
                put(&f, nrm, 3 * vertex_capacity, "normals")?;
            }
            if let (Some(t), false) = (&m.uvs, uv.is_null()) {
                let f: Vec<f32> = t.iter().flatten().copied().collect();
                put(&f, uv, 2 * vertex_capacity, "uvs")?;
            }
        }
        Ok(())
    })
}

/// Copies morph target `index`'s deltas, 3 floats a render vertex (metres): the deformed mesh
/// at blend weights `w` is `positions + sum_k w_k deltas_k`. Thread-safe.
///
/// # Safety
/// `prop` NULL or live; `deltas` NULL or `3 * vertex_capacity` writable floats.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_morph_target_copy(
    prop: *const VrpProp,
    index: u32,
    deltas: *mut f32,
    vertex_capacity: usize,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, deltas));
    boundary(move || {
        let (p, d) = *a;
        let m = &self::prop(p, "vrp_prop_morph_target_copy")?.mesh;
        let Some(t) = m.morph_targets.get(index as usize) else {
            return Err(err(
                VrpStatus::InvalidArgument,
                format!(
                    "morph target {index}: the prop has {}",
                    m.morph_targets.len()
                ),
            ));
        };
        let v = m.vertex_position.len();
        if vertex_capacity < v {
            return Err(err(
                VrpStatus::BufferTooSmall,
                format!("deltas hold {vertex_capacity} vertices, the mesh has {v}"),
            ));
        }
        let f: Vec<f32> = m
            .vertex_position
            .iter()
            .flat_map(|&i| {
                let d = t.deltas[i as usize];
                [d.x, d.y, d.z]
            })
            .collect();
        // SAFETY: the capacity was checked; the array's size by contract.
        unsafe { put(&f, d, 3 * vertex_capacity, "deltas") }
    })
}

/// Copies the base-colour texture as RGBA8 rows, top row first (`4 * width * height` bytes;
/// `len` is the buffer's size in bytes). Errors: `VRP_STATUS_NOT_AVAILABLE` without a texture,
/// `VRP_STATUS_BUFFER_TOO_SMALL` for a short buffer. Thread-safe.
///
/// # Safety
/// `prop` NULL or live; `rgba` NULL or `len` writable bytes.
#[no_mangle]
pub unsafe extern "C" fn vrp_prop_texture_copy(
    prop: *const VrpProp,
    rgba: *mut u8,
    len: usize,
) -> VrpStatus {
    let a = AssertUnwindSafe((prop, rgba));
    boundary(move || {
        let (p, out) = *a;
        let m = &self::prop(p, "vrp_prop_texture_copy")?.mesh;
        let Some(t) = &m.texture else {
            return Err(err(VrpStatus::NotAvailable, "the prop has no texture"));
        };
        let rgba: Vec<u8> = t
            .image
            .pixels()
            .flat_map(|p| [p[0], p[1], p[2], 255])
            .collect();
        // SAFETY: `put` checks `len` against the size; the buffer's size by contract.
        unsafe { put(&rgba, out, len, "rgba") }
    })
}
