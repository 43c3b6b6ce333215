//! Bottleneck ResNets (ResNet-50/101/152, He et al. 2016, torchvision's v1.5 layout with the
//! stride on the 3x3 convolution) as image encoders: the global-average-pooled `pool5` feature
//! (2048-d for the standard widths), BatchNorm in eval mode (running statistics).
//!
//! Parameters carry torchvision's names (`conv1.weight`, `bn1.running_mean`,
//! `layer3.12.conv2.weight`, `layer1.0.downsample.0.weight`, ...), which timm's plain `resnet50`
//! / `resnet152` checkpoints (`model.safetensors`) share, so both load unchanged. The
//! classifier `fc.*` and BatchNorm's `num_batches_tracked` counters are known and skipped; any
//! other extra, missing or mis-shaped tensor is an error naming it. Variants with another stem
//! (timm's `resnet152d` `conv1.0.weight`, ...) therefore fail loudly instead of loading badly.
//!
//! Preprocessing ([`Preprocess`], in `aigen-pixels`, without tensors) reproduces torchvision's PIL path bit for bit on decoded
//! pixels: Pillow's separable fixed-point resampling (`Image.resize`, bilinear or bicubic with
//! antialiasing, 8-bit intermediate), `CenterCrop`'s rounding, then `ToTensor` + `Normalize`.
//! Default is the ImageNet eval transform (shorter side 256, centre crop 224); the full-view
//! policy resizes the whole view to a fixed size (640x480 = no resampling, as
//! Matterport3DSimulator's Caffe extractor fed it). JPEG files are decoded by [`aigen_pixels::jpeg`],
//! which reproduces libjpeg-turbo (Pillow's decoder) byte for byte, so JPEG views are exact
//! too: on the 36 sample views (640x480, 4:2:0) every decoded byte equals PIL's. (The `image`
//! crate's zune-jpeg, used before, differed by up to 4 levels and moved the tiny test
//! network's features by 1.5e-3 relative.)

use crate::error::{ModelError, Result, TorchContext};
use crate::weights::{self, KeyUse, LoadReport};
use std::path::Path;
use tch::nn::{Init, VarStore};
use tch::{Device, Kind, Tensor};

pub use image::{Rgb, RgbImage};

const BN_EPS: f64 = 1e-5;
const EXPANSION: i64 = 4;

/// The standard depths.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arch {
    Resnet50,
    Resnet101,
    Resnet152,
}

impl std::str::FromStr for Arch {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s.to_ascii_lowercase().replace('-', "").as_str() {
            "resnet50" => Ok(Arch::Resnet50),
            "resnet101" => Ok(Arch::Resnet101),
            "resnet152" => Ok(Arch::Resnet152),
            _ => Err(format!(
                "unknown architecture `{s}`: expected resnet50, resnet101 or resnet152"
            )),
        }
    }
}

/// Widths and depths of a bottleneck ResNet. Block `i` of stage `s` has inner width
/// `planes[s]` and output width `4 * planes[s]`; stages 2..4 halve the resolution.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ResNetConfig {
    pub stem_width: i64,
    pub planes: [i64; 4],
    pub blocks: [usize; 4],
}

impl ResNetConfig {
    pub fn standard(arch: Arch) -> Self {
        let blocks = match arch {
            Arch::Resnet50 => [3, 4, 6, 3],
            Arch::Resnet101 => [3, 4, 23, 3],
            Arch::Resnet152 => [3, 8, 36, 3],
        };
        ResNetConfig {
            stem_width: 64,
            planes: [64, 128, 256, 512],
            blocks,
        }
    }

    /// Width of the pooled feature.
    pub fn feature_dim(&self) -> i64 {
        self.planes[3] * EXPANSION
    }

    fn validate(&self) -> Result<()> {
        if self.stem_width <= 0 || self.planes.iter().any(|&p| p <= 0) {
            return Err(ModelError::config(
                "resnet.planes",
                "widths must be positive",
            ));
        }
        if self.blocks.contains(&0) {
            return Err(ModelError::config(
                "resnet.blocks",
                "every stage needs at least one block",
            ));
        }
        Ok(())
    }
}

