//! Adam with its moments in plain tensors (so checkpoints hold them exactly), global-norm
//! gradient clipping, and learning-rate schedules that are pure functions of the step.
//!
//! The update follows PyTorch's `Adam` (no AMSGrad, L2 `weight_decay` added to the gradient):
//! `m = b1 m + (1-b1) g`, `v = b2 v + (1-b2) g^2`,
//! `p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)`.

use crate::config::Decay;
use crate::error::{Result, TrainError};
use std::collections::BTreeMap;
use std::path::Path;
use tch::nn::VarStore;
use tch::{Kind, Tensor};

pub struct Adam {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
    /// Updates done so far.
    pub step: i64,
    /// Parameters by name (sorted), with their first and second moments.
    params: Vec<(String, Tensor, Tensor, Tensor)>,
    /// One buffer as large as the largest parameter, reused by every update: the update's
    /// intermediates are written into it instead of fresh tensors (which cost an allocation
    /// and a page-zeroing pass each, several per parameter and step).
    scratch: Option<Tensor>,
}

impl Adam {
    pub fn new(vs: &VarStore, beta1: f64, beta2: f64, eps: f64, weight_decay: f64) -> Adam {
        let vars: BTreeMap<String, Tensor> = vs.variables().into_iter().collect();
        let params = vars
            .into_iter()
            .filter(|(_, p)| p.requires_grad())
            .map(|(name, p)| {
                let m = p.zeros_like();
                let v = p.zeros_like();
                (name, p, m, v)
            })
            .collect();
        Adam {
            beta1,
            beta2,
            eps,
            weight_decay,
            step: 0,
            params,
            scratch: None,
        }
    }

    pub fn zero_grad(&mut self) {
        for (_, p, _, _) in &mut self.params {
            let mut g = p.grad();
            if g.defined() {
                let _ = g.zero_();
            }
        }
    }

    /// Clips the global gradient norm to `max_norm` (0 = off) and returns the norm before
    /// clipping.
    pub fn clip_grad_norm(&mut self, max_norm: f64) -> f64 {
        let _guard = tch::no_grad_guard();
        let grads: Vec<Tensor> = self
            .params
            .iter()
            .map(|(_, p, _, _)| p.grad())
            .filter(Tensor::defined)
            .collect();
        if grads.is_empty() {
            return 0.0;
        }
        let total = Tensor::stack(&grads.iter().map(|g| g.norm()).collect::<Vec<_>>(), 0)
            .norm()
            .double_value(&[]);
        if max_norm > 0.0 && total > max_norm {
            let coef = max_norm / (total + 1e-6);
            for mut g in grads {
                let _ = g.g_mul_scalar_(coef);
            }
        }
        total
    }

    /// Copies of the current gradients (undefined ones as zeros), to tell the contributions of
    /// two losses apart: see [`Self::grad_norm_since`].
    pub fn grad_snapshot(&self) -> Vec<Tensor> {
        let _guard = tch::no_grad_guard();
        self.params
            .iter()
            .map(|(_, p, _, _)| {
                let g = p.grad();
                if g.defined() {
                    g.copy()
                } else {
                    p.zeros_like()
                }
            })
            .collect()
    }

    /// Global norm of `grad - snapshot`: the gradient accumulated since the snapshot.
    pub fn grad_norm_since(&self, snapshot: &[Tensor]) -> f64 {
        let _guard = tch::no_grad_guard();
        let norms: Vec<Tensor> = self
            .params
            .iter()
            .zip(snapshot)
            .map(|((_, p, _, _), s)| {
                let g = p.grad();
                if g.defined() {
                    (g - s).norm()
                } else {
                    s.norm()
                }
            })
            .collect();
        if norms.is_empty() {
            return 0.0;
        }
        Tensor::stack(&norms, 0).norm().double_value(&[])
    }

    /// One update with learning rate `lr`; parameters without a gradient are left alone.
    pub fn step(&mut self, lr: f64) {
        let _guard = tch::no_grad_guard();
        self.step += 1;
        let t = self.step as f64;
        let bias1 = 1.0 - self.beta1.powf(t);
        let bias2_sqrt = (1.0 - self.beta2.powf(t)).sqrt();
        let step_size = lr / bias1;
        if self.scratch.is_none() {
            let largest = self.params.iter().max_by_key(|(_, p, _, _)| p.numel());
            self.scratch = largest
                .map(|(_, p, _, _)| Tensor::empty([p.numel() as i64], (p.kind(), p.device())));
        }
        let Some(scratch) = &self.scratch else { return };
        // The same operations in the same order as `m / (v.sqrt() / b + eps) * s` on fresh
        // tensors, so every bit of the update is unchanged; only the memory is reused.
        for (_, p, m, v) in &mut self.params {
            let mut g = p.grad();
            if !g.defined() {
                continue;
            }
            if self.weight_decay != 0.0 {
                g = &g + &*p * self.weight_decay;
            }
            let mut s = scratch.narrow(0, 0, p.numel() as i64).view_as(p);
            let _ = m.lerp_(&g, 1.0 - self.beta1);
            let _ = v.g_mul_scalar_(self.beta2);
            s.copy_(&g);
            let _ = s.g_mul_scalar_(1.0 - self.beta2);
            let _ = v.addcmul_(&g, &s);
            let _ = v.sqrt_out(&s);
            let _ = s.g_div_scalar_(bias2_sqrt);
            let _ = s.g_add_scalar_(self.eps);
            let _ = m.div_out(&s, &s);
            let _ = s.g_mul_scalar_(step_size);
            let _ = p.g_sub_(&s);
        }
    }

