//! `aigen features extract`: ResNet features of per-viewpoint view images, written in the
//! layouts `aigen_data::features` reads (Matterport3DSimulator TSV, HDF5, safetensors).
//!
//! Input: `<images>/<scan>/<viewpoint>_rgb/<ix>.<ext>`, `ix` = 0..35 the simulator's view index
//! (`formats.md` §4); other folders (e.g. semantic renders) are ignored. Every viewpoint folder
//! is listed before any work starts, so a missing or extra view is reported at once.
//!
//! Resumable: finished viewpoints go to `<out>.parts/` through `aigen_data::shard::ShardDir`
//! (one TSV row per viewpoint, chunk files written whole via temp + fsync + rename, a plan
//! fingerprint of the weights, architecture, preprocessing and viewpoint list). A rerun after a
//! crash does only the missing chunks; a rerun with other weights or inputs is refused. When all
//! chunks exist the output file is written atomically and the parts folder removed. The output
//! format is not in the fingerprint: rerunning with another `--format` reuses the parts.

use crate::Outcome;
use aigen_data::features::write::{parse_tsv_line, tsv_line, FeatureWriter, ViewGeometry};
use aigen_data::features::{FeatureFormat, FeatureKey, ViewFeatures, VIEWS_PER_PANORAMA};
use aigen_data::shard::{ShardDir, ShardPlan};
use aigen_model::resnet::{
    load_image, Arch, ImageEncoder, Preprocess, ResNetConfig, RgbImage, ToTensor,
};
use anyhow::{bail, Context};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use tch::Device;