/// Eval-mode BatchNorm2d: `y = (x - running_mean) / sqrt(running_var + eps) * weight + bias`.
#[derive(Debug)]
struct BatchNorm {
    weight: Tensor,
    bias: Tensor,
    running_mean: Tensor,
    running_var: Tensor,
}

impl BatchNorm {
    fn new(p: tch::nn::Path, c: i64) -> Self {
        BatchNorm {
            weight: p.var("weight", &[c], Init::Const(1.0)),
            bias: p.var("bias", &[c], Init::Const(0.0)),
            running_mean: p.zeros_no_train("running_mean", &[c]),
            running_var: p.ones_no_train("running_var", &[c]),
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        x.batch_norm(
            Some(&self.weight),
            Some(&self.bias),
            Some(&self.running_mean),
            Some(&self.running_var),
            false,
            0.1,
            BN_EPS,
            true,
        )
    }
}

/// A bias-free convolution followed by its BatchNorm.
#[derive(Debug)]
struct ConvBn {
    weight: Tensor,
    bn: BatchNorm,
    stride: i64,
    padding: i64,
}

/// He-normal with fan-out, as torchvision initialises convolutions (only matters for random
/// weights; loaded ones overwrite it).
fn conv_weight(p: &tch::nn::Path, name: &str, shape: [i64; 4]) -> Tensor {
    let fan_out = (shape[0] * shape[2] * shape[3]) as f64;
    p.var(
        name,
        &shape,
        Init::Randn {
            mean: 0.0,
            stdev: (2.0 / fan_out).sqrt(),
        },
    )
}

impl ConvBn {
    /// `conv`/`bn` name the two modules under `p` (`conv1`/`bn1`, or `0`/`1` in `downsample`).
    fn new(p: &tch::nn::Path, names: (&str, &str), io: (i64, i64), k: i64, stride: i64) -> Self {
        ConvBn {
            weight: conv_weight(&(p / names.0), "weight", [io.1, io.0, k, k]),
            bn: BatchNorm::new(p / names.1, io.1),
            stride,
            padding: k / 2,
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let y = x.conv2d(
            &self.weight,
            None::<&Tensor>,
            [self.stride, self.stride],
            [self.padding, self.padding],
            [1, 1],
            1,
        );
        self.bn.forward(&y)
    }
}

#[derive(Debug)]
struct Bottleneck {
    c1: ConvBn,
    c2: ConvBn,
    c3: ConvBn,
    downsample: Option<ConvBn>,
}

impl Bottleneck {
    fn new(p: tch::nn::Path, input: i64, planes: i64, stride: i64) -> Self {
        let out = planes * EXPANSION;
        let downsample = (stride != 1 || input != out)
            .then(|| ConvBn::new(&(&p / "downsample"), ("0", "1"), (input, out), 1, stride));
        Bottleneck {
            c1: ConvBn::new(&p, ("conv1", "bn1"), (input, planes), 1, 1),
            c2: ConvBn::new(&p, ("conv2", "bn2"), (planes, planes), 3, stride),
            c3: ConvBn::new(&p, ("conv3", "bn3"), (planes, out), 1, 1),
            downsample,
        }
    }

