//! The only home of padding and shape checks: plain per-trajectory inputs in, padded index
//! tensors out. Everything here is CPU-side bookkeeping; [`PrefixBatch::to_device`] makes the
//! tensors the model reads.

use crate::error::{ModelError, Result};
use serde::{Deserialize, Serialize};
use tch::{Device, Kind, Tensor};

/// Geometry of one trajectory step, as the data crate computes it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepGeometry {
    /// Heading change at this step, radians (clockwise positive).
    pub turn_rad: f32,
    /// Elevation change, radians.
    pub elevation_change_rad: f32,
    /// Distance travelled to reach this step, metres.
    pub distance_m: f32,
    /// Floor level (or level change) of this step.
    pub level: f32,
}

impl StepGeometry {
    /// The geometry features fed to the projection: `[sin turn, cos turn, sin elev, cos elev,
    /// distance_m, level]` (angles as sin/cos so that -pi and pi coincide).
    pub fn features(&self) -> [f32; GEOMETRY_FEATURES] {
        [
            self.turn_rad.sin(),
            self.turn_rad.cos(),
            self.elevation_change_rad.sin(),
            self.elevation_change_rad.cos(),
            self.distance_m,
            self.level,
        ]
    }
}

/// Width of [`StepGeometry::features`].
pub const GEOMETRY_FEATURES: usize = 6;

/// One trajectory's conditioning, in plain values.
#[derive(Debug, Clone, Default)]
pub struct TrajectoryInput {
    /// Per-step visual features, `steps x visual_width` row-major (`steps = geometry.len()`).
    pub visual: Vec<f32>,
    /// Per-step geometry; its length is the number of steps.
    pub geometry: Vec<StepGeometry>,
    /// Object-name token ids (generator vocabulary), in prompt order.
    pub object_tokens: Vec<i64>,
}

impl TrajectoryInput {
    /// Prompt positions under `config`, BOS included: the unpadded row [`PrefixBatch::new`]
    /// builds for this input.
    pub fn prompt_len(&self, config: &PrefixConfig) -> usize {
        let per_step = usize::from(config.use_visual) + usize::from(config.use_geometry);
        let objects = if config.use_objects {
            self.object_tokens.len()
        } else {
            0
        };
        self.geometry.len() * per_step + objects + 1
    }
}

/// Segment ids: which modality a prefix or text position carries.
pub const SEGMENT_VISUAL: i64 = 0;
pub const SEGMENT_OBJECT: i64 = 1;
pub const SEGMENT_GEOMETRY: i64 = 2;
pub const SEGMENT_TEXT: i64 = 3;
pub const SEGMENTS: i64 = 4;

/// Which modalities enter the prefix and how wide the visual features are: the layout that
/// batches are built for, so it lives here and [`crate::prefix`] (which embeds them) imports it,
/// not the other way round.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrefixConfig {
    /// Width F of the per-step visual features (2048 for ResNet-152 pool5).
    pub visual_width: i64,
    pub use_visual: bool,
    pub use_objects: bool,
    pub use_geometry: bool,
}

impl PrefixConfig {
    /// The paper's AIGeN: ResNet-152 features, object names, and (our addition) geometry.
    pub fn paper() -> Self {
        PrefixConfig {
            visual_width: 2048,
            use_visual: true,
            use_objects: true,
            use_geometry: true,
        }
    }

    pub fn validate(&self) -> Result<()> {
        if self.visual_width <= 0 {
            return Err(ModelError::config(
                "prefix.visual_width",
                "must be positive",
            ));
        }
        Ok(())
    }
}

