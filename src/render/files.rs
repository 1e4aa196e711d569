//! `vrprops render`: one view of a prop written as image files (RGB PNG, 16-bit depth PNG in
//! millimetres, mask PNG), the D435 colour camera's intrinsics.

use super::{deform, render, Pose, RenderError, RenderOptions};
use crate::math::{Quat, Vec3};
use std::path::PathBuf;

/// What to render and where.
#[derive(Debug, Clone, clap::Args)]
pub struct RenderArgs {
    /// The model (GLB with morph targets, or any mesh; read as it is, in metres).
    pub model: PathBuf,
    /// Object-to-camera rotation as a quaternion qx,qy,qz,qw (normalised here).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.0, 0.0, 0.0, 1.0])]
    pub rotation: Vec<f32>,
    /// Object-to-camera translation x,y,z in metres (camera frame: x right, y down, z forward).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true, default_values_t = [0.0, 0.0, 0.5])]
    pub translation: Vec<f32>,
    /// Morph-target weights w1,w2,... in [0, 1].
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub weights: Vec<f32>,
    /// Output RGB PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Output 16-bit depth PNG (millimetres).
    #[arg(long)]
    pub depth: Option<PathBuf>,
    /// Output mask PNG.
    #[arg(long)]
    pub mask: Option<PathBuf>,
}

impl RenderArgs {
    /// Renders and writes the files; returns the line to print.
    pub fn run(&self) -> Result<String, RenderError> {
        let bad = |m: String| RenderError::Invalid(m);
        let ([qx, qy, qz, qw], [x, y, z]) = (
            <[f32; 4]>::try_from(self.rotation.as_slice())
                .map_err(|_| bad("--rotation takes qx,qy,qz,qw".into()))?,
            <[f32; 3]>::try_from(self.translation.as_slice())
                .map_err(|_| bad("--translation takes x,y,z".into()))?,
        );
        let q = nalgebra::Quaternion::new(qw, qx, qy, qz);
        if !(q.norm() > 1e-6 && q.norm().is_finite()) {
            return Err(bad(format!(
                "--rotation {:?} is not a rotation quaternion (qx,qy,qz,qw)",
                self.rotation
            )));
        }
        let m = crate::mesh::load(&self.model, &Default::default())
            .map_err(|e| bad(e.to_string()))?
            .mesh;
        let pose = Pose {
            rotation: Quat::from_quaternion(q),
            translation: Vec3::new(x, y, z),
        };
        let k = crate::camera::Intrinsics::d435_colour();
        let p = deform(&m, &self.weights)?;
        let f = render(&m, Some(&p), &pose, &k, &RenderOptions::default())?;
        let write = |path: &std::path::Path, img: image::DynamicImage| {
            crate::fsio::write_png(path, &img)
                .map_err(|e| bad(format!("writing {}: {e}", path.display())))
        };
        let size = || bad("frame size".into());
        let rgb = image::RgbImage::from_raw(f.width, f.height, f.rgb.clone()).ok_or_else(size)?;
        write(&self.output, rgb.into())?;
        if let Some(d) = &self.depth {
            let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
                f.width,
                f.height,
                f.depth.clone(),
            )
            .ok_or_else(size)?;
            write(d, image::DynamicImage::ImageLuma16(img))?;
        }
        if let Some(mk) = &self.mask {
            let img =
                image::GrayImage::from_raw(f.width, f.height, f.mask.clone()).ok_or_else(size)?;
            write(mk, img.into())?;
        }
        let covered = f.mask.iter().filter(|&&v| v != 0).count();
        Ok(format!(
            "wrote {} ({}x{}, {covered} object pixels)",
            self.output.display(),
            f.width,
            f.height
        ))
    }
}
