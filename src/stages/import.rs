//! The import stage: a scan (OBJ, PLY, glTF, GLB) to the pipeline's mesh, in metres, recentred,
//! and refused when it is far outside hand size (a scan in millimetres read as metres).

use super::{io, stage_err, StageError};
use crate::mesh::{self, ImportOptions, Mesh};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// `[import]` settings, and `vrprops import`'s flags.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, clap::Args)]
#[serde(default, deny_unknown_fields)]
pub struct Settings {
    /// Metres per mesh unit: every coordinate is multiplied by it (0.001 for a scan in
    /// millimetres).
    #[arg(long, default_value_t = Settings::default().scale)]
    pub scale: f32,
    /// Move the bounding-box centre to the origin (`--recentre false` keeps the scan's origin).
    #[arg(long, default_value_t = Settings::default().recentre, num_args = 0..=1,
          default_missing_value = "true", action = clap::ArgAction::Set)]
    pub recentre: bool,
    /// Base-colour texture image (PNG/JPEG) for a mesh whose file names none (OBJ without MTL).
    #[arg(long)]
    pub texture: Option<PathBuf>,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            scale: 1.0,
            recentre: true,
            texture: None,
        }
    }
}

impl From<&Settings> for ImportOptions {
    fn from(s: &Settings) -> Self {
        ImportOptions {
            scale: s.scale,
            recentre: s.recentre,
            texture: s.texture.clone(),
        }
    }
}

/// What the import made (`import.stage.json`'s summary, `vrprops import`'s JSON line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// The scan.
    pub source: PathBuf,
    /// Vertices of the imported mesh.
    pub vertices: usize,
    /// Triangles.
    pub triangles: usize,
    /// Bounding-box size, metres (x, y, z).
    pub size_m: [f32; 3],
    /// What the importer warned about.
    pub warnings: Vec<String>,
}

/// An imported scan: the mesh, its GLB bytes (what `mesh.glb` holds; the build hashes them)
/// and the report.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The mesh, metres.
    pub mesh: Mesh,
    /// The mesh as GLB.
    pub glb: Vec<u8>,
    /// Counts, size and warnings.
    pub report: Report,
}

/// Reads and checks a scan: the import proper, without writing anything.
pub fn read(source: &Path, settings: &Settings) -> Result<Imported, StageError> {
    let err = stage_err("import");
    let imported = mesh::load(source, &settings.into()).map_err(|e| err(&e))?;
    check_size(&imported.mesh, settings.scale)?;
    let glb = mesh::write_glb_bytes(&imported.mesh).map_err(|e| err(&e))?;
    let report = Report {
        source: source.to_path_buf(),
        vertices: imported.mesh.positions.len(),
        triangles: imported.mesh.triangles.len(),
        size_m: imported
            .mesh
            .bounding_box()
            .map_or([0.0; 3], |b| (b.max - b.min).into()),
        warnings: imported.warnings,
    };
    Ok(Imported {
        mesh: imported.mesh,
        glb,
        report,
    })
}

/// `vrprops import`: reads `source` and writes the mesh to `output` (GLB, or PLY by its
/// extension), atomically.
pub fn run(source: &Path, output: &Path, settings: &Settings) -> Result<Report, StageError> {
    let imported = read(source, settings)?;
    if output.extension().and_then(|e| e.to_str()) == Some("glb") {
        crate::fsio::write_atomic(output, &imported.glb).map_err(|e| io(output, e))?;
    } else {
        mesh::save(&imported.mesh, output).map_err(|e| stage_err("import")(&e))?;
    }
    Ok(imported.report)
}

/// `v` with at most 4 significant digits, no trailing zeros (a scale a person types: 0.3, not
/// 0.29999998).
fn short(v: f64) -> String {
    if !v.is_finite() || v == 0.0 {
        return format!("{v}");
    }
    let digits = (3 - v.abs().log10().floor() as i32).clamp(0, 12) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Props are held in a hand: the imported mesh's largest side must be 2 cm to 1 m.
pub const HAND_SIZE_M: std::ops::RangeInclusive<f32> = 0.02..=1.0;

/// Refuses a mesh far outside hand size (a scan in millimetres or centimetres, read as metres)
/// before the FEM runs, with its measured size and the `[import] scale` that would fix it.
/// `scale` is the one the import applied.
pub fn check_size(m: &Mesh, scale: f32) -> Result<(), StageError> {
    let Some(b) = m.bounding_box() else {
        return Err(StageError::Invalid(format!(
            "the mesh has no positions (after [import] scale = {scale}): it has no extent; \
             check the file"
        )));
    };
    let (lo, hi) = (b.min, b.max);
    let side = (hi - lo).max();
    if HAND_SIZE_M.contains(&side) {
        return Ok(());
    }
    let size = format!(
        "the mesh measures {:.3} x {:.3} x {:.3} (after [import] scale = {scale}), read as metres",
        hi.x - lo.x,
        hi.y - lo.y,
        hi.z - lo.z
    );
    if !side.is_finite() || side <= 0.0 {
        return Err(StageError::Invalid(format!(
            "{size}: it has no extent; check the file"
        )));
    }
    // The unit conversions that bring it to hand size, then a scale to 10 cm.
    let fits: Vec<String> = [
        ("millimetres", 0.001f32),
        ("centimetres", 0.01),
        ("inches", 0.0254),
    ]
    .iter()
    .filter(|(_, f)| HAND_SIZE_M.contains(&(side * f)))
    .map(|(u, f)| {
        format!(
            "in {u}, set [import] scale = {} ({:.3} m)",
            short(f64::from(scale) * f64::from(*f)),
            side * f
        )
    })
    .collect();
    let to_10cm = short(f64::from(scale) * 0.1 / f64::from(side));
    let advice = if fits.is_empty() {
        format!("set [import] scale = {to_10cm} for a 10 cm prop")
    } else {
        format!(
            "if the scan is {}; or set [import] scale = {to_10cm} for a 10 cm prop",
            fits.join("; if ")
        )
    };
    Err(StageError::Invalid(format!(
        "{size}: a prop's largest side must be {} to {} m; {advice} (in build.toml or \
         `--scale`, or the Unity window's units)",
        HAND_SIZE_M.start(),
        HAND_SIZE_M.end()
    )))
}

#[cfg(test)]
mod tests {
    #[test]
    fn suggested_scales_read_as_a_person_types_them() {
        assert_eq!(super::short(f64::from(30.0f32) * f64::from(0.01f32)), "0.3");
        assert_eq!(super::short(0.833_333_3), "0.8333");
        assert_eq!(super::short(1.0), "1");
        assert_eq!(super::short(25.4), "25.4");
        assert_eq!(super::short(0.000_254), "0.000254");
    }
}
