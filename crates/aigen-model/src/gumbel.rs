//! Gumbel-softmax relaxation (Jang et al. 2017; Maddison et al. 2017), the bridge that lets the
//! discriminator's loss reach the generator (paper §3.1):
//! `y = softmax((logits + g) / tau)`, `g = -log(-log u)`, `u ~ U(0, 1)`. With `straight_through`,
//! the forward value is the one-hot `argmax y` and the gradient is that of `y`.
//! The noise comes from an explicit seeded RNG, never libtorch's global generator.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GumbelSoftmax {
    /// Temperature tau > 0; lower is closer to one-hot.
    pub temperature: f64,
    /// Forward one-hot, backward soft (straight-through estimator).
    pub straight_through: bool,
}

/// Uniform noise in (0, 1) of `shape`, drawn on the CPU from `rng` and moved next to `like`.
pub fn uniform_noise(shape: &[i64], rng: &mut ChaCha8Rng, like: &Tensor) -> Tensor {
    let n: i64 = shape.iter().product();
    let values: Vec<f32> = (0..n).map(|_| rng.gen_range(f32::EPSILON..1.0)).collect();
    Tensor::from_slice(&values)
        .view(shape)
        .to_device(like.device())
        .to_kind(like.kind())
}

impl GumbelSoftmax {
    /// Relaxed samples with given uniform noise `u` (same shape as `logits`).
    ///
    /// # Shapes
    /// `logits, uniform: (B, T, V)` -> `(B, T, V)`, rows summing to 1.
    pub fn forward_with_noise(&self, logits: &Tensor, uniform: &Tensor) -> Tensor {
        self.forward_relaxed(&self.relaxed_with_noise(logits, uniform))
    }

    /// The relaxed sample `softmax((logits + g) / tau)`, before any straight-through step.
    pub fn relaxed_with_noise(&self, logits: &Tensor, uniform: &Tensor) -> Tensor {
        let g = -(-uniform.clamp(1e-20, 1.0).log()).log();
        ((logits + g) / self.temperature).softmax(-1, logits.kind())
    }

    /// What is fed forward for a relaxed sample `y`: `y` itself, or with `straight_through`
    /// the one-hot `argmax y` carrying `y`'s gradient.
    pub fn forward_relaxed(&self, y: &Tensor) -> Tensor {
        if self.straight_through {
            let index = y.argmax(-1, true);
            let hard = y.zeros_like().scatter_value(-1, &index, 1.0);
            hard - y.detach() + y
        } else {
            y.shallow_clone()
        }
    }

    /// Relaxed samples with noise drawn from `rng`.
    pub fn sample(&self, logits: &Tensor, rng: &mut ChaCha8Rng) -> Tensor {
        let u = uniform_noise(&logits.size(), rng, logits);
        self.forward_with_noise(logits, &u)
    }
}

/// The hard tokens of relaxed samples: `(B, T, V) -> (B, T)` int64.
pub fn hard_tokens(samples: &Tensor) -> Tensor {
    samples.argmax(-1, false).to_kind(Kind::Int64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn straight_through_is_one_hot_forward_and_soft_backward() {
        let logits = Tensor::from_slice(&[1.0f32, 2.0, 0.5, -1.0])
            .view([1, 1, 4])
            .set_requires_grad(true);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let st = GumbelSoftmax {
            temperature: 0.7,
            straight_through: true,
        };
        let y = st.sample(&logits, &mut rng);
        let ones = y.eq(1.0).sum(Kind::Int64).int64_value(&[]);
        assert_eq!(ones, 1);
        let w = Tensor::from_slice(&[0.3f32, -0.2, 0.9, 0.1]).view([1, 1, 4]);
        (&y * &w).sum(Kind::Float).backward();
        let g = logits.grad();
        assert!(
            g.abs().sum(Kind::Float).double_value(&[]) > 0.0,
            "no gradient reached the logits"
        );
        // Same seed, same sample: reproducible.
        let mut rng2 = ChaCha8Rng::seed_from_u64(3);
        let y2 = st.sample(&logits.detach(), &mut rng2);
        assert_eq!(y.detach().argmax(-1, false), y2.argmax(-1, false));
    }

    #[test]
    fn soft_samples_are_distributions() {
        let logits = Tensor::randn([2, 3, 11], (Kind::Float, tch::Device::Cpu));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let y = GumbelSoftmax {
            temperature: 1.0,
            straight_through: false,
        }
        .sample(&logits, &mut rng);
        let sums = y.sum_dim_intlist(-1, false, Kind::Float);
        assert!((sums - 1.0).abs().max().double_value(&[]) < 1e-6);
        assert!(y.min().double_value(&[]) >= 0.0);
    }
}
