//! Image features of per-viewpoint view images (ResNet or CLIP), written in the layouts
//! `aigen_data::features` reads (Matterport3DSimulator TSV, HDF5, safetensors); what
//! `aigen features extract` runs.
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
//! format is not in the fingerprint: rerunning with another format reuses the parts.

use crate::error::{InferError, Result};
use aigen_data::features::write::{parse_tsv_line, tsv_line, FeatureWriter, ViewGeometry};
use aigen_data::features::{FeatureFormat, FeatureKey, ViewFeatures, VIEWS_PER_PANORAMA};
use aigen_data::shard::{ShardDir, ShardPlan};
use aigen_model::resnet::{load_image, ImageEncoder, Preprocess, RgbImage, ToTensor};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use tch::Device;

/// Returns early with an input error (the message names the file and the viewpoint).
macro_rules! bail {
    ($($t:tt)*) => {
        return Err(InferError::Input(format!($($t)*)))
    };
}

fn file_error(path: &Path, what: &str, e: std::io::Error) -> InferError {
    InferError::Input(format!("{}: {what}: {e}", path.display()))
}

/// How far an extraction is (for a progress bar): viewpoints done of all.
pub trait ExtractProgress {
    fn start(&mut self, _total: usize, _done: usize) {}
    fn viewpoint_done(&mut self) {}
    fn finish(&mut self) {}
}

/// Reports nothing.
pub struct NoProgress;
impl ExtractProgress for NoProgress {}

/// One viewpoint folder with its 36 view files in view-index order.
#[derive(Clone, Debug)]
pub struct Viewpoint {
    pub key: FeatureKey,
    pub files: Vec<PathBuf>,
}