/// A batch of flattened, left-padded prefixes (see [`crate::prefix`] for the order).
///
/// The prefix table the model gathers from has rows `[pad | visual (Nv) | geometry (Ng) |
/// objects (No) | BOS]`; `slot` holds, for every `(b, p)`, the row it takes.
#[derive(Debug, Clone)]
pub struct PrefixBatch {
    pub batch: usize,
    /// Padded prefix length P (BOS included).
    pub len: usize,
    pub visual_width: usize,
    /// `(Nv, F)` row-major.
    pub visual: Vec<f32>,
    /// `(Ng, GEOMETRY_FEATURES)` row-major.
    pub geometry: Vec<f32>,
    /// `(No)` object token ids.
    pub object_tokens: Vec<i64>,
    /// `(B, P)` table rows.
    pub slot: Vec<i64>,
    /// `(B, P)` segment ids.
    pub segment: Vec<i64>,
    /// `(B, P)` 1 = real position.
    pub mask: Vec<i64>,
}

impl PrefixBatch {
    /// Flattens and left-pads `inputs`; modalities switched off in `config` are skipped (their
    /// inputs may be empty). Errors name the example index and field.
    pub fn new(inputs: &[TrajectoryInput], config: &PrefixConfig, vocab: i64) -> Result<Self> {
        if inputs.is_empty() {
            return Err(ModelError::input("trajectories", "empty batch"));
        }
        let f = config.visual_width as usize;
        let mut visual = Vec::new();
        let mut geometry = Vec::new();
        let mut object_tokens = Vec::new();
        // Per example: (kind, local index) in flattening order; resolved to table rows below.
        let mut layouts: Vec<Vec<(i64, usize)>> = Vec::with_capacity(inputs.len());
        for (i, x) in inputs.iter().enumerate() {
            let steps = x.geometry.len();
            if config.use_visual && x.visual.len() != steps * f {
                return Err(ModelError::input(
                    &format!("trajectories[{i}].visual"),
                    format!("{} values for {steps} steps of width {f}", x.visual.len()),
                ));
            }
            if config.use_objects {
                if let Some(bad) = x.object_tokens.iter().find(|&&t| t < 0 || t >= vocab) {
                    return Err(ModelError::input(
                        &format!("trajectories[{i}].object_tokens"),
                        format!("token id {bad} outside vocabulary of {vocab}"),
                    ));
                }
            }
            let mut slots = Vec::new();
            for s in 0..steps {
                if config.use_visual {
                    slots.push((SEGMENT_VISUAL, visual.len() / f.max(1)));
                    visual.extend_from_slice(&x.visual[s * f..(s + 1) * f]);
                }
                if config.use_geometry {
                    slots.push((SEGMENT_GEOMETRY, geometry.len() / GEOMETRY_FEATURES));
                    geometry.extend_from_slice(&x.geometry[s].features());
                }
            }
            if config.use_objects {
                for &t in &x.object_tokens {
                    slots.push((SEGMENT_OBJECT, object_tokens.len()));
                    object_tokens.push(t);
                }
            }
            slots.push((SEGMENT_TEXT, 0));
            layouts.push(slots);
        }
        let nv = visual.len() / f.max(1);
        let ng = geometry.len() / GEOMETRY_FEATURES;
        let no = object_tokens.len();
        let bos_row = (1 + nv + ng + no) as i64;
        let len = layouts.iter().map(Vec::len).max().unwrap_or(1);
        let mut slot = Vec::with_capacity(inputs.len() * len);
        let mut segment = Vec::with_capacity(inputs.len() * len);
        let mut mask = Vec::with_capacity(inputs.len() * len);
        for slots in &layouts {
            for _ in slots.len()..len {
                slot.push(0);
                segment.push(SEGMENT_VISUAL);
                mask.push(0);
            }
            for &(kind, j) in slots {
                let row = match kind {
                    SEGMENT_VISUAL => 1 + j,
                    SEGMENT_GEOMETRY => 1 + nv + j,
                    SEGMENT_OBJECT => 1 + nv + ng + j,
                    _ => bos_row as usize,
                };
                slot.push(row as i64);
                segment.push(kind);
                mask.push(1);
            }
        }
        Ok(PrefixBatch {
            batch: inputs.len(),
            len,
            visual_width: f,
            visual,
            geometry,
            object_tokens,
            slot,
            segment,
            mask,
        })
    }