#[derive(clap::Args)]
pub struct ExtractArgs {
    /// Root of the view images: `<images>/<scan>/<viewpoint>_rgb/<ix>.jpg`, ix = 0..35.
    #[arg(long)]
    pub images: PathBuf,
    /// Output feature file.
    #[arg(long)]
    pub out: PathBuf,
    /// Output layout; default from the extension of --out, else tsv.
    #[arg(long, value_parser = ["tsv", "hdf5", "safetensors"])]
    pub format: Option<String>,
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
    #[arg(long, alias = "model", default_value = "resnet152", value_parser = ["resnet50", "resnet101", "resnet152", "clip-vit-b16"])]
    pub arch: String,
    /// CLIP's feature: `projected` (the 512-d image embedding, as HAMT/DUET) or `pooled` (the
    /// 768-d post-LayerNorm CLS).
    #[arg(long, default_value = "projected", value_parser = ["projected", "pooled"])]
    pub clip_output: String,
    /// Views decoded ahead of the network. Each forward pass is exactly one viewpoint's 36
    /// views, so features never depend on where a (resumed) run started or on this value.
    #[arg(long, default_value_t = 72)]
    pub batch: usize,
    /// `cpu`, `cuda` or `cuda:N`.
    #[arg(long, default_value = "cpu")]
    pub device: String,
    /// `center-crop`: torchvision's ImageNet eval transform (Resize 256, CenterCrop 224).
    /// `full`: the whole view resized to --full-size (640x480 views at 640x480: untouched).
    #[arg(long, default_value = "center-crop", value_parser = ["center-crop", "full"])]
    pub preprocess: String,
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

/// One viewpoint folder with its 36 view files in view-index order.
#[derive(Clone, Debug)]
pub(crate) struct Viewpoint {
    pub key: FeatureKey,
    pub files: Vec<PathBuf>,
}

/// Lists `<root>/<scan>/<viewpoint>_rgb/` folders, sorted by scan then viewpoint, and checks
/// that each holds exactly the files `0..35.<ext>`.
pub(crate) fn discover(root: &Path, ext: &str) -> anyhow::Result<Vec<Viewpoint>> {
    let read = |d: &Path| -> anyhow::Result<Vec<PathBuf>> {
        let mut v = Vec::new();
        for e in std::fs::read_dir(d).with_context(|| format!("{}: cannot list", d.display()))? {
            v.push(
                e.with_context(|| format!("{}: cannot list", d.display()))?
                    .path(),
            );
        }
        v.sort();
        Ok(v)
    };
    let mut out = Vec::new();
    for scan_dir in read(root)?.into_iter().filter(|p| p.is_dir()) {
        let scan = file_name(&scan_dir)?;
        for vp_dir in read(&scan_dir)?.into_iter().filter(|p| p.is_dir()) {
            let Some(vp) = file_name(&vp_dir)?.strip_suffix("_rgb").map(str::to_owned) else {
                continue;
            };
            let mut present = [false; VIEWS_PER_PANORAMA];
            let mut extra = Vec::new();
            for f in read(&vp_dir)? {
                let name = file_name(&f)?;
                let ix = name
                    .strip_suffix(&format!(".{ext}"))
                    .and_then(|s| s.parse::<usize>().ok());
                match ix {
                    Some(i) if i < VIEWS_PER_PANORAMA => present[i] = true,
                    _ => extra.push(name),
                }
            }
            let key = FeatureKey::new(scan.as_str(), vp.as_str());
            if let Some(i) = present.iter().position(|p| !p) {
                let found = present.iter().filter(|p| **p).count();
                bail!(
                    "{}: viewpoint `{key}`: view {i} ({i}.{ext}) is missing ({found} of {VIEWS_PER_PANORAMA} views present)",
                    vp_dir.display()
                );
            }
            if !extra.is_empty() {
                bail!(
                    "{}: viewpoint `{key}`: unexpected files beside the {VIEWS_PER_PANORAMA} views: {} (expected only 0..35.{ext})",
                    vp_dir.display(),
                    extra.join(", ")
                );
            }
            let files = (0..VIEWS_PER_PANORAMA)
                .map(|i| vp_dir.join(format!("{i}.{ext}")))
                .collect();
            out.push(Viewpoint { key, files });
        }
    }
    if out.is_empty() {
        bail!(
            "{}: no `<scan>/<viewpoint>_rgb/` folders with views found",
            root.display()
        );
    }
    Ok(out)
}

fn file_name(p: &Path) -> anyhow::Result<String> {
    p.file_name()
        .and_then(|n| n.to_str())
        .map(str::to_owned)
        .with_context(|| format!("{}: file name is not UTF-8", p.display()))
}

/// Everything about a run except the images' work list and the output format.
pub(crate) struct Job {
    pub encoder: ImageEncoder,
    /// Describes the weights for the fingerprint (path, size, mtime; or the random seed).
    pub weights_id: String,
    pub batch: usize,
    pub chunk: usize,
    pub vfov: f64,
    pub progress: bool,
    /// Stop (as if killed) after this many chunks: lets the tests exercise resumption.
    pub stop_after_chunks: Option<usize>,
}

/// Preprocessed views of one viewpoint, or the error naming its file.
type Decoded = (usize, anyhow::Result<(Vec<RgbImage>, (u32, u32))>);

/// Runs the extraction; returns the number of viewpoints written, or `None` when stopped early.
pub(crate) fn extract(
    job: &Job,
    viewpoints: &[Viewpoint],
    out: &Path,
    format: FeatureFormat,
) -> anyhow::Result<Option<usize>> {
    let mut parts = out.as_os_str().to_owned();
    parts.push(".parts");
    let parts = PathBuf::from(parts);
    let plan = plan(job, viewpoints);
    let shards = ShardDir::open(&parts, plan.clone())?;
    let pending = shards.pending(None, false)?;
    let todo: Vec<usize> = pending.iter().flat_map(|&c| plan.chunk_range(c)).collect();
    if todo.len() < viewpoints.len() {
        tracing::info!(
            "{}: resuming, {} of {} viewpoints already done",
            parts.display(),
            viewpoints.len() - todo.len(),
            viewpoints.len()
        );
    }
    let bar = if job.progress {
        indicatif::ProgressBar::new(viewpoints.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "extracting {bar:40} {pos}/{len} viewpoints {per_sec} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
    );
    bar.set_position((viewpoints.len() - todo.len()) as u64);
    let started = std::time::Instant::now();
    let mut run = Pending {
        job,
        viewpoints,
        shards: &shards,
        plan: &plan,
        pending: &pending,
        todo: &todo,
        bar: &bar,
        lines: vec![None; todo.len()],
        next_chunk: 0,
        chunks_done: 0,
    };
    let written = run.encode_all()?;
    bar.finish_and_clear();
    let Some(done_now) = written else {
        return Ok(None);
    };
    if done_now > 0 {
        let secs = started.elapsed().as_secs_f64();
        tracing::info!(
            "{done_now} viewpoints ({} views) in {secs:.1} s: {:.2} views/s",
            done_now * VIEWS_PER_PANORAMA,
            (done_now * VIEWS_PER_PANORAMA) as f64 / secs
        );
    }
    assemble(job, viewpoints, &shards, &plan, &parts, out, format)?;
    Ok(Some(viewpoints.len()))
}

/// The shard plan, fingerprinted by the weights, the network's and preprocessing's typed
/// settings (serialised, not Debug text, which may change with any refactor), the field of
/// view and the viewpoint list.
fn plan(job: &Job, viewpoints: &[Viewpoint]) -> ShardPlan {
    use aigen_data::digest::{fnv1a64_from as fnv1a, FNV1A64_OFFSET};
    let mut h = fnv1a(FNV1A64_OFFSET, job.weights_id.as_bytes());
    let typed = serde_json::json!({"net": job.encoder.net.settings(), "preprocess": job.encoder.preprocess});
    h = fnv1a(h, typed.to_string().as_bytes());
    h = fnv1a(h, format!("vfov={}", job.vfov).as_bytes());
    for v in viewpoints {
        h = fnv1a(h, v.key.to_string().as_bytes());
        h = fnv1a(h, b"\n");
    }
    ShardPlan {
        fingerprint: format!("{h:016x}"),
        total_items: viewpoints.len(),
        chunk_size: job.chunk.max(1),
    }
}

/// The viewpoints still to do, encoded and written chunk by chunk in order.
struct Pending<'a> {
    job: &'a Job,
    viewpoints: &'a [Viewpoint],
    shards: &'a ShardDir,
    plan: &'a ShardPlan,
    pending: &'a [usize],
    todo: &'a [usize],
    bar: &'a indicatif::ProgressBar,
    /// The finished TSV row of each `todo` viewpoint, until its chunk is written.
    lines: Vec<Option<String>>,
    /// Index into `pending` of the next chunk to write.
    next_chunk: usize,
    chunks_done: usize,
}

impl Pending<'_> {
    /// Decodes on a second thread (one viewpoint ahead of the network) and encodes one
    /// viewpoint per forward pass; `None` when stopped early.
    fn encode_all(&mut self) -> anyhow::Result<Option<usize>> {
        let (tx, rx) = mpsc::sync_channel::<Decoded>(2);
        let preprocess = self.job.encoder.preprocess.clone();
        let (viewpoints, todo) = (self.viewpoints, self.todo);
        std::thread::scope(|s| -> anyhow::Result<Option<usize>> {
            // Owned here, so that returning early unblocks the decoding thread.
            let rx = rx;
            s.spawn(move || {
                for &i in todo {
                    let r = decode_viewpoint(&viewpoints[i], &preprocess);
                    if tx.send((i, r)).is_err() {
                        return;
                    }
                }
            });
            let dim = self.job.encoder.feature_dim() as usize;
            let mut geometry: Option<((u32, u32), FeatureKey)> = None;
            // Views waiting for a forward pass: (viewpoint position in `todo`, pixels).
            let mut queue: Vec<(usize, RgbImage)> = Vec::new();
            let mut feats: Vec<Vec<f32>> = vec![Vec::new(); todo.len()];
            let mut received = 0;
            // A bad viewpoint stops intake, but the views already queued (whole viewpoints)
            // are still encoded and their chunks written before the error is returned.
            let mut failed: Option<anyhow::Error> = None;
            let intake = |received: usize, failed: &Option<anyhow::Error>| {
                received < todo.len() && failed.is_none()
            };
            while intake(received, &failed) || !queue.is_empty() {
                if intake(received, &failed) && queue.len() < self.job.batch.max(1) {
                    let (i, r) = rx.recv().context("image decoding thread stopped")?;
                    match r
                        .map_err(Some)
                        .and_then(|v| check_size(&mut geometry, &viewpoints[i].key, v))
                    {
                        Ok(pixels) => {
                            debug_assert_eq!(todo[received], i);
                            queue.extend(pixels.into_iter().map(|p| (received, p)));
                            received += 1;
                        }
                        Err(e) => failed = e,
                    }
                    continue;
                }
                // One viewpoint per forward pass: libtorch's kernels may round differently for
                // other batch shapes, and a resumed run must reproduce an uninterrupted one
                // bit for bit.
                let first = queue[0].0;
                let n = queue.iter().take_while(|(t, _)| *t == first).count();
                let batch: Vec<(usize, RgbImage)> = queue.drain(..n).collect();
                let values = self.encode(&batch)?;
                let size = geometry.as_ref().map(|g| g.0).unwrap_or_default();
                for ((t, _), row) in batch.iter().zip(values.chunks_exact(dim)) {
                    feats[*t].extend_from_slice(row);
                    if feats[*t].len() == VIEWS_PER_PANORAMA * dim {
                        let f = std::mem::take(&mut feats[*t]);
                        self.lines[*t] = Some(self.row(*t, dim, f, size));
                        self.bar.inc(1);
                    }
                }
                if self.flush()? {
                    return Ok(None);
                }
            }
            match failed {
                Some(e) => Err(e),
                None => Ok(Some(todo.len())),
            }
        })
    }