    fn forward(&self, x: &Tensor) -> Tensor {
        let y = self.c1.forward(x).relu();
        let y = self.c2.forward(&y).relu();
        let y = self.c3.forward(&y);
        let identity = match &self.downsample {
            Some(d) => d.forward(x),
            None => x.shallow_clone(),
        };
        (y + identity).relu()
    }
}

/// The network without its classifier.
#[derive(Debug)]
pub struct ResNet {
    pub config: ResNetConfig,
    stem: ConvBn,
    stages: Vec<Vec<Bottleneck>>,
}

impl ResNet {
    /// Builds the variables under `p` (randomly initialised).
    pub fn new(p: &tch::nn::Path, config: &ResNetConfig) -> Result<Self> {
        config.validate()?;
        let stem = ConvBn::new(p, ("conv1", "bn1"), (3, config.stem_width), 7, 2);
        let mut input = config.stem_width;
        let mut stages = Vec::with_capacity(4);
        for (s, (&planes, &n)) in config.planes.iter().zip(&config.blocks).enumerate() {
            let layer = p / format!("layer{}", s + 1);
            let mut blocks = Vec::with_capacity(n);
            for b in 0..n {
                let stride = if s > 0 && b == 0 { 2 } else { 1 };
                blocks.push(Bottleneck::new(&layer / b, input, planes, stride));
                input = planes * EXPANSION;
            }
            stages.push(blocks);
        }
        Ok(ResNet {
            config: config.clone(),
            stem,
            stages,
        })
    }

    /// `(B, 3, H, W)` normalised float images -> `(B, D)` pooled features.
    pub fn features(&self, x: &Tensor) -> Result<Tensor> {
        let size = x.size();
        if size.len() != 4 || size[1] != 3 || size[2] < 1 || size[3] < 1 {
            return Err(ModelError::input(
                "images",
                format!("expected a (B, 3, H, W) tensor, got shape {size:?}"),
            ));
        }
        let _guard = tch::no_grad_guard();
        let mut y = self
            .stem
            .forward(x)
            .relu()
            .f_max_pool2d([3, 3], [2, 2], [1, 1], [1, 1], false)
            .ctx("resnet stem max-pool")?;
        for stage in &self.stages {
            for block in stage {
                y = block.forward(&y);
            }
        }
        y.f_adaptive_avg_pool2d([1, 1])
            .and_then(|t| t.f_flatten(1, -1))
            .ctx("resnet global average pool")
    }
}

/// Whether a checkpoint key is a known tensor the encoder does not use.
fn skipped_key(key: &str) -> bool {
    key == "fc.weight" || key == "fc.bias" || key.ends_with(".num_batches_tracked")
}

/// The network of an [`ImageEncoder`].
/// Each owns its variables.
pub enum Backbone {
    ResNet { vs: VarStore, net: ResNet },
    Clip(Box<crate::clip::ClipVision>),
}

impl Backbone {
    /// `(B, 3, H, W)` normalised pixels to `(B, D)` features.
    pub fn features(&self, x: &Tensor) -> Result<Tensor> {
        match self {
            Backbone::ResNet { net, .. } => net.features(x),
            Backbone::Clip(c) => c.features(x),
        }
    }

    pub fn feature_dim(&self) -> i64 {
        match self {
            Backbone::ResNet { net, .. } => net.config.feature_dim(),
            Backbone::Clip(c) => c.feature_dim(),
        }
    }

    /// The typed settings that decide the features (for fingerprints): a ResNet's config as
    /// before CLIP existed, so earlier partial outputs stay resumable.
    pub fn device(&self) -> Device {
        match self {
            Backbone::ResNet { vs, .. } => vs.device(),
            Backbone::Clip(c) => c.device(),
        }
    }

    pub fn settings(&self) -> serde_json::Value {
        match self {
            Backbone::ResNet { net, .. } => {
                serde_json::to_value(&net.config).expect("a config serialises")
            }
            Backbone::Clip(c) => serde_json::json!({"clip": c.config, "output": c.output}),
        }
    }
}

/// A view encoder (ResNet or CLIP's vision tower) on one device, plus the preprocessing it
/// expects.
pub struct ImageEncoder {
    pub net: Backbone,
    pub preprocess: Preprocess,
}

impl std::fmt::Debug for ImageEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageEncoder")
            .field("net", &self.net.settings())
            .field("device", &self.device())
            .field("preprocess", &self.preprocess)
            .finish()
    }
}

