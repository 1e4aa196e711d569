//! Wavefront OBJ reader (with MTL base colours and `map_Kd` textures).
//!
//! Written here rather than with `tobj` because vrprops needs what `tobj` does not give: the line
//! of every error, UTF-8 and finiteness checks, the `v x y z r g b` colour extension with a
//! 0-255 fallback, and render vertices split exactly at (position, uv, normal, colour) seams with
//! the map back to the file's positions.

use super::{
    decode_texture, resolve_relative, Imported, Location, Mesh, MeshError, Problem, ResourceLoader,
    MAX_TRIANGLES, MAX_VERTICES,
};
use crate::math::Vec3;
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// Calls `f(line_number, text)` for each logical line of `bytes` (1-based numbers, `\r\n` and
/// `\` continuations handled, comments after `#` removed).
fn for_each_line(
    bytes: &[u8],
    path: &Path,
    mut f: impl FnMut(usize, &str) -> Result<(), MeshError>,
) -> Result<(), MeshError> {
    let mut pending = String::new();
    let mut pending_start = 0usize;
    for (i, raw) in bytes.split(|&b| b == b'\n').enumerate() {
        let line_no = i + 1;
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        let text = std::str::from_utf8(raw).map_err(|e| {
            MeshError::format(
                path,
                Location::Line(line_no),
                Problem::NotUtf8,
                format!(
                    "text is not UTF-8 (invalid byte at column {}); re-save the file as UTF-8",
                    e.valid_up_to() + 1
                ),
            )
        })?;
        if let Some(cont) = text.strip_suffix('\\') {
            if pending.is_empty() {
                pending_start = line_no;
            }
            pending.push_str(cont);
            pending.push(' ');
            continue;
        }
        let (number, full): (usize, &str) = if pending.is_empty() {
            (line_no, text)
        } else {
            pending.push_str(text);
            (pending_start, pending.as_str())
        };
        let content = match full.find('#') {
            Some(c) => &full[..c],
            None => full,
        };
        f(number, content)?;
        pending.clear();
    }
    if !pending.is_empty() {
        let content = pending.clone();
        f(pending_start, &content)?;
    }
    Ok(())
}

fn parse_f32(tok: &str, path: &Path, line: usize, what: &str) -> Result<f32, MeshError> {
    let v: f32 = tok.parse().map_err(|_| {
        MeshError::format(
            path,
            Location::Line(line),
            Problem::Syntax,
            format!("'{tok}' is not a number ({what})"),
        )
    })?;
    if !v.is_finite() {
        return Err(MeshError::format(
            path,
            Location::Line(line),
            Problem::NonFinite,
            format!("{what} is '{tok}', not a finite number; fix or remove this vertex"),
        ));
    }
    Ok(v)
}

fn numbers<const N: usize>(
    toks: &[&str],
    path: &Path,
    line: usize,
    what: &str,
) -> Result<[f32; N], MeshError> {
    let mut out = [0.0; N];
    for (o, t) in out.iter_mut().zip(toks) {
        *o = parse_f32(t, path, line, what)?;
    }
    Ok(out)
}

/// An OBJ index resolved to 0-based (negative indices are relative to the current count).
fn resolve_index(
    tok: &str,
    count: usize,
    path: &Path,
    line: usize,
    what: &str,
) -> Result<u32, MeshError> {
    let i: i64 = tok.parse().map_err(|_| {
        MeshError::format(
            path,
            Location::Line(line),
            Problem::Syntax,
            format!("'{tok}' is not a {what} index"),
        )
    })?;
    let resolved = if i > 0 {
        i - 1
    } else if i < 0 {
        count as i64 + i
    } else {
        return Err(MeshError::format(
            path,
            Location::Line(line),
            Problem::IndexOutOfRange,
            format!("{what} index 0 is invalid (OBJ indices start at 1)"),
        ));
    };
    if resolved < 0 || resolved >= MAX_VERTICES as i64 {
        return Err(MeshError::format(
            path,
            Location::Line(line),
            Problem::IndexOutOfRange,
            format!("{what} index {i} is out of range ({count} defined so far)"),
        ));
    }
    Ok(resolved as u32)
}

const NONE: u32 = u32::MAX;

