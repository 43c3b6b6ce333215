//! Every random draw and schedule of training as a pure function of the run seed and counters,
//! which is what makes a resumed run equal an uninterrupted one.

use crate::config::AdversarialConfig;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use aigen_infer::seed::mix;

/// Reseeds libtorch's generator (dropout) for `step` of the stage tagged `stage`.
pub(super) fn seed_dropout(seed: u64, stage: u64, step: u64) {
    tch::manual_seed(mix(seed, &[stage, step, 0xD0]) as i64);
}

/// The Gumbel-noise stream of `step` of the stage tagged `stage`.
pub(super) fn noise_stream(seed: u64, stage: u64, step: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(mix(seed, &[stage, step, 0x6B]))
}

/// Gumbel temperature at `step`: linear from start to end over the stage.
pub(super) fn gumbel_temperature(cfg: &AdversarialConfig, step: u64) -> f64 {
    let progress = step as f64 / cfg.steps.max(1) as f64;
    cfg.gumbel_temperature_start
        + (cfg.gumbel_temperature_end - cfg.gumbel_temperature_start) * progress
}

/// The generator's learning rate for its update number `updates` (0-based): linear warm-up
/// over `lr_generator_warmup_steps`, then constant.
pub(super) fn generator_lr(cfg: &AdversarialConfig, updates: i64) -> f64 {
    let w = cfg.lr_generator_warmup_steps;
    if w == 0 {
        return cfg.lr_generator;
    }
    cfg.lr_generator * ((updates as f64 + 1.0) / w as f64).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::TrainConfig;

    #[test]
    fn schedules() {
        let mut a = TrainConfig::preset("demo").unwrap().adversarial;
        a.steps = 10;
        a.gumbel_temperature_start = 1.0;
        a.gumbel_temperature_end = 0.5;
        assert_eq!(gumbel_temperature(&a, 0), 1.0);
        assert_eq!(gumbel_temperature(&a, 5), 0.75);
        a.lr_generator = 1e-4;
        assert_eq!(generator_lr(&a, 0), 1e-4);
        a.lr_generator_warmup_steps = 4;
        assert_eq!(generator_lr(&a, 0), 0.25e-4);
        assert_eq!(generator_lr(&a, 3), 1e-4);
        assert_eq!(generator_lr(&a, 30), 1e-4);
        assert_ne!(mix(1, &[2]), mix(1, &[3]));
    }
}