    /// The features of a batch of views, row-major `(views, D)`.
    fn encode(&self, batch: &[(usize, RgbImage)]) -> anyhow::Result<Vec<f32>> {
        let imgs: Vec<RgbImage> = batch.iter().map(|(_, p)| p.clone()).collect();
        let encoder = &self.job.encoder;
        let x = encoder
            .preprocess
            .to_tensor(&imgs)?
            .to_device(encoder.device());
        let f = encoder
            .net
            .features(&x)?
            .to_device(Device::Cpu)
            .contiguous();
        let mut values = vec![0f32; f.numel()];
        f.f_copy_data(&mut values, f.numel())?;
        Ok(values)
    }

    /// The TSV row of the `t`-th viewpoint to do.
    fn row(&self, t: usize, dim: usize, features: Vec<f32>, size: (u32, u32)) -> String {
        let vf = ViewFeatures::new(dim, features).expect("36 rows of D collected");
        let g = ViewGeometry {
            image_w: size.0,
            image_h: size.1,
            vfov: self.job.vfov,
        };
        tsv_line(&self.viewpoints[self.todo[t]].key, &g, &vf)
    }

    /// Writes every chunk whose viewpoints are all finished, in order; true when the job's
    /// `stop_after_chunks` is reached.
    fn flush(&mut self) -> anyhow::Result<bool> {
        let mut start = self.pending[..self.next_chunk]
            .iter()
            .map(|&c| self.plan.chunk_range(c).len())
            .sum::<usize>();
        while self.next_chunk < self.pending.len() {
            let c = self.pending[self.next_chunk];
            let len = self.plan.chunk_range(c).len();
            if !self.lines[start..start + len].iter().all(Option::is_some) {
                break;
            }
            let chunk_lines: Vec<String> = self.lines[start..start + len]
                .iter_mut()
                .map(|l| l.take().expect("checked above"))
                .collect();
            self.shards.write_chunk(c, &chunk_lines)?;
            self.next_chunk += 1;
            start += len;
            self.chunks_done += 1;
            if self.job.stop_after_chunks == Some(self.chunks_done) {
                return Ok(true);
            }
        }
        Ok(false)
    }
}