struct Face {
    first: usize,
    len: usize,
    material: u32,
    line: usize,
}

#[derive(Default)]
struct Material {
    kd: Option<[f32; 3]>,
    map_kd: Option<(String, PathBuf, usize)>,
}

/// Parses an OBJ file held in `bytes`; `path` names it in messages and anchors relative
/// `mtllib` references, which `loader` opens.
pub fn read_obj_bytes(
    bytes: &[u8],
    path: &Path,
    loader: &dyn ResourceLoader,
) -> Result<Imported, MeshError> {
    let mut warnings = Vec::new();
    let mut positions: Vec<Vec3> = Vec::new();
    let mut vcolours: Vec<[f32; 3]> = Vec::new();
    let mut first_uncoloured: Option<usize> = None;
    let mut first_coloured: Option<usize> = None;
    let mut texcoords: Vec<[f32; 2]> = Vec::new();
    let mut normals: Vec<Vec3> = Vec::new();
    let mut corners: Vec<[u32; 3]> = Vec::new();
    let mut faces: Vec<Face> = Vec::new();
    let mut mtllibs: Vec<(String, usize)> = Vec::new();
    let mut material_names: Vec<String> = Vec::new();
    // Name to index: a file of a million distinct `usemtl` lines must not cost 10^12 compares.
    let mut material_index: HashMap<String, u32> = HashMap::new();
    let mut current_material = NONE;
    let mut ignored_elements = 0usize;

    for_each_line(bytes, path, |line, text| {
        let mut it = text.split_ascii_whitespace();
        let Some(key) = it.next() else { return Ok(()) };
        let toks: Vec<&str> = it.collect();
        let loc = Location::Line(line);
        match key {
            "v" => {
                if positions.len() >= MAX_VERTICES {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::TooLarge,
                        format!("more than {MAX_VERTICES} vertices"),
                    ));
                }
                match toks.len() {
                    3 | 4 => {
                        let [x, y, z] = numbers::<3>(&toks, path, line, "vertex coordinate")?;
                        positions.push(Vec3::new(x, y, z));
                        first_uncoloured.get_or_insert(line);
                    }
                    6 | 7 => {
                        let [x, y, z] = numbers::<3>(&toks, path, line, "vertex coordinate")?;
                        let c = numbers::<3>(&toks[3..], path, line, "vertex colour")?;
                        positions.push(Vec3::new(x, y, z));
                        vcolours.push(c);
                        first_coloured.get_or_insert(line);
                    }
                    n => {
                        return Err(MeshError::format(
                            path,
                            loc,
                            Problem::Syntax,
                            format!("'v' needs 3 numbers (x y z) or 6 (x y z r g b), found {n}"),
                        ));
                    }
                }
            }
            "vt" => {
                if toks.is_empty() || toks.len() > 3 {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::Syntax,
                        format!("'vt' needs 1 to 3 numbers (u v [w]), found {}", toks.len()),
                    ));
                }
                if texcoords.len() >= MAX_VERTICES {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::TooLarge,
                        format!("more than {MAX_VERTICES} texture coordinates"),
                    ));
                }
                let u = parse_f32(toks[0], path, line, "texture coordinate")?;
                let v = match toks.get(1) {
                    Some(t) => parse_f32(t, path, line, "texture coordinate")?,
                    None => 0.0,
                };
                // OBJ's v grows upwards from the bottom of the image; glTF's downwards from the top.
                texcoords.push([u, 1.0 - v]);
            }
            "vn" => {
                if toks.len() != 3 {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::Syntax,
                        format!("'vn' needs 3 numbers, found {}", toks.len()),
                    ));
                }
                if normals.len() >= MAX_VERTICES {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::TooLarge,
                        format!("more than {MAX_VERTICES} normals"),
                    ));
                }
                let [x, y, z] = numbers::<3>(&toks, path, line, "normal")?;
                normals.push(Vec3::new(x, y, z));
            }
            "f" => {
                if toks.len() < 3 {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::Syntax,
                        format!("a face needs at least 3 vertices, found {}", toks.len()),
                    ));
                }
                if faces.len() >= MAX_TRIANGLES {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::TooLarge,
                        format!("more than {MAX_TRIANGLES} faces"),
                    ));
                }
                let first = corners.len();
                for t in &toks {
                    let mut parts = t.split('/');
                    let v = parts.next().unwrap_or("");
                    let vt = parts.next().unwrap_or("");
                    let vn = parts.next().unwrap_or("");
                    if parts.next().is_some() {
                        return Err(MeshError::format(
                            path,
                            loc,
                            Problem::Syntax,
                            format!("face corner '{t}' has more than v/vt/vn"),
                        ));
                    }
                    let vi = resolve_index(v, positions.len(), path, line, "vertex")?;
                    let ti = if vt.is_empty() {
                        NONE
                    } else {
                        resolve_index(vt, texcoords.len(), path, line, "texture coordinate")?
                    };
                    let ni = if vn.is_empty() {
                        NONE
                    } else {
                        resolve_index(vn, normals.len(), path, line, "normal")?
                    };
                    corners.push([vi, ti, ni]);
                }
                faces.push(Face {
                    first,
                    len: toks.len(),
                    material: current_material,
                    line,
                });
            }
            "mtllib" => {
                if toks.is_empty() {
                    return Err(MeshError::format(
                        path,
                        loc,
                        Problem::Syntax,
                        "'mtllib' needs a file name",
                    ));
                }
                // File names may contain spaces; most exporters write one library per line.
                mtllibs.push((toks.join(" "), line));
            }
            "usemtl" => {
                let name = toks.join(" ");
                let next = material_names.len() as u32;
                current_material = *material_index.entry(name.clone()).or_insert_with(|| {
                    material_names.push(name);
                    next
                });
            }
            "l" | "p" => ignored_elements += 1,
            _ => {}
        }
        Ok(())
    })?;

    if ignored_elements > 0 {
        warnings.push(format!(
            "'{}': {ignored_elements} line/point elements ignored (a prop is a surface)",
            path.display()
        ));
    }
    if faces.is_empty() {
        return Err(MeshError::NoFaces {
            path: path.to_path_buf(),
        });
    }
    // Positive indices may refer forward; check them all now that every vertex is known.
    for f in &faces {
        for c in &corners[f.first..f.first + f.len] {
            let bad = |i: u32, n: usize| i != NONE && i as usize >= n;
            let (what, idx, n) = if bad(c[0], positions.len()) {
                ("vertex", c[0], positions.len())
            } else if bad(c[1], texcoords.len()) {
                ("texture coordinate", c[1], texcoords.len())
            } else if bad(c[2], normals.len()) {
                ("normal", c[2], normals.len())
            } else {
                continue;
            };
            return Err(MeshError::format(
                path,
                Location::Line(f.line),
                Problem::IndexOutOfRange,
                format!(
                    "{what} index {} is out of range: the file defines {n}",
                    idx as u64 + 1
                ),
            ));
        }
    }

    // Vertex colours: all or none, in [0, 1] (or 0-255, rescaled with a warning).
    let has_colours = !vcolours.is_empty();
    if has_colours && vcolours.len() != positions.len() {
        let line = first_uncoloured.max(first_coloured).unwrap_or(0);
        return Err(MeshError::format(path, Location::Line(line), Problem::Inconsistent,
            "some vertices have colours (v x y z r g b) and others not; give every vertex a colour or none"));
    }
    if has_colours {
        let max = vcolours.iter().flatten().fold(0.0f32, |a, &b| a.max(b));
        let min = vcolours
            .iter()
            .flatten()
            .fold(f32::INFINITY, |a, &b| a.min(b));
        if min < 0.0 || max > 255.0 {
            return Err(MeshError::format(
                path,
                Location::File,
                Problem::Syntax,
                format!(
                    "vertex colours range from {min} to {max}; they must lie in [0, 1] (or 0-255)"
                ),
            ));
        }
        if max > 1.0 {
            warnings.push(format!(
                "'{}': vertex colours exceed 1, read as 0-255 values",
                path.display()
            ));
            for c in vcolours.iter_mut().flatten() {
                *c /= 255.0;
            }
        }
    }

    // Materials.
    let mut materials: HashMap<String, Material> = HashMap::new();
    for (lib, line) in &mtllibs {
        let mtl_path = resolve_relative(path, lib).map_err(|m| {
            MeshError::format(
                path,
                Location::Line(*line),
                Problem::Unsupported,
                format!("mtllib {m}"),
            )
        })?;
        let mtl_bytes = loader
            .load(&mtl_path)
            .map_err(|source| MeshError::MissingFile {
                path: path.to_path_buf(),
                location: Location::Line(*line),
                missing: mtl_path.clone(),
                source,
            })?;
        parse_mtl(&mtl_bytes, &mtl_path, &mut materials)?;
    }
    let used: Vec<bool> = {
        let mut u = vec![false; material_names.len()];
        for f in &faces {
            if f.material != NONE {
                u[f.material as usize] = true;
            }
        }
        u
    };
    let mut textures: Vec<&(String, PathBuf, usize)> = Vec::new();
    let mut kds: Vec<Option<[f32; 3]>> = vec![None; material_names.len()];
    for (i, name) in material_names.iter().enumerate() {
        if !used[i] {
            continue;
        }
        match materials.get(name) {
            Some(m) => {
                if let Some(t) = &m.map_kd {
                    if !textures.iter().any(|x| x.0 == t.0) {
                        textures.push(t);
                    }
                }
                kds[i] = m.kd;
            }
            None if !mtllibs.is_empty() => warnings.push(format!(
                "'{}': material '{name}' is used but defined in no material library",
                path.display()
            )),
            None => {}
        }
    }
    if textures.len() > 1 {
        return Err(MeshError::format(path, Location::File, Problem::Unsupported,
            format!("the materials use {} different textures ({}); a prop carries one base-colour texture: bake them into one atlas (e.g. Blender's Bake) and re-export",
                textures.len(), textures.iter().map(|t| t.0.as_str()).collect::<Vec<_>>().join(", "))));
    }
    let texture = match textures.first() {
        Some((name, mtl_path, line)) => {
            let tex_path = resolve_relative(mtl_path, name).map_err(|m| {
                MeshError::format(
                    mtl_path,
                    Location::Line(*line),
                    Problem::Unsupported,
                    format!("map_Kd {m}"),
                )
            })?;
            let tex_bytes = loader
                .load(&tex_path)
                .map_err(|source| MeshError::MissingFile {
                    path: mtl_path.clone(),
                    location: Location::Line(*line),
                    missing: tex_path.clone(),
                    source,
                })?;
            Some(decode_texture(
                &tex_bytes,
                &tex_path,
                mtl_path,
                Location::Line(*line),
            )?)
        }
        None => None,
    };
    // Bake material colours into vertex colours when they are what distinguishes the parts.
    let mut distinct_kd: Vec<[f32; 3]> = Vec::new();
    for kd in kds.iter().flatten() {
        if !distinct_kd.contains(kd) {
            distinct_kd.push(*kd);
        }
    }
    let bake_kd = !has_colours && texture.is_none() && distinct_kd.len() >= 2;

    // Attribute presence over the corners.
    let with_uv = corners.iter().filter(|c| c[1] != NONE).count();
    let with_vn = corners.iter().filter(|c| c[2] != NONE).count();
    let use_uv = with_uv > 0;
    if use_uv && with_uv < corners.len() {
        warnings.push(format!(
            "'{}': {} face corners have no texture coordinate; they get (0, 0)",
            path.display(),
            corners.len() - with_uv
        ));
    }
    let mut use_vn = with_vn == corners.len();
    if with_vn > 0 && !use_vn {
        warnings.push(format!("'{}': only some face corners have normals; normals dropped (they are recomputed where needed)", path.display()));
    }
    if use_vn && normals.iter().any(|n| n.norm_squared() == 0.0) {
        warnings.push(format!(
            "'{}': a normal has zero length; normals dropped",
            path.display()
        ));
        use_vn = false;
    }
    if texture.is_some() && !use_uv {
        return Err(MeshError::format(path, Location::File, Problem::Inconsistent,
            "the material has a texture (map_Kd) but the faces have no texture coordinates (f v/vt); re-export with UVs"));
    }

    // Positions used by faces, in file order.
    let mut new_index = vec![NONE; positions.len()];
    for c in &corners {
        new_index[c[0] as usize] = 0;
    }
    let mut kept = Vec::new();
    for (i, ni) in new_index.iter_mut().enumerate() {
        if *ni == 0 {
            *ni = kept.len() as u32;
            kept.push(i);
        }
    }
    let unused = positions.len() - kept.len();
    if unused > 0 {
        warnings.push(format!(
            "'{}': {unused} vertices are used by no face and were dropped",
            path.display()
        ));
    }

    // Render vertices.
    let mut key_to_vertex: HashMap<[u32; 4], u32> = HashMap::new();
    let mut vertex_position = Vec::new();
    let mut uvs = Vec::new();
    let mut vnormals = Vec::new();
    let mut colours = Vec::new();
    let mut triangles = Vec::new();
    triangles
        .try_reserve(corners.len())
        .map_err(|e| MeshError::Invalid(e.to_string()))?;
    let mut corner_vertex = Vec::with_capacity(16);
    for f in &faces {
        corner_vertex.clear();
        for c in &corners[f.first..f.first + f.len] {
            let mat = if bake_kd { f.material } else { NONE };
            let key = [
                c[0],
                if use_uv { c[1] } else { NONE },
                if use_vn { c[2] } else { NONE },
                mat,
            ];
            let next = vertex_position.len() as u32;
            let v = *key_to_vertex.entry(key).or_insert(next);
            if v == next {
                vertex_position.push(new_index[c[0] as usize]);
                if use_uv {
                    uvs.push(if c[1] == NONE {
                        [0.0, 0.0]
                    } else {
                        texcoords[c[1] as usize]
                    });
                }
                if use_vn {
                    vnormals.push(normals[c[2] as usize].normalize());
                }
                if has_colours {
                    colours.push(vcolours[c[0] as usize]);
                } else if bake_kd {
                    colours.push(if mat == NONE {
                        [1.0; 3]
                    } else {
                        kds[mat as usize].unwrap_or([1.0; 3])
                    });
                }
            }
            corner_vertex.push(v);
        }
        // Fan triangulation of the polygon.
        for k in 1..corner_vertex.len() - 1 {
            triangles.push([corner_vertex[0], corner_vertex[k], corner_vertex[k + 1]]);
        }
    }
    if vertex_position.len() > MAX_VERTICES {
        return Err(MeshError::format(
            path,
            Location::File,
            Problem::TooLarge,
            format!("more than {MAX_VERTICES} render vertices"),
        ));
    }
    let mesh = Mesh {
        positions: kept.iter().map(|&i| positions[i]).collect(),
        vertex_position,
        triangles,
        normals: use_vn.then_some(vnormals),
        uvs: use_uv.then_some(uvs),
        colours: (has_colours || bake_kd).then_some(colours),
        texture,
        morph_targets: Vec::new(),
    };
    mesh.validate()?;
    Ok(Imported { mesh, warnings })
}

