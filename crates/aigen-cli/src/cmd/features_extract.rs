//! `aigen features extract`: maps the arguments onto [`aigen_infer::extract`] (the network,
//! its weights, the preprocessing, the output layout) and draws the progress bar.

use crate::Outcome;
use aigen_data::features::FeatureFormat;
use aigen_infer::extract::{discover, extract, weights_id, ExtractJob, ExtractProgress};
use aigen_model::resnet::{Arch, ImageEncoder, Preprocess, ResNetConfig};
use anyhow::{bail, Context};
use std::path::PathBuf;
use tch::Device;

/// `--format`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FormatArg {
    Tsv,
    Hdf5,
    Safetensors,
}

/// `--arch`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ArchArg {
    Resnet50,
    Resnet101,
    Resnet152,
    #[value(name = "clip-vit-b16")]
    ClipVitB16,
}

/// `--clip-output`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ClipOutputArg {
    Projected,
    Pooled,
}

/// `--preprocess`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum PreprocessArg {
    CenterCrop,
    Full,
}

#[derive(clap::Args)]
pub struct ExtractArgs {
    /// Root of the view images: `<images>/<scan>/<viewpoint>_rgb/<ix>.jpg`, ix = 0..35.
    #[arg(long)]
    pub images: PathBuf,
    /// Output feature file.
    #[arg(long)]
    pub out: PathBuf,
    /// Output layout; default from the extension of --out, else tsv.
    #[arg(long, value_enum)]
    pub format: Option<FormatArg>,
    /// torchvision/timm ResNet weights (`model.safetensors`), or for `clip-vit-b16` a Hugging
    /// Face CLIP directory (`openai/clip-vit-base-patch16`: `config.json`, `model.safetensors`).
    /// Required unless --random-weights.
    #[arg(long)]
    pub weights: Option<PathBuf>,
    /// Seeded random weights instead of --weights (benchmarks and tests only).
    #[arg(long, conflicts_with = "weights")]
    pub random_weights: bool,
    /// The network: a ResNet, or CLIP ViT-B/16's vision tower (the view features DUET and
    /// HAMT train on; CLIP's own preprocessing, 224 x 224).
    #[arg(long, alias = "model", value_enum, default_value_t = ArchArg::Resnet152)]
    pub arch: ArchArg,
    /// CLIP's feature: `projected` (the 512-d image embedding, as HAMT/DUET) or `pooled` (the
    /// 768-d post-LayerNorm CLS).
    #[arg(long, value_enum, default_value_t = ClipOutputArg::Projected)]
    pub clip_output: ClipOutputArg,
    /// Views decoded ahead of the network. Each forward pass is exactly one viewpoint's 36
    /// views, so features never depend on where a (resumed) run started or on this value.
    #[arg(long, default_value_t = 72)]
    pub batch: usize,
    /// `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// `center-crop`: torchvision's ImageNet eval transform (Resize 256, CenterCrop 224).
    /// `full`: the whole view resized to --full-size (640x480 views at 640x480: untouched).
    #[arg(long, value_enum, default_value_t = PreprocessArg::CenterCrop)]
    pub preprocess: PreprocessArg,
    /// Network input size for `--preprocess full`, WxH.
    #[arg(long, default_value = "640x480")]
    pub full_size: String,
    /// Image file extension of the views.
    #[arg(long, default_value = "jpg")]
    pub ext: String,
    /// Vertical field of view recorded in the output (degrees).
    #[arg(long, default_value_t = 60.0)]
    pub vfov: f64,
    /// Viewpoints per resumable chunk (at most this many are redone after a crash).
    #[arg(long, default_value_t = 1)]
    pub chunk: usize,
}