/// A decoded viewpoint's pixels, if its views have the size of the first viewpoint's (one
/// output file holds one view size); the error that stops intake otherwise.
fn check_size(
    geometry: &mut Option<((u32, u32), FeatureKey)>,
    key: &FeatureKey,
    (pixels, size): (Vec<RgbImage>, (u32, u32)),
) -> std::result::Result<Vec<RgbImage>, Option<anyhow::Error>> {
    match geometry {
        None => *geometry = Some((size, key.clone())),
        Some((s0, k0)) if *s0 != size => {
            return Err(Some(anyhow::anyhow!(
                "viewpoint `{key}`: views are {}x{}, those of `{k0}` are {}x{} (one output file holds one view size)",
                size.0, size.1, s0.0, s0.1
            )));
        }
        Some(_) => {}
    }
    Ok(pixels)
}

/// Every chunk is on disk: writes the output through the checking writer, then drops the parts.
fn assemble(
    job: &Job,
    viewpoints: &[Viewpoint],
    shards: &ShardDir,
    plan: &ShardPlan,
    parts: &Path,
    out: &Path,
    format: FeatureFormat,
) -> anyhow::Result<()> {
    let dim = job.encoder.feature_dim() as usize;
    let keys = viewpoints.iter().map(|v| v.key.clone()).collect();
    let first_line = std::fs::read_to_string(shards.chunk_path(0))
        .with_context(|| format!("{}: cannot read", shards.chunk_path(0).display()))?;
    let geometry = parse_geometry(
        &shards.chunk_path(0),
        first_line.lines().next().unwrap_or(""),
    )?;
    let mut writer = FeatureWriter::create(out, format, geometry, keys, dim)?;
    for c in 0..plan.chunk_count() {
        let path = shards.chunk_path(c);
        if let aigen_data::shard::ChunkState::Damaged(why) = shards.check(c) {
            bail!("{}: {why}: delete it to have it redone", parts.display());
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("{}: cannot read", path.display()))?;
        let source = path.display().to_string();
        for (n, line) in text.lines().enumerate() {
            let (key, f) = parse_tsv_line(&source, n + 1, line)?;
            writer.push(&key, &f)?;
        }
    }
    let written_to = writer.finish()?;
    std::fs::remove_dir_all(parts)
        .with_context(|| format!("{}: cannot remove the finished parts", parts.display()))?;
    tracing::info!(
        "wrote {} viewpoints x 36 x {dim} to {} ({format})",
        viewpoints.len(),
        written_to.display()
    );
    Ok(())
}