/// `map_Kd` options and their argument counts (`-o`, `-s`, `-t` take one to three numbers).
fn strip_map_options<'a>(toks: &[&'a str]) -> Vec<&'a str> {
    let mut i = 0;
    while i < toks.len() {
        let n = match toks[i] {
            "-blendu" | "-blendv" | "-cc" | "-clamp" | "-imfchan" | "-type" | "-bm" | "-boost"
            | "-texres" => 1,
            "-mm" => 2,
            "-o" | "-s" | "-t" => {
                let mut k = 0;
                while k < 3
                    && toks
                        .get(i + 1 + k)
                        .is_some_and(|t| t.parse::<f32>().is_ok())
                {
                    k += 1;
                }
                k
            }
            _ => break,
        };
        i += 1 + n;
    }
    toks.get(i..).map(|s| s.to_vec()).unwrap_or_default()
}

fn parse_mtl(
    bytes: &[u8],
    path: &Path,
    out: &mut HashMap<String, Material>,
) -> Result<(), MeshError> {
    let mut current: Option<String> = None;
    for_each_line(bytes, path, |line, text| {
        let mut it = text.split_ascii_whitespace();
        let Some(key) = it.next() else { return Ok(()) };
        let toks: Vec<&str> = it.collect();
        match key {
            "newmtl" => {
                let name = toks.join(" ");
                out.entry(name.clone()).or_default();
                current = Some(name);
            }
            "Kd" => {
                if toks.len() < 3 {
                    return Err(MeshError::format(
                        path,
                        Location::Line(line),
                        Problem::Syntax,
                        "'Kd' needs 3 numbers (r g b)",
                    ));
                }
                let kd = numbers::<3>(&toks, path, line, "diffuse colour")?;
                if kd.iter().any(|c| !(0.0..=1.0).contains(c)) {
                    return Err(MeshError::format(
                        path,
                        Location::Line(line),
                        Problem::Syntax,
                        "'Kd' values must lie in [0, 1]",
                    ));
                }
                if let Some(m) = current.as_ref().and_then(|c| out.get_mut(c)) {
                    m.kd = Some(kd);
                }
            }
            "map_Kd" => {
                let name = strip_map_options(&toks).join(" ");
                if name.is_empty() {
                    return Err(MeshError::format(
                        path,
                        Location::Line(line),
                        Problem::Syntax,
                        "'map_Kd' needs a file name",
                    ));
                }
                if let Some(m) = current.as_ref().and_then(|c| out.get_mut(c)) {
                    m.map_kd = Some((name, path.to_path_buf(), line));
                }
            }
            _ => {}
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::NoResources;

    fn parse(src: &str) -> Result<Imported, MeshError> {
        read_obj_bytes(src.as_bytes(), Path::new("t.obj"), &NoResources)
    }

    #[test]
    fn quad_is_fanned_and_seams_split() {
        let m = parse("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nvt 0.5 0.5\nf 1/1 2/2 3/3 4/4\nf 1/5 3/3 2/2\n").unwrap().mesh;
        assert_eq!(m.positions.len(), 4);
        assert_eq!(m.render_vertex_count(), 5);
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [4, 2, 1]]);
        assert_eq!(m.uvs.as_ref().unwrap()[2], [1.0, 0.0]);
        assert_eq!(m.vertex_position[4], 0);
    }

    #[test]
    fn negative_indices_and_continuations() {
        let m = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 \\\n -2 -1\n")
            .unwrap()
            .mesh;
        assert_eq!(m.triangles, vec![[0, 1, 2]]);
    }

    #[test]
    fn vertex_colours_and_255_scale() {
        let m = parse("v 0 0 0 255 0 0\nv 1 0 0 0 255 0\nv 0 1 0 0 0 255\nf 1 2 3\n").unwrap();
        assert_eq!(m.mesh.colours.unwrap()[1], [0.0, 1.0, 0.0]);
        assert_eq!(m.warnings.len(), 1);
    }

    #[test]
    fn errors_carry_lines() {
        let e = parse("v 0 0 0\nv 1 nan 0\n").unwrap_err();
        assert_eq!(
            (e.problem(), e.location()),
            (Some(Problem::NonFinite), Some(Location::Line(2)))
        );
        let e = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n").unwrap_err();
        assert_eq!(
            (e.problem(), e.location()),
            (Some(Problem::IndexOutOfRange), Some(Location::Line(4)))
        );
        let e = parse("v 0 0 0\nf 0 1 1\n").unwrap_err();
        assert_eq!(e.problem(), Some(Problem::IndexOutOfRange));
        let e = parse("v 0 0 0\nv 1 0 0\n").unwrap_err();
        assert!(matches!(e, MeshError::NoFaces { .. }));
        let e =
            read_obj_bytes(b"v 0 0 0\n# caf\xe9\n", Path::new("t.obj"), &NoResources).unwrap_err();
        assert_eq!(
            (e.problem(), e.location()),
            (Some(Problem::NotUtf8), Some(Location::Line(2)))
        );
        let e = parse("v 0 0 0\nv 1 0 0\nv 0 1 0\nmtllib missing.mtl\nf 1 2 3\n").unwrap_err();
        assert!(
            matches!(
                e,
                MeshError::MissingFile {
                    location: Location::Line(4),
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn map_kd_options_are_skipped() {
        assert_eq!(
            strip_map_options(&["-s", "1", "1", "1", "-bm", "0.5", "my", "tex.png"]),
            vec!["my", "tex.png"]
        );
        assert_eq!(strip_map_options(&["tex.png"]), vec!["tex.png"]);
    }
}