impl ImageEncoder {
    /// Random weights (torchvision's initialisation, identity BatchNorm), seeded.
    pub fn random(config: &ResNetConfig, device: Device, seed: i64) -> Result<Self> {
        let _rng = crate::torch_rng_lock();
        tch::manual_seed(seed);
        let vs = VarStore::new(device);
        let net = ResNet::new(&vs.root(), config)?;
        Ok(ImageEncoder {
            net: Backbone::ResNet { vs, net },
            preprocess: Preprocess::imagenet(),
        })
    }

    /// Loads torchvision/timm-named weights strictly (see the module doc for what is skipped).
    pub fn load(path: &Path, config: &ResNetConfig, device: Device) -> Result<(Self, LoadReport)> {
        let enc = Self::random(config, device, 0)?;
        let Backbone::ResNet { vs, .. } = &enc.net else {
            unreachable!("random builds a ResNet")
        };
        let report = weights::load(
            vs,
            path,
            |k| {
                if skipped_key(k) {
                    KeyUse::Unused
                } else {
                    KeyUse::Var(k.to_string())
                }
            },
            |_| false,
        )?;
        Ok((enc, report))
    }

    /// CLIP's vision tower with CLIP's preprocessing ([`Preprocess::clip`]).
    pub fn clip(clip: crate::clip::ClipVision) -> Self {
        ImageEncoder {
            preprocess: Preprocess::clip(clip.config.image_size as u32),
            net: Backbone::Clip(Box::new(clip)),
        }
    }

    pub fn feature_dim(&self) -> i64 {
        self.net.feature_dim()
    }

    pub fn device(&self) -> Device {
        self.net.device()
    }

    /// Preprocesses decoded images and returns their features as a `(B, D)` CPU tensor.
    pub fn encode(&self, images: &[RgbImage]) -> Result<Tensor> {
        let pixels: Vec<RgbImage> = images.iter().map(|i| self.preprocess.pixels(i)).collect();
        let x = self.preprocess.to_tensor(&pixels)?.to_device(self.device());
        Ok(self.net.features(&x)?.to_device(Device::Cpu))
    }
}

// ---------------------------------------------------------------------------------------------
// Preprocessing: pixels in `aigen-pixels`, the tensor here.

pub use aigen_pixels::resize::{
    center_crop, load_image, resize, Geometry, Interpolation, Preprocess, CLIP_MEAN, CLIP_STD,
    IMAGENET_MEAN, IMAGENET_STD,
};

/// The preprocessed pixels as the network's input.
pub trait ToTensor {
    /// `(B, 3, H, W)` float: `(pixel / 255 - mean) / std`, with torchvision's operation order.
    fn to_tensor(&self, pixels: &[RgbImage]) -> Result<Tensor>;
}

impl ToTensor for Preprocess {
    fn to_tensor(&self, pixels: &[RgbImage]) -> Result<Tensor> {
        let Some(first) = pixels.first() else {
            return Err(ModelError::input("images", "no images"));
        };
        let (w, h) = first.dimensions();
        if let Some(i) = pixels.iter().position(|p| p.dimensions() != (w, h)) {
            return Err(ModelError::input(
                "images",
                format!(
                    "image {i} is {:?} after preprocessing, image 0 is {:?}",
                    pixels[i].dimensions(),
                    (w, h)
                ),
            ));
        }
        let mut data = Vec::with_capacity(pixels.len() * 3 * (w * h) as usize);
        for p in pixels {
            data.extend_from_slice(p.as_raw());
        }
        let b = pixels.len() as i64;
        let x = Tensor::from_slice(&data)
            .view([b, h as i64, w as i64, 3])
            .permute([0, 3, 1, 2])
            .to_kind(Kind::Float)
            / 255.0;
        let mean = Tensor::from_slice(&self.mean).view([1, 3, 1, 1]);
        let std = Tensor::from_slice(&self.std).view([1, 3, 1, 1]);
        Ok(((x - mean) / std).contiguous())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use std::path::PathBuf;

    const FIXTURES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/resnet");
    const VIEWS: &str =
        "Matterport3D/view_images_sample/17DRP5sb8fy/10c252c90fa24ef3b698c6f54d984c5c";

    fn fixture(name: &str) -> PathBuf {
        Path::new(FIXTURES).join(name)
    }

    fn tiny_config() -> ResNetConfig {
        ResNetConfig {
            stem_width: 16,
            planes: [8, 16, 32, 64],
            blocks: [1, 2, 1, 1],
        }
    }

    fn tiny() -> ImageEncoder {
        let (enc, report) =
            ImageEncoder::load(&fixture("tiny.safetensors"), &tiny_config(), Device::Cpu).unwrap();
        // Only the classifier and the BatchNorm counters are skipped.
        assert!(report.unused.iter().any(|k| k == "fc.weight"));
        assert!(report
            .unused
            .iter()
            .all(|k| skipped_key(k) && !k.ends_with("running_mean")));
        enc
    }

    fn expected() -> BTreeMap<String, Tensor> {
        weights::read_all(&fixture("expected.safetensors"), Device::Cpu).unwrap()
    }

    /// `max |a - b| / max |b|` over the whole tensor.
    fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
        assert_eq!(a.size(), b.size());
        let diff = (a - b).abs().max().double_value(&[]);
        diff / b.abs().max().double_value(&[])
    }

