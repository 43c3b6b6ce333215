//! Resizing and cropping as torchvision's PIL transforms compute them, bit for bit on 8-bit
//! pixels: Pillow's separable fixed-point resampling (`Image.resize`, bilinear or bicubic with
//! antialiasing), `CenterCrop`'s rounding; and the image files a view is read from. No tensors:
//! `aigen_model::resnet::ToTensor` normalises the result for a network.

use image::RgbImage;
use std::path::{Path, PathBuf};

/// CLIP's normalisation (OpenAI's training statistics).
pub const CLIP_MEAN: [f32; 3] = [0.481_454_66, 0.457_827_5, 0.408_210_73];
pub const CLIP_STD: [f32; 3] = [0.268_629_54, 0.261_302_6, 0.275_777_1];
/// ImageNet channel statistics used by torchvision and timm.
pub const IMAGENET_MEAN: [f32; 3] = [0.485, 0.456, 0.406];
pub const IMAGENET_STD: [f32; 3] = [0.229, 0.224, 0.225];

/// An image file that cannot be read or decoded, by path.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct ImageError {
    pub path: PathBuf,
    pub message: String,
}

/// Pillow's resampling filters as torchvision passes them (`InterpolationMode`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Interpolation {
    Bilinear,
    Bicubic,
}

impl Interpolation {
    fn support(self) -> f64 {
        match self {
            Interpolation::Bilinear => 1.0,
            Interpolation::Bicubic => 2.0,
        }
    }

    /// Pillow's filter kernels (bicubic with a = -0.5).
    fn weight(self, x: f64) -> f64 {
        let x = x.abs();
        match self {
            Interpolation::Bilinear => {
                if x < 1.0 {
                    1.0 - x
                } else {
                    0.0
                }
            }
            Interpolation::Bicubic => {
                const A: f64 = -0.5;
                if x < 1.0 {
                    ((A + 2.0) * x - (A + 3.0)) * x * x + 1.0
                } else if x < 2.0 {
                    (((x - 5.0) * x + 8.0) * x - 4.0) * A
                } else {
                    0.0
                }
            }
        }
    }
}

/// How a view becomes the network's input size.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Geometry {
    /// torchvision `Resize(shorter)` (the other side `int(shorter * long / short)`) then
    /// `CenterCrop(crop)`.
    ShorterSideCrop { shorter: u32, crop: u32 },
    /// The whole view resized to exactly `width x height` (no crop; equal size = untouched).
    Full { width: u32, height: u32 },
}

/// The transform from decoded RGB pixels to a normalised `(3, H, W)` float tensor.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Preprocess {
    pub geometry: Geometry,
    pub interpolation: Interpolation,
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

impl Preprocess {
    /// torchvision's ImageNet eval transform: `Resize(256)` bilinear, `CenterCrop(224)`,
    /// `ToTensor`, `Normalize(IMAGENET_MEAN, IMAGENET_STD)`.
    pub fn imagenet() -> Self {
        Preprocess {
            geometry: Geometry::ShorterSideCrop {
                shorter: 256,
                crop: 224,
            },
            interpolation: Interpolation::Bilinear,
            mean: IMAGENET_MEAN,
            std: IMAGENET_STD,
        }
    }

    /// CLIP's (`CLIPImageProcessor`): the shorter side to `size` bicubic, a centre crop of
    /// `size`, CLIP's mean and std.
    pub fn clip(size: u32) -> Self {
        Preprocess {
            geometry: Geometry::ShorterSideCrop {
                shorter: size,
                crop: size,
            },
            interpolation: Interpolation::Bicubic,
            mean: CLIP_MEAN,
            std: CLIP_STD,
        }
    }

    /// The whole view at `width x height`, bilinear, ImageNet normalisation.
    pub fn full_view(width: u32, height: u32) -> Self {
        Preprocess {
            geometry: Geometry::Full { width, height },
            ..Self::imagenet()
        }
    }

    /// Resized and cropped 8-bit pixels, equal to what torchvision's PIL transforms produce.
    pub fn pixels(&self, img: &RgbImage) -> RgbImage {
        let (w, h) = img.dimensions();
        match self.geometry {
            Geometry::Full { width, height } => resize(img, width, height, self.interpolation),
            Geometry::ShorterSideCrop { shorter, crop } => {
                let (nw, nh) = if w <= h {
                    (shorter, (shorter as u64 * h as u64 / w as u64) as u32)
                } else {
                    ((shorter as u64 * w as u64 / h as u64) as u32, shorter)
                };
                let r = resize(img, nw, nh, self.interpolation);
                center_crop(&r, crop, crop)
            }
        }
    }
}