/// `image_w`, `image_h`, `vfov` of a chunk row (all rows of a run share them).
fn parse_geometry(path: &Path, line: &str) -> anyhow::Result<ViewGeometry> {
    let f: Vec<&str> = line.split('\t').collect();
    let bad = || anyhow::anyhow!("{}: line 1: not a feature row", path.display());
    if f.len() != 6 {
        return Err(bad());
    }
    Ok(ViewGeometry {
        image_w: f[2].parse().map_err(|_| bad())?,
        image_h: f[3].parse().map_err(|_| bad())?,
        vfov: f[4].parse().map_err(|_| bad())?,
    })
}

/// Decodes and preprocesses the 36 views; all must have one size (returned as the view size).
fn decode_viewpoint(
    vp: &Viewpoint,
    preprocess: &Preprocess,
) -> anyhow::Result<(Vec<RgbImage>, (u32, u32))> {
    let mut size = None;
    let mut out = Vec::with_capacity(vp.files.len());
    for f in &vp.files {
        let img = load_image(f).with_context(|| format!("viewpoint `{}`", vp.key))?;
        let dims = img.dimensions();
        match size {
            None => size = Some(dims),
            Some(s) if s != dims => bail!(
                "{}: viewpoint `{}`: view is {}x{}, view 0 is {}x{}",
                f.display(),
                vp.key,
                dims.0,
                dims.1,
                s.0,
                s.1
            ),
            Some(_) => {}
        }
        out.push(preprocess.pixels(&img));
    }
    Ok((out, size.unwrap_or_default()))
}

fn weights_id(path: &Path) -> anyhow::Result<String> {
    let meta =
        std::fs::metadata(path).with_context(|| format!("{}: cannot read", path.display()))?;
    let mtime = meta
        .modified()
        .ok()
        .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
        .map(|d| d.as_nanos())
        .unwrap_or(0);
    let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned());
    Ok(format!(
        "{} size={} mtime={mtime}",
        abs.display(),
        meta.len()
    ))
}