    /// The tensors the prefix module reads, on `device`.
    pub fn to_device(&self, device: Device) -> PrefixTensors {
        let (b, p) = (self.batch as i64, self.len as i64);
        let f = self.visual_width as i64;
        PrefixTensors {
            visual: Tensor::from_slice(&self.visual)
                .view([-1, f.max(1)])
                .to_device(device),
            geometry: Tensor::from_slice(&self.geometry)
                .view([-1, GEOMETRY_FEATURES as i64])
                .to_device(device),
            object_tokens: Tensor::from_slice(&self.object_tokens).to_device(device),
            slot: Tensor::from_slice(&self.slot)
                .view([b, p])
                .to_device(device),
            segment: Tensor::from_slice(&self.segment)
                .view([b, p])
                .to_device(device),
            mask: Tensor::from_slice(&self.mask)
                .view([b, p])
                .to_device(device),
        }
    }
}

/// Device tensors of a [`PrefixBatch`].
#[derive(Debug)]
pub struct PrefixTensors {
    /// `(Nv, F)` float.
    pub visual: Tensor,
    /// `(Ng, 6)` float.
    pub geometry: Tensor,
    /// `(No)` int64.
    pub object_tokens: Tensor,
    /// `(B, P)` int64 rows of the prefix table.
    pub slot: Tensor,
    /// `(B, P)` int64 segment ids.
    pub segment: Tensor,
    /// `(B, P)` int64, 1 = real.
    pub mask: Tensor,
}

impl PrefixTensors {
    pub fn batch(&self) -> i64 {
        self.slot.size()[0]
    }
    pub fn len(&self) -> i64 {
        self.slot.size()[1]
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Instructions for teacher forcing: `targets` = ids followed by EOS, right-padded with EOS.
#[derive(Debug)]
pub struct TextBatch {
    /// `(B, T)` int64.
    pub targets: Tensor,
    /// `(B, T)` int64, 1 on real targets (EOS included).
    pub mask: Tensor,
    /// Real target count per row (instruction length + 1).
    pub lengths: Vec<i64>,
}

impl TextBatch {
    /// Appends `eos` to each instruction and pads to the longest; `max_len` bounds the target
    /// length (instruction + EOS) and is an error to exceed, never a silent truncation.
    pub fn new(
        instructions: &[Vec<i64>],
        eos: i64,
        vocab: i64,
        max_len: usize,
        device: Device,
    ) -> Result<Self> {
        if instructions.is_empty() {
            return Err(ModelError::input("instructions", "empty batch"));
        }
        let t = instructions.iter().map(|x| x.len() + 1).max().unwrap_or(1);
        let mut targets = Vec::with_capacity(instructions.len() * t);
        let mut mask = Vec::with_capacity(instructions.len() * t);
        let mut lengths = Vec::with_capacity(instructions.len());
        for (i, ids) in instructions.iter().enumerate() {
            if ids.len() + 1 > max_len {
                return Err(ModelError::input(
                    &format!("instructions[{i}]"),
                    format!("{} tokens + EOS exceed the maximum of {max_len}", ids.len()),
                ));
            }
            if let Some(bad) = ids.iter().find(|&&x| x < 0 || x >= vocab) {
                return Err(ModelError::input(
                    &format!("instructions[{i}]"),
                    format!("token id {bad} outside vocabulary of {vocab}"),
                ));
            }
            targets.extend_from_slice(ids);
            targets.push(eos);
            mask.extend(std::iter::repeat_n(1, ids.len() + 1));
            for _ in ids.len() + 1..t {
                targets.push(eos);
                mask.push(0);
            }
            lengths.push(ids.len() as i64 + 1);
        }
        let b = instructions.len() as i64;
        Ok(TextBatch {
            targets: Tensor::from_slice(&targets)
                .view([b, t as i64])
                .to_device(device),
            mask: Tensor::from_slice(&mask)
                .view([b, t as i64])
                .to_device(device),
            lengths,
        })
    }
}

/// Positions counted from each row's first real token: `cumsum(mask) - 1`, clamped at 0.
pub fn positions_from_mask(mask: &Tensor) -> Tensor {
    (mask.cumsum(1, Kind::Int64) - 1).clamp_min(0)
}