    /// Moments as named tensors (`m.<param>`, `v.<param>`); the step count is kept by the caller.
    pub fn state(&self) -> Vec<(String, Tensor)> {
        let mut out = Vec::with_capacity(2 * self.params.len());
        for (name, _, m, v) in &self.params {
            out.push((format!("m.{name}"), m.shallow_clone()));
            out.push((format!("v.{name}"), v.shallow_clone()));
        }
        out
    }

    /// Restores [`Self::state`]; a missing or mis-shaped moment is an error naming it.
    pub fn load_state(
        &mut self,
        path: &Path,
        step: i64,
        state: &BTreeMap<String, Tensor>,
    ) -> Result<()> {
        let err = |message: String| TrainError::Checkpoint {
            path: path.to_owned(),
            message,
        };
        self.step = step;
        let expected = 2 * self.params.len();
        if state.len() != expected {
            return Err(err(format!(
                "optimizer state has {} tensors, this model needs {expected}",
                state.len()
            )));
        }
        let _guard = tch::no_grad_guard();
        for (name, p, m, v) in &mut self.params {
            for (prefix, dst) in [("m", &mut *m), ("v", &mut *v)] {
                let key = format!("{prefix}.{name}");
                let src = state
                    .get(&key)
                    .ok_or_else(|| err(format!("optimizer state lacks `{key}`")))?;
                if src.size() != p.size() {
                    return Err(err(format!(
                        "`{key}` has shape {:?}, parameter has {:?}",
                        src.size(),
                        p.size()
                    )));
                }
                dst.copy_(&src.to_kind(Kind::Float).to_device(p.device()));
            }
        }
        Ok(())
    }
}

/// Learning rate at `step` (0-based): linear warm-up over `warmup` steps, then `decay` from
/// `lr` to `lr * min_ratio` at `total` steps.
pub fn learning_rate(
    step: u64,
    lr: f64,
    warmup: u64,
    total: u64,
    decay: Decay,
    min_ratio: f64,
) -> f64 {
    if step < warmup {
        return lr * (step + 1) as f64 / warmup as f64;
    }
    let span = total.saturating_sub(warmup).max(1) as f64;
    let progress = ((step - warmup) as f64 / span).min(1.0);
    let factor = match decay {
        Decay::Constant => 1.0,
        Decay::Linear => 1.0 - (1.0 - min_ratio) * progress,
        Decay::Cosine => {
            min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
        }
    };
    lr * factor
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_shapes() {
        assert!((learning_rate(0, 1.0, 10, 100, Decay::Linear, 0.1) - 0.1).abs() < 1e-12);
        assert!((learning_rate(9, 1.0, 10, 100, Decay::Linear, 0.1) - 1.0).abs() < 1e-12);
        assert!((learning_rate(100, 1.0, 10, 100, Decay::Linear, 0.1) - 0.1).abs() < 1e-12);
        assert!((learning_rate(55, 1.0, 10, 100, Decay::Cosine, 0.0) - 0.5).abs() < 1e-12);
        assert_eq!(learning_rate(50, 1.0, 0, 100, Decay::Constant, 0.0), 1.0);
    }

    #[test]
    fn adam_matches_the_closed_form_first_step() {
        // After one step from zero moments, Adam moves each weight by -lr * sign(g) (up to eps).
        let vs = VarStore::new(tch::Device::Cpu);
        let w = vs
            .root()
            .var_copy("w", &Tensor::from_slice(&[1.0f32, -2.0, 3.0]));
        let loss = (&w * Tensor::from_slice(&[2.0f32, -1.0, 0.5])).sum(Kind::Float);
        let mut adam = Adam::new(&vs, 0.9, 0.999, 1e-8, 0.0);
        loss.backward();
        adam.step(0.1);
        let got: Vec<f32> = Vec::try_from(&w.detach()).unwrap();
        for (g, e) in got.iter().zip([0.9f32, -1.9, 2.9]) {
            assert!((g - e).abs() < 1e-5, "{got:?}");
        }
        assert_eq!(adam.state().len(), 2);
    }
}