    fn u8_image(t: &Tensor) -> RgbImage {
        let s = t.size();
        let mut data = vec![0u8; t.numel()];
        t.contiguous().copy_data_u8(&mut data, t.numel());
        RgbImage::from_raw(s[1] as u32, s[0] as u32, data).unwrap()
    }

    /// The integer pattern of `resnet_fixtures.py::synthetic`.
    fn synthetic(w: u32, h: u32) -> RgbImage {
        let (w2, h2) = ((w / 2) as i64, (h / 2) as i64);
        RgbImage::from_fn(w, h, |x, y| {
            let (x, y) = (x as i64, y as i64);
            let r = (x + 2 * y) % 256;
            let g = ((x * y) / 7 + 3 * x) % 256;
            let b = (((x - w2).pow(2) + (y - h2).pow(2)) / 97) % 256;
            image::Rgb([r as u8, g as u8, b as u8])
        })
    }

    fn data_dir() -> Option<PathBuf> {
        aigen_testutil::real_data("real-data ResNet test")
    }

    #[test]
    fn standard_depths_have_torchvision_names_and_shapes() {
        let text = std::fs::read_to_string(fixture("torchvision_names.json")).unwrap();
        let names: BTreeMap<String, Vec<(String, Vec<i64>)>> = serde_json::from_str(&text).unwrap();
        for (arch, key) in [(Arch::Resnet50, "resnet50"), (Arch::Resnet152, "resnet152")] {
            let vs = VarStore::new(Device::Cpu);
            ResNet::new(&vs.root(), &ResNetConfig::standard(arch)).unwrap();
            let ours: BTreeMap<String, Vec<i64>> = vs
                .variables()
                .into_iter()
                .map(|(n, t)| (n, t.size()))
                .collect();
            let theirs: BTreeMap<String, Vec<i64>> = names[key]
                .iter()
                .filter(|(n, _)| !skipped_key(n))
                .cloned()
                .collect();
            assert_eq!(ours, theirs, "{key}");
            assert_eq!(ResNetConfig::standard(arch).feature_dim(), 2048);
        }
        assert_eq!("ResNet-152".parse::<Arch>().unwrap(), Arch::Resnet152);
        assert!("resnet18".parse::<Arch>().is_err());
    }

    #[test]
    fn network_matches_pytorch_on_identical_input() {
        let enc = tiny();
        let exp = expected();
        let f = enc.net.features(&exp["rgb_small.input"]).unwrap();
        let err = rel_err(&f, &exp["rgb_small.features"]);
        eprintln!("identical input: relative error {err:.3e}");
        assert!(err < 1e-4, "{err}");
    }