pub fn run(a: ExtractArgs) -> anyhow::Result<Outcome> {
    let format = match a.format.as_deref() {
        Some("hdf5") => FeatureFormat::Hdf5,
        Some("safetensors") => FeatureFormat::Safetensors,
        Some(_) => FeatureFormat::Tsv,
        None => match FeatureFormat::from_path(&a.out) {
            Some(f) => f,
            None => FeatureFormat::Tsv,
        },
    };
    let device = aigen_model::device::open_device(&a.device)?;
    let (mut encoder, weights_id) = if a.arch == "clip-vit-b16" {
        clip_encoder(&a, device)?
    } else {
        resnet_encoder(&a, device)?
    };
    if a.preprocess == "full" {
        if a.arch == "clip-vit-b16" {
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
    let job = Job {
        encoder,
        weights_id,
        batch: a.batch,
        chunk: a.chunk,
        vfov: a.vfov,
        progress: true,
        stop_after_chunks: None,
    };
    extract(&job, &viewpoints, &a.out, format)?;
    Ok(Outcome::Ok)
}

/// A ResNet of `--arch` with `--weights` (or seeded random weights), and its weights' id.
fn resnet_encoder(a: &ExtractArgs, device: Device) -> anyhow::Result<(ImageEncoder, String)> {
    let arch: Arch = a.arch.parse().map_err(anyhow::Error::msg)?;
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
            a.arch
        ),
    })
}

