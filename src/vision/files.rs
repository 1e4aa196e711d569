//! `vrprops palette` and `vrprops preprocess`: the preprocessing on image files, as training
//! and tracking run it on frames.

use super::{
    calibrate::Calibration, calibrate_from_frame, calibrate_from_mesh, preprocess, segment, swatch,
    CalibrateOptions, Classifier, CropRule, Paint, Palette, VisionError,
};
use std::path::{Path, PathBuf};

fn read_rgb(path: &Path) -> Result<image::RgbImage, VisionError> {
    Ok(image::open(path)
        .map_err(|e| VisionError::Invalid(format!("reading {}: {e}", path.display())))?
        .to_rgb8())
}

fn write(path: &Path, img: image::DynamicImage) -> Result<(), VisionError> {
    crate::fsio::write_png(path, &img)
        .map_err(|e| VisionError::Invalid(format!("writing {}: {e}", path.display())))
}

/// The colour classes of an object, from its model or a frame.
#[derive(Debug, Clone, clap::Args)]
pub struct PaletteArgs {
    /// The model (its texture or vertex colours are clustered); not needed with --frame.
    pub model: Option<PathBuf>,
    /// Calibrate from this RGB frame of the real object in front of the green screen.
    #[arg(long)]
    pub frame: Option<PathBuf>,
    /// With --frame: a mask PNG of the object's pixels (default: not the border's colour).
    #[arg(long, requires = "frame")]
    pub mask: Option<PathBuf>,
    /// Most classes.
    #[arg(long, default_value_t = 8)]
    pub max_classes: usize,
    /// Output palette JSON.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Output swatch PNG (top: the colour under full light, bottom: the paint of flattened
    /// images).
    #[arg(long)]
    pub swatch: Option<PathBuf>,
    /// Seed of the colour sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

impl PaletteArgs {
    /// Calibrates and writes the palette (and the swatch).
    pub fn run(&self) -> Result<Calibration, VisionError> {
        let opt = CalibrateOptions {
            max_classes: self.max_classes,
            seed: self.seed,
            ..CalibrateOptions::default()
        };
        let cal = match (&self.frame, &self.model) {
            (Some(f), _) => {
                let img = read_rgb(f)?;
                let mask = match &self.mask {
                    Some(p) => Some(
                        image::open(p)
                            .map_err(|e| {
                                VisionError::Invalid(format!("reading {}: {e}", p.display()))
                            })?
                            .to_luma8()
                            .into_raw(),
                    ),
                    None => None,
                };
                calibrate_from_frame(
                    img.as_raw(),
                    img.width(),
                    img.height(),
                    mask.as_deref(),
                    &opt,
                )?
            }
            (None, Some(m)) => {
                let mesh = crate::mesh::load(m, &Default::default())
                    .map_err(|e| VisionError::Invalid(e.to_string()))?
                    .mesh;
                calibrate_from_mesh(&mesh, &opt)?
            }
            (None, None) => {
                return Err(VisionError::Invalid(
                    "give a MODEL or --frame RGB.png".into(),
                ))
            }
        };
        let json = serde_json::to_vec_pretty(&cal.palette)
            .map_err(|e| VisionError::Invalid(e.to_string()))?;
        crate::fsio::write_atomic(&self.output, &json)
            .map_err(|e| VisionError::Invalid(format!("writing {}: {e}", self.output.display())))?;
        if let Some(sw) = &self.swatch {
            write(sw, swatch(&cal.palette).into())?;
        }
        Ok(cal)
    }
}

/// One frame to the network's input.
#[derive(Debug, Clone, clap::Args)]
pub struct PreprocessArgs {
    /// The RGB frame (PNG/JPEG).
    pub image: PathBuf,
    /// The palette JSON (from `vrprops palette`).
    #[arg(long)]
    pub palette: PathBuf,
    /// Crop rule: adaptive:FACTOR or fixed:PIXELS (the paper: fixed:384).
    #[arg(long, default_value = "adaptive:1.3")]
    pub crop: CropRule,
    /// How object pixels are painted: flat (the class colour, the paper) or shaded.
    #[arg(long, value_enum, default_value_t = Paint::Flat)]
    pub paint: Paint,
    /// Network input side, pixels.
    #[arg(long, default_value_t = crate::dataset::DEFAULT_INPUT_SIZE)]
    pub size: u32,
    /// Output crop PNG.
    #[arg(short, long)]
    pub output: PathBuf,
    /// Output full-frame mask PNG.
    #[arg(long)]
    pub mask: Option<PathBuf>,
}

impl PreprocessArgs {
    /// Preprocesses and writes the crop (and the mask); returns the crop's centroid, side and
    /// object pixels as JSON.
    pub fn run(&self) -> Result<serde_json::Value, VisionError> {
        let bytes = crate::fsio::read_limited(&self.palette, 1 << 20).map_err(|e| {
            VisionError::Palette(format!("reading {}: {e}", self.palette.display()))
        })?;
        let pal: Palette = serde_json::from_slice(&bytes).map_err(|e| {
            VisionError::Palette(format!(
                "{}: not a palette JSON: {e}",
                self.palette.display()
            ))
        })?;
        let cls = Classifier::new(&pal)
            .map_err(|e| VisionError::Palette(format!("{}: {e}", self.palette.display())))?;
        let img = read_rgb(&self.image)?;
        let p = preprocess(
            img.as_raw(),
            img.width(),
            img.height(),
            &cls,
            self.crop,
            self.paint,
            self.size,
        )?;
        let crop = image::RgbImage::from_raw(self.size, self.size, p.image.clone())
            .ok_or_else(|| VisionError::Invalid("crop size".into()))?;
        write(&self.output, crop.into())?;
        if let Some(m) = &self.mask {
            let seg = segment(img.as_raw(), &cls);
            let mask = image::GrayImage::from_raw(img.width(), img.height(), seg)
                .ok_or_else(|| VisionError::Invalid("mask size".into()))?;
            write(m, mask.into())?;
        }
        Ok(serde_json::json!({
            "centroid": [p.centroid.x, p.centroid.y], "crop_side": p.crop_side,
            "object_pixels": p.object_pixels,
        }))
    }
}