    #[test]
    fn synthetic_images_preprocess_exactly_and_match_pytorch() {
        let enc = tiny();
        let exp = expected();
        let cases = [
            ("synthetic_640x480_crop", (640, 480), Preprocess::imagenet()),
            (
                "synthetic_333x500_bicubic",
                (333, 500),
                Preprocess {
                    geometry: Geometry::ShorterSideCrop {
                        shorter: 64,
                        crop: 56,
                    },
                    interpolation: Interpolation::Bicubic,
                    ..Preprocess::imagenet()
                },
            ),
            (
                "synthetic_640x480_full160",
                (640, 480),
                Preprocess::full_view(160, 120),
            ),
        ];
        for (name, (w, h), pre) in cases {
            let pixels = pre.pixels(&synthetic(w, h));
            let want = u8_image(&exp[&format!("{name}.pixels")]);
            assert_eq!(pixels.dimensions(), want.dimensions(), "{name}");
            let differing = pixels
                .as_raw()
                .iter()
                .zip(want.as_raw())
                .filter(|(a, b)| a != b)
                .count();
            assert_eq!(differing, 0, "{name}: pixels differ from PIL");
            let f = enc
                .net
                .features(&pre.to_tensor(&[pixels]).unwrap())
                .unwrap();
            let err = rel_err(&f, &exp[&format!("{name}.features")]);
            assert!(err < 1e-4, "{name}: {err}");
        }
        // Full view at the view's own size leaves it untouched.
        let img = synthetic(64, 48);
        assert_eq!(Preprocess::full_view(64, 48).pixels(&img), img);
    }

    #[test]
    fn real_views_match_pytorch() {
        let Some(data) = data_dir() else { return };
        let enc = tiny();
        let exp = expected();
        let dir = data.join(VIEWS);
        let rgb_dir = PathBuf::from(format!("{}_rgb", dir.display()));
        // PNG: lossless decoding, so the whole pipeline must agree.
        let png: Vec<RgbImage> = (0..36)
            .map(|i| load_image(&dir.join(format!("{i}.png"))).unwrap())
            .collect();
        let err = rel_err(&enc.encode(&png).unwrap(), &exp["semantic.features"]);
        eprintln!("36 semantic PNG views, whole pipeline: relative error {err:.3e}");
        assert!(err < 1e-4, "{err}");
        // JPEG: our decoder must give PIL's bytes (hashes from scripts/fixtures/jpeg_fixtures.py)
        // and so the whole pipeline PyTorch's features.
        let hashes: BTreeMap<String, String> = serde_json::from_str(
            &std::fs::read_to_string(
                Path::new(FIXTURES)
                    .join("../../../../aigen-pixels/tests/fixtures/jpeg/views_fnv1a64.json"),
            )
            .unwrap(),
        )
        .unwrap();
        let jpg: Vec<RgbImage> = (0..36)
            .map(|i| load_image(&rgb_dir.join(format!("{i}.jpg"))).unwrap())
            .collect();
        let differing: Vec<usize> = (0..36)
            .filter(|&i| {
                format!("{:016x}", fnv1a64(jpg[i].as_raw())) != hashes[&format!("{i}.jpg")]
            })
            .collect();
        eprintln!(
            "36 RGB JPEG views: {} decode differently from PIL",
            differing.len()
        );
        assert!(
            differing.is_empty(),
            "views decoded unlike PIL: {differing:?}"
        );
        let err = rel_err(&enc.encode(&jpg).unwrap(), &exp["rgb.features"]);
        eprintln!("36 RGB JPEG views, whole pipeline: relative error {err:.3e}");
        assert!(err < 1e-4, "{err}");
        let small = Preprocess {
            geometry: Geometry::ShorterSideCrop {
                shorter: 64,
                crop: 56,
            },
            ..Preprocess::imagenet()
        };
        let want = &exp["rgb_small.pixels"];
        for (i, img) in jpg.iter().take(2).enumerate() {
            assert_eq!(
                small.pixels(img),
                u8_image(&want.get(i as i64)),
                "view {i} at 56x56"
            );
        }
    }