/// CLIP ViT-B/16's vision tower from a Hugging Face directory (or seeded random weights).
fn clip_encoder(a: &ExtractArgs, device: Device) -> anyhow::Result<(ImageEncoder, String)> {
    use aigen_model::clip::{ClipOutput, ClipVision, ClipVisionConfig};
    let output = match a.clip_output.as_str() {
        "pooled" => ClipOutput::Pooled,
        _ => ClipOutput::Projected,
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

#[cfg(test)]
mod tests {
    use super::*;
    use aigen_data::features::{open_store, OpenOptions};

    fn tiny_encoder() -> ImageEncoder {
        let config = ResNetConfig {
            stem_width: 8,
            planes: [4, 4, 8, 8],
            blocks: [1, 1, 1, 1],
        };
        let mut enc = ImageEncoder::random(&config, Device::Cpu, 3).unwrap();
        enc.preprocess = Preprocess::full_view(32, 24);
        enc
    }

    /// `scans` x `vps` viewpoints of 36 small PNG views with distinct contents.
    fn write_views(root: &Path, scans: usize, vps: usize) {
        for s in 0..scans {
            for v in 0..vps {
                let dir = root.join(format!("scan{s}")).join(format!("vp{v}_rgb"));
                std::fs::create_dir_all(&dir).unwrap();
                for i in 0..36u32 {
                    let img = RgbImage::from_fn(40, 30, |x, y| {
                        aigen_model::resnet::Rgb([
                            (x * 6 + i) as u8,
                            (y * 8 + v as u32 * 40) as u8,
                            (s * 90) as u8,
                        ])
                    });
                    img.save(dir.join(format!("{i}.png"))).unwrap();
                }
            }
            // Semantic renders beside the RGB folders are ignored.
            std::fs::create_dir_all(root.join(format!("scan{s}")).join("vp0")).unwrap();
        }
    }

    fn job(stop: Option<usize>) -> Job {
        Job {
            encoder: tiny_encoder(),
            weights_id: "test".into(),
            batch: 10,
            chunk: 2,
            vfov: 60.0,
            progress: false,
            stop_after_chunks: stop,
        }
    }

    #[test]
    fn interrupted_run_resumes_to_the_same_file() {
        let d = tempfile::tempdir().unwrap();
        let images = d.path().join("views");
        write_views(&images, 2, 3);
        let vps = discover(&images, "png").unwrap();
        assert_eq!(vps.len(), 6);
        assert_eq!(vps[4].key.to_string(), "scan1_vp1");
        // Uninterrupted.
        let a = d.path().join("a.tsv");
        assert_eq!(
            extract(&job(None), &vps, &a, FeatureFormat::Tsv).unwrap(),
            Some(6)
        );
        // Killed after one chunk: its viewpoints are kept; the rerun does the rest.
        let b = d.path().join("b.tsv");
        assert_eq!(
            extract(&job(Some(1)), &vps, &b, FeatureFormat::Tsv).unwrap(),
            None
        );
        assert!(!b.exists());
        let parts = d.path().join("b.tsv.parts");
        assert!(parts.join("chunk-000000.jsonl").is_file());
        assert!(!parts.join("chunk-000001.jsonl").exists());
        assert_eq!(
            extract(&job(None), &vps, &b, FeatureFormat::Tsv).unwrap(),
            Some(6)
        );
        assert!(!parts.exists());
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        // Other weights with leftover parts are refused rather than mixed.
        let c = d.path().join("c.tsv");
        extract(&job(Some(1)), &vps, &c, FeatureFormat::Tsv).unwrap();
        let mut other = job(None);
        other.weights_id = "other".into();
        let e = extract(&other, &vps, &c, FeatureFormat::Tsv).unwrap_err();
        assert!(
            format!("{e:#}").contains("other arguments or inputs"),
            "{e:#}"
        );

        // The stores read every format back with the same numbers and view geometry.
        let tsv = open_store(&a, &OpenOptions::default()).unwrap();
        assert_eq!(tsv.dim(), 32);
        let line = std::fs::read_to_string(&a).unwrap();
        assert!(
            line.starts_with("scan0\tvp0\t40\t30\t60\t"),
            "{}",
            &line[..30]
        );
        for (name, format) in [
            ("x.safetensors", FeatureFormat::Safetensors),
            ("x.hdf5", FeatureFormat::Hdf5),
        ] {
            let p = d.path().join(name);
            extract(&job(None), &vps, &p, format).unwrap();
            let s = open_store(&p, &OpenOptions::default()).unwrap();
            for v in &vps {
                assert_eq!(
                    s.get_key(&v.key).unwrap(),
                    tsv.get_key(&v.key).unwrap(),
                    "{name}"
                );
            }
        }
        // Rows are the network's features of each view, in view-index order.
        let enc = tiny_encoder();
        let imgs: Vec<RgbImage> = vps[4]
            .files
            .iter()
            .map(|f| load_image(f).unwrap())
            .collect();
        let want = enc.encode(&imgs).unwrap();
        let got = tsv.get_key(&vps[4].key).unwrap();
        let mut w = vec![0f32; want.numel()];
        want.copy_data(&mut w, want.numel());
        assert_eq!(got.as_slice(), &w[..]);
    }

    #[test]
    fn bad_inputs_name_the_file_and_viewpoint() {
        let d = tempfile::tempdir().unwrap();
        let images = d.path().join("views");
        write_views(&images, 1, 2);
        let vp1 = images.join("scan0").join("vp1_rgb");
        std::fs::remove_file(vp1.join("17.png")).unwrap();
        let e = discover(&images, "png").unwrap_err().to_string();
        assert!(
            e.contains("vp1_rgb")
                && e.contains("`scan0_vp1`")
                && e.contains("view 17 (17.png) is missing"),
            "{e}"
        );
        std::fs::write(vp1.join("17.png"), b"not a png").unwrap();
        std::fs::write(vp1.join("36.png"), b"").unwrap();
        let e = discover(&images, "png").unwrap_err().to_string();
        assert!(
            e.contains("unexpected files") && e.contains("36.png"),
            "{e}"
        );
        std::fs::remove_file(vp1.join("36.png")).unwrap();
        let vps = discover(&images, "png").unwrap();
        let out = d.path().join("f.tsv");
        let e = extract(&job(None), &vps, &out, FeatureFormat::Tsv).unwrap_err();
        let msg = format!("{e:#}");
        assert!(
            msg.contains("viewpoint `scan0_vp1`")
                && msg.contains("17.png")
                && msg.contains("cannot decode"),
            "{msg}"
        );
        // With one viewpoint per chunk, the viewpoint before the bad one is kept on disk.
        let mut j = job(None);
        j.chunk = 1;
        let out = d.path().join("g.tsv");
        assert!(extract(&j, &vps, &out, FeatureFormat::Tsv).is_err());
        assert!(d
            .path()
            .join("g.tsv.parts")
            .join("chunk-000000.jsonl")
            .is_file());
        let e = discover(&d.path().join("nothing"), "jpg")
            .unwrap_err()
            .to_string();
        assert!(e.contains("nothing"), "{e}");
    }
}