pub fn run(a: ExtractArgs) -> anyhow::Result<Outcome> {
    let format = match a.format {
        Some(FormatArg::Tsv) => FeatureFormat::Tsv,
        Some(FormatArg::Hdf5) => FeatureFormat::Hdf5,
        Some(FormatArg::Safetensors) => FeatureFormat::Safetensors,
        None => FeatureFormat::from_path(&a.out).unwrap_or(FeatureFormat::Tsv),
    };
    let device = aigen_model::device::open_device(&a.device)?;
    let (mut encoder, weights_id) = match a.arch {
        ArchArg::ClipVitB16 => clip_encoder(&a, device)?,
        ArchArg::Resnet50 => resnet_encoder(&a, Arch::Resnet50, device)?,
        ArchArg::Resnet101 => resnet_encoder(&a, Arch::Resnet101, device)?,
        ArchArg::Resnet152 => resnet_encoder(&a, Arch::Resnet152, device)?,
    };
    if a.preprocess == PreprocessArg::Full {
        if a.arch == ArchArg::ClipVitB16 {
            bail!("--preprocess full: CLIP reads 224 x 224 crops only (its position embeddings are for that size)");
        }
        let (w, h) = a
            .full_size
            .split_once('x')
            .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
            .with_context(|| format!("--full-size: expected WxH, got `{}`", a.full_size))?;
        encoder.preprocess = Preprocess::full_view(w, h);
    }
    let viewpoints = discover(&a.images, &a.ext)?;
    tracing::info!(
        "{} viewpoints under {}",
        viewpoints.len(),
        a.images.display()
    );
    let job = ExtractJob {
        encoder,
        weights_id,
        batch: a.batch,
        chunk: a.chunk,
        vfov: a.vfov,
        stop_after_chunks: None,
    };
    extract(&job, &viewpoints, &a.out, format, &mut Bar(None))?;
    Ok(Outcome::Ok)
}

/// The extraction's progress bar.
struct Bar(Option<indicatif::ProgressBar>);

impl ExtractProgress for Bar {
    fn start(&mut self, total: usize, done: usize) {
        let bar = indicatif::ProgressBar::new(total as u64).with_style(
            indicatif::ProgressStyle::with_template(
                "extracting {bar:40} {pos}/{len} viewpoints {per_sec} eta {eta}",
            )
            .expect("valid template"),
        );
        bar.set_position(done as u64);
        self.0 = Some(bar);
    }
    fn viewpoint_done(&mut self) {
        if let Some(b) = &self.0 {
            b.inc(1);
        }
    }
    fn finish(&mut self) {
        if let Some(b) = self.0.take() {
            b.finish_and_clear();
        }
    }
}

/// A ResNet of `--arch` with `--weights` (or seeded random weights), and its weights' id.
fn resnet_encoder(
    a: &ExtractArgs,
    arch: Arch,
    device: Device,
) -> anyhow::Result<(ImageEncoder, String)> {
    let config = ResNetConfig::standard(arch);
    Ok(match (&a.weights, a.random_weights) {
        (Some(w), _) => {
            let (enc, report) = ImageEncoder::load(w, &config, device)?;
            tracing::info!(
                "{}: loaded {} tensors, skipped {} (classifier, BatchNorm counters)",
                w.display(),
                report.loaded,
                report.unused.len()
            );
            (enc, weights_id(w)?)
        }
        (None, true) => {
            tracing::warn!("random weights: the features are for testing and benchmarks only");
            (
                ImageEncoder::random(&config, device, 0)?,
                "random seed=0".to_owned(),
            )
        }
        (None, false) => bail!(
            "--weights <model.safetensors> is required (torchvision or timm {}; or --random-weights for tests)",
            super::value_name(&a.arch)
        ),
    })
}

/// CLIP ViT-B/16's vision tower from a Hugging Face directory (or seeded random weights).
fn clip_encoder(a: &ExtractArgs, device: Device) -> anyhow::Result<(ImageEncoder, String)> {
    use aigen_model::clip::{ClipOutput, ClipVision, ClipVisionConfig};
    let output = match a.clip_output {
        ClipOutputArg::Pooled => ClipOutput::Pooled,
        ClipOutputArg::Projected => ClipOutput::Projected,
    };
    Ok(match (&a.weights, a.random_weights) {
        (Some(dir), _) => {
            let (clip, report) = ClipVision::load_hf_dir(dir, output, device)
                .with_context(|| format!("--weights {}: a Hugging Face CLIP directory", dir.display()))?;
            tracing::info!(
                "{}: loaded {} vision tensors, skipped {} (text tower, logit scale)",
                dir.display(),
                report.loaded,
                report.unused.len()
            );
            (ImageEncoder::clip(clip), weights_id(&dir.join("model.safetensors"))?)
        }
        (None, true) => {
            tracing::warn!("random weights: the features are for testing and benchmarks only");
            let clip = ClipVision::random(&ClipVisionConfig::vit_b16(), output, device, 0)?;
            (ImageEncoder::clip(clip), "random seed=0".to_owned())
        }
        (None, false) => bail!(
            "--weights <dir> is required: a Hugging Face CLIP directory such as openai/clip-vit-base-patch16 (or --random-weights for tests)"
        ),
    })
}