    // 64-bit FNV-1a, as `jpeg_fixtures.py` hashes PIL's decoded bytes.
    use aigen_data::digest::fnv1a64;

    fn rewrite(
        dir: &Path,
        edit: impl FnOnce(&mut BTreeMap<String, Tensor>),
    ) -> (PathBuf, ModelError) {
        let mut t = weights::read_all(&fixture("tiny.safetensors"), Device::Cpu).unwrap();
        edit(&mut t);
        let path = dir.join("bad.safetensors");
        let list: Vec<(String, Tensor)> = t.into_iter().collect();
        weights::save(&path, &list).unwrap();
        let err = ImageEncoder::load(&path, &tiny_config(), Device::Cpu).unwrap_err();
        (path, err)
    }

    #[test]
    fn weights_that_do_not_fit_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let (_, e) = rewrite(dir.path(), |t| {
            t.remove("layer2.1.bn3.running_var");
        });
        assert!(
            matches!(&e, ModelError::MissingTensor { tensor, .. } if tensor == "layer2.1.bn3.running_var"),
            "{e}"
        );
        let (_, e) = rewrite(dir.path(), |t| {
            t.insert(
                "layer5.0.conv1.weight".into(),
                Tensor::zeros([1], tch::kind::FLOAT_CPU),
            );
        });
        assert!(e.to_string().contains("`layer5.0.conv1.weight`"), "{e}");
        let (path, e) = rewrite(dir.path(), |t| {
            t.insert(
                "layer1.0.conv2.weight".into(),
                Tensor::zeros([8, 8, 1, 1], tch::kind::FLOAT_CPU),
            );
        });
        let msg = e.to_string();
        assert!(msg.contains(&path.display().to_string()), "{msg}");
        assert!(
            msg.contains("`layer1.0.conv2.weight`") && msg.contains("[8, 8, 3, 3]"),
            "{msg}"
        );
        // A standard ResNet-50 does not take the tiny checkpoint.
        let e = ImageEncoder::load(
            &fixture("tiny.safetensors"),
            &ResNetConfig::standard(Arch::Resnet50),
            Device::Cpu,
        )
        .unwrap_err();
        assert!(
            e.to_string()
                .contains("`bn1.bias` has shape [16], the model expects [64]"),
            "{e}"
        );
    }

    #[test]
    fn unreadable_images_are_named() {
        let dir = tempfile::tempdir().unwrap();
        let missing = dir.path().join("3.jpg");
        let e = load_image(&missing).unwrap_err().to_string();
        assert!(e.contains("3.jpg"), "{e}");
        let bad = dir.path().join("4.jpg");
        std::fs::write(&bad, b"\xff\xd8\xff\xe0 not really a jpeg").unwrap();
        let e = load_image(&bad).unwrap_err().to_string();
        assert!(e.contains("4.jpg") && e.contains("cannot decode"), "{e}");
        let enc = tiny();
        let e = enc
            .net
            .features(&Tensor::zeros([1, 4, 8, 8], tch::kind::FLOAT_CPU))
            .unwrap_err();
        assert!(e.to_string().contains("(B, 3, H, W)"), "{e}");
    }

    #[test]
    fn resize_matches_pil_rules_on_small_cases() {
        // Upscaling 2 -> 4 bilinear: PIL gives [a, 3a/4 + b/4, a/4 + 3b/4, b] rounded.
        let img = RgbImage::from_raw(2, 1, vec![0, 0, 0, 200, 100, 40]).unwrap();
        let r = resize(&img, 4, 1, Interpolation::Bilinear);
        assert_eq!(
            r.as_raw(),
            &[0, 0, 0, 50, 25, 10, 150, 75, 30, 200, 100, 40]
        );
        // Centre-crop offsets round half to even: (341 - 224) / 2 = 58.5 -> 58.
        let wide = RgbImage::from_fn(341, 2, |x, _| image::Rgb([x as u8, 0, 0]));
        assert_eq!(center_crop(&wide, 224, 2).get_pixel(0, 0)[0], 58);
    }
}