/// Lists `<root>/<scan>/<viewpoint>_rgb/` folders, sorted by scan then viewpoint, and checks
/// that each holds exactly the files `0..35.<ext>`.
pub fn discover(root: &Path, ext: &str) -> Result<Vec<Viewpoint>> {
    let read = |d: &Path| -> Result<Vec<PathBuf>> {
        let mut v = Vec::new();
        for e in std::fs::read_dir(d).map_err(|e| file_error(d, "cannot list", e))? {
            v.push(e.map_err(|e| file_error(d, "cannot list", e))?.path());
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

fn file_name(p: &Path) -> Result<String> {
    p.file_name()
        .and_then(|n| n.to_str())
        .map(str::to_owned)
        .ok_or_else(|| InferError::Input(format!("{}: file name is not UTF-8", p.display())))
}

/// Everything about a run except the images' work list and the output format.
pub struct ExtractJob {
    pub encoder: ImageEncoder,
    /// Describes the weights for the fingerprint (path, size, mtime; or the random seed).
    pub weights_id: String,
    pub batch: usize,
    pub chunk: usize,
    pub vfov: f64,
    /// Stop (as if killed) after this many chunks: lets the tests exercise resumption.
    pub stop_after_chunks: Option<usize>,
}

/// Preprocessed views of one viewpoint, or the error naming its file.
type Decoded = (usize, Result<(Vec<RgbImage>, (u32, u32))>);

/// Runs the extraction; returns the number of viewpoints written, or `None` when stopped early.
pub fn extract(
    job: &ExtractJob,
    viewpoints: &[Viewpoint],
    out: &Path,
    format: FeatureFormat,
    progress: &mut dyn ExtractProgress,
) -> Result<Option<usize>> {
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
    progress.start(viewpoints.len(), viewpoints.len() - todo.len());
    let started = std::time::Instant::now();
    let mut run = Pending {
        job,
        viewpoints,
        shards: &shards,
        plan: &plan,
        pending: &pending,
        todo: &todo,
        progress: &mut *progress,
        lines: vec![None; todo.len()],
        next_chunk: 0,
        chunks_done: 0,
    };
    let written = run.encode_all()?;
    progress.finish();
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
fn plan(job: &ExtractJob, viewpoints: &[Viewpoint]) -> ShardPlan {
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
    job: &'a ExtractJob,
    viewpoints: &'a [Viewpoint],
    shards: &'a ShardDir,
    plan: &'a ShardPlan,
    pending: &'a [usize],
    todo: &'a [usize],
    progress: &'a mut dyn ExtractProgress,
    /// The finished TSV row of each `todo` viewpoint, until its chunk is written.
    lines: Vec<Option<String>>,
    /// Index into `pending` of the next chunk to write.
    next_chunk: usize,
    chunks_done: usize,
}

impl Pending<'_> {
    /// Decodes on a second thread (one viewpoint ahead of the network) and encodes one
    /// viewpoint per forward pass; `None` when stopped early.
    fn encode_all(&mut self) -> Result<Option<usize>> {
        let (tx, rx) = mpsc::sync_channel::<Decoded>(2);
        let preprocess = self.job.encoder.preprocess.clone();
        let (viewpoints, todo) = (self.viewpoints, self.todo);
        std::thread::scope(|s| -> Result<Option<usize>> {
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
            let mut failed: Option<InferError> = None;
            let intake = |received: usize, failed: &Option<InferError>| {
                received < todo.len() && failed.is_none()
            };
            while intake(received, &failed) || !queue.is_empty() {
                if intake(received, &failed) && queue.len() < self.job.batch.max(1) {
                    let (i, r) = rx
                        .recv()
                        .map_err(|_| InferError::Input("image decoding thread stopped".into()))?;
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
                        self.progress.viewpoint_done();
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
    fn encode(&self, batch: &[(usize, RgbImage)]) -> Result<Vec<f32>> {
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
        f.f_copy_data(&mut values, f.numel())
            .map_err(InferError::torch("view features"))?;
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
    fn flush(&mut self) -> Result<bool> {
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
) -> std::result::Result<Vec<RgbImage>, Option<InferError>> {
    match geometry {
        None => *geometry = Some((size, key.clone())),
        Some((s0, k0)) if *s0 != size => {
            return Err(Some(InferError::Input(format!(
                "viewpoint `{key}`: views are {}x{}, those of `{k0}` are {}x{} (one output file holds one view size)",
                size.0, size.1, s0.0, s0.1
            ))));
        }
        Some(_) => {}
    }
    Ok(pixels)
}

/// Every chunk is on disk: writes the output through the checking writer, then drops the parts.
fn assemble(
    job: &ExtractJob,
    viewpoints: &[Viewpoint],
    shards: &ShardDir,
    plan: &ShardPlan,
    parts: &Path,
    out: &Path,
    format: FeatureFormat,
) -> Result<()> {
    let dim = job.encoder.feature_dim() as usize;
    let keys = viewpoints.iter().map(|v| v.key.clone()).collect();
    let first_line = std::fs::read_to_string(shards.chunk_path(0))
        .map_err(|e| file_error(&shards.chunk_path(0), "cannot read", e))?;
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
        let text =
            std::fs::read_to_string(&path).map_err(|e| file_error(&path, "cannot read", e))?;
        let source = path.display().to_string();
        for (n, line) in text.lines().enumerate() {
            let (key, f) = parse_tsv_line(&source, n + 1, line)?;
            writer.push(&key, &f)?;
        }
    }
    let written_to = writer.finish()?;
    std::fs::remove_dir_all(parts)
        .map_err(|e| file_error(parts, "cannot remove the finished parts", e))?;
    tracing::info!(
        "wrote {} viewpoints x 36 x {dim} to {} ({format})",
        viewpoints.len(),
        written_to.display()
    );
    Ok(())
}

/// `image_w`, `image_h`, `vfov` of a chunk row (all rows of a run share them).
fn parse_geometry(path: &Path, line: &str) -> Result<ViewGeometry> {
    let f: Vec<&str> = line.split('\t').collect();
    let bad = || InferError::Input(format!("{}: line 1: not a feature row", path.display()));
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
) -> Result<(Vec<RgbImage>, (u32, u32))> {
    let mut size = None;
    let mut out = Vec::with_capacity(vp.files.len());
    for f in &vp.files {
        let img =
            load_image(f).map_err(|e| InferError::Input(format!("viewpoint `{}`: {e}", vp.key)))?;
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

pub fn weights_id(path: &Path) -> Result<String> {
    let meta = std::fs::metadata(path).map_err(|e| file_error(path, "cannot read", e))?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use aigen_data::features::{open_store, OpenOptions};
    use aigen_model::resnet::ResNetConfig;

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

    fn job(stop: Option<usize>) -> ExtractJob {
        ExtractJob {
            encoder: tiny_encoder(),
            weights_id: "test".into(),
            batch: 10,
            chunk: 2,
            vfov: 60.0,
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
            extract(&job(None), &vps, &a, FeatureFormat::Tsv, &mut NoProgress).unwrap(),
            Some(6)
        );
        // Killed after one chunk: its viewpoints are kept; the rerun does the rest.
        let b = d.path().join("b.tsv");
        assert_eq!(
            extract(&job(Some(1)), &vps, &b, FeatureFormat::Tsv, &mut NoProgress).unwrap(),
            None
        );
        assert!(!b.exists());
        let parts = d.path().join("b.tsv.parts");
        assert!(parts.join("chunk-000000.jsonl").is_file());
        assert!(!parts.join("chunk-000001.jsonl").exists());
        assert_eq!(
            extract(&job(None), &vps, &b, FeatureFormat::Tsv, &mut NoProgress).unwrap(),
            Some(6)
        );
        assert!(!parts.exists());
        assert_eq!(std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
        // Other weights with leftover parts are refused rather than mixed.
        let c = d.path().join("c.tsv");
        extract(&job(Some(1)), &vps, &c, FeatureFormat::Tsv, &mut NoProgress).unwrap();
        let mut other = job(None);
        other.weights_id = "other".into();
        let e = extract(&other, &vps, &c, FeatureFormat::Tsv, &mut NoProgress).unwrap_err();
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
            extract(&job(None), &vps, &p, format, &mut NoProgress).unwrap();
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
        let e = extract(&job(None), &vps, &out, FeatureFormat::Tsv, &mut NoProgress).unwrap_err();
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
        assert!(extract(&j, &vps, &out, FeatureFormat::Tsv, &mut NoProgress).is_err());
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