/// Pillow's `precompute_coeffs` + `normalize_coeffs_8bpc`: per output index the first input
/// index and the fixed-point weights (22 fractional bits).
fn coefficients(in_size: u32, out_size: u32, filter: Interpolation) -> Vec<(usize, Vec<i32>)> {
    const PRECISION_BITS: u32 = 32 - 8 - 2;
    let scale = in_size as f64 / out_size as f64;
    let filterscale = scale.max(1.0);
    let support = filter.support() * filterscale;
    let ss = 1.0 / filterscale;
    (0..out_size)
        .map(|xx| {
            let center = (xx as f64 + 0.5) * scale;
            // C's `(int)` truncates toward zero.
            let xmin = ((center - support + 0.5) as i64).max(0);
            let xmax = ((center + support + 0.5) as i64).min(in_size as i64) - xmin;
            let mut k: Vec<f64> = (0..xmax.max(0))
                .map(|x| filter.weight(((x + xmin) as f64 - center + 0.5) * ss))
                .collect();
            let ww: f64 = k.iter().sum();
            if ww != 0.0 {
                for v in &mut k {
                    *v /= ww;
                }
            }
            let one = (1u32 << PRECISION_BITS) as f64;
            let fixed = k
                .iter()
                .map(|&v| {
                    if v < 0.0 {
                        (-0.5 + v * one) as i32
                    } else {
                        (0.5 + v * one) as i32
                    }
                })
                .collect();
            (xmin as usize, fixed)
        })
        .collect()
}

fn clip8(acc: i64) -> u8 {
    (acc >> 22).clamp(0, 255) as u8
}

/// Pillow's `Image.resize` of an RGB image (two separable passes, horizontal first, each
/// rounded to 8 bits; a pass is skipped when its size is unchanged).
pub fn resize(img: &RgbImage, width: u32, height: u32, filter: Interpolation) -> RgbImage {
    let (w, h) = img.dimensions();
    let half = 1i64 << 21;
    let mut cur = img.clone();
    if width != w {
        let coeffs = coefficients(w, width, filter);
        let src = cur.as_raw();
        let mut out = vec![0u8; (width * h * 3) as usize];
        for y in 0..h as usize {
            let row = &src[y * w as usize * 3..(y + 1) * w as usize * 3];
            for (xx, (xmin, k)) in coeffs.iter().enumerate() {
                let mut acc = [half; 3];
                for (i, &kv) in k.iter().enumerate() {
                    let px = &row[(xmin + i) * 3..(xmin + i) * 3 + 3];
                    for c in 0..3 {
                        acc[c] += px[c] as i64 * kv as i64;
                    }
                }
                let o = (y * width as usize + xx) * 3;
                for c in 0..3 {
                    out[o + c] = clip8(acc[c]);
                }
            }
        }
        cur = RgbImage::from_raw(width, h, out).expect("buffer sized for the image");
    }
    if height != h {
        let coeffs = coefficients(h, height, filter);
        let src = cur.as_raw();
        let stride = width as usize * 3;
        let mut out = vec![0u8; (width * height * 3) as usize];
        for (yy, (ymin, k)) in coeffs.iter().enumerate() {
            let mut acc = vec![half; stride];
            for (i, &kv) in k.iter().enumerate() {
                let row = &src[(ymin + i) * stride..(ymin + i + 1) * stride];
                for (a, &p) in acc.iter_mut().zip(row) {
                    *a += p as i64 * kv as i64;
                }
            }
            for (o, a) in out[yy * stride..(yy + 1) * stride].iter_mut().zip(&acc) {
                *o = clip8(*a);
            }
        }
        cur = RgbImage::from_raw(width, height, out).expect("buffer sized for the image");
    }
    cur
}

/// torchvision `CenterCrop`: offsets `int(round((size - crop) / 2))` with Python's
/// round-half-to-even. Crops larger than the image are not supported (torchvision pads).
pub fn center_crop(img: &RgbImage, width: u32, height: u32) -> RgbImage {
    let (w, h) = img.dimensions();
    let left = ((w.saturating_sub(width)) as f64 / 2.0).round_ties_even() as u32;
    let top = ((h.saturating_sub(height)) as f64 / 2.0).round_ties_even() as u32;
    image::imageops::crop_imm(img, left, top, width.min(w), height.min(h)).to_image()
}

/// Decodes a JPEG or PNG file to RGB as PIL's `Image.open(path).convert("RGB")` does: JPEG
/// through [`crate::jpeg`] (libjpeg-turbo's output byte for byte; JPEG variants it does not
/// reproduce are errors, not approximations), PNG through the `image` crate (lossless; alpha
/// dropped, palette expanded, 16-bit scaled to 8).
pub fn load_image(path: &Path) -> Result<RgbImage, ImageError> {
    let image_error = |message: String| ImageError {
        path: path.to_path_buf(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| image_error(format!("cannot read: {e}")))?;
    let decode_error = |e: String| image_error(format!("cannot decode image: {e}"));
    if bytes.starts_with(&[0xFF, 0xD8]) {
        let px = crate::jpeg::decode_rgb(&bytes).map_err(|e| decode_error(e.to_string()))?;
        return Ok(RgbImage::from_raw(px.width, px.height, px.rgb).expect("sized by the decoder"));
    }
    let img = image::load_from_memory(&bytes).map_err(|e| decode_error(e.to_string()))?;
    Ok(img.to_rgb8())
}
