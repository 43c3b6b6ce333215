//! The generator's differentiable rollout: token by token, the next-token logits (sharpened by
//! the rollout temperature) go through the Gumbel-softmax relaxation and the result is fed back
//! as the next input; with `straight_through` the forward value is the one-hot token, so the
//! generator and the discriminator read exact embedding rows, as they do for real text.
//! Statistics of the relaxed samples are gathered on the way for the step's diagnostics.

use crate::error::{Result, TrainError};
use aigen_model::batch::PrefixTensors;
use aigen_model::generator::Generator;
use aigen_model::gumbel::{uniform_noise, GumbelSoftmax};
use rand_chacha::ChaCha8Rng;
use tch::{Kind, Tensor};

pub(super) struct RolloutOptions {
    pub gumbel: GumbelSoftmax,
    pub temperature: f64,
    pub max_tokens: i64,
    pub eos: i64,
    /// Dropout in the generator during the rollout.
    pub train: bool,
}

pub(super) struct Rollout {
    /// `(B, T, V)`: what is fed to the discriminator (one-hot forward values when
    /// straight-through, relaxed mixtures otherwise).
    pub tokens: Tensor,
    /// `(B, T)` int64: 1 up to and including each row's first EOS.
    pub mask: Tensor,
    /// `(B, T)` int64 hard tokens (argmax of the relaxed samples).
    pub hard: Tensor,
    /// Tokens per row, EOS included.
    pub lengths: Vec<usize>,
    /// Rows that reached `max_tokens` without EOS.
    pub capped: Vec<bool>,
    /// Means over generated positions: the relaxed sample's largest probability, its EOS
    /// probability before the row's last position, the generator's entropy.
    pub max_prob: f64,
    pub eos_mass: f64,
    pub entropy: f64,
}

pub(super) fn rollout(
    generator: &Generator,
    prefix: &PrefixTensors,
    options: &RolloutOptions,
    rng: &mut ChaCha8Rng,
) -> Result<Rollout> {
    let b = prefix.batch();
    let device = generator.device();
    let mut samples: Vec<Tensor> = Vec::new();
    let mut hard_steps: Vec<Tensor> = Vec::new();
    let rows = b as usize;
    let mut finished = vec![false; rows];
    let mut mask_rows: Vec<Vec<i64>> = vec![Vec::new(); rows];
    let (mut max_prob, mut eos_mass, mut entropy) = (0.0, 0.0, 0.0);
    let (mut positions, mut before_end) = (0usize, 0usize);
    let (mut state, mut logits) = generator.rollout_start(prefix, options.train)?;
    for t in 0..options.max_tokens {
        if t > 0 {
            let previous = samples.last().expect("a sample per earlier step");
            logits = generator.rollout_next(&mut state, previous, options.train)?;
        }
        let last = &logits / options.temperature;
        let u = uniform_noise(&last.size(), rng, &last);
        let relaxed = options.gumbel.relaxed_with_noise(&last, &u);
        let y = options.gumbel.forward_relaxed(&relaxed);
        let hard = relaxed.argmax(-1, false);
        let (tokens, stats) = {
            let _guard = tch::no_grad_guard();
            let logp = last.log_softmax(-1, Kind::Float);
            let h = -(logp.exp() * &logp).sum_dim_intlist(-1, false, Kind::Float);
            let column = |x: Tensor, what: &str| -> Result<Vec<f64>> {
                Vec::try_from(&x.to_kind(Kind::Double)).map_err(TrainError::torch(what))
            };
            let mp = column(relaxed.amax(-1, false), "rollout max probability")?;
            let eos_p = column(relaxed.select(-1, options.eos), "rollout EOS mass")?;
            let ent = column(h, "rollout entropy")?;
            let stats: Vec<[f64; 3]> = (0..rows).map(|r| [mp[r], eos_p[r], ent[r]]).collect();
            let tokens: Vec<i64> =
                Vec::try_from(&hard).map_err(TrainError::torch("rollout tokens"))?;
            (tokens, stats)
        };
        for (row, &tok) in tokens.iter().enumerate() {
            let live = !finished[row];
            mask_rows[row].push(live as i64);
            if live {
                let [mp, eos_p, ent] = stats[row];
                max_prob += mp;
                entropy += ent;
                positions += 1;
                if tok != options.eos {
                    eos_mass += eos_p;
                    before_end += 1;
                }
            }
            if tok == options.eos {
                finished[row] = true;
            }
        }
        samples.push(y);
        hard_steps.push(hard);
        if finished.iter().all(|&f| f) {
            break;
        }
    }
    let steps = samples.len();
    let lengths: Vec<usize> = mask_rows
        .iter()
        .map(|m| m.iter().filter(|&&x| x == 1).count())
        .collect();
    let flat: Vec<i64> = mask_rows.concat();
    Ok(Rollout {
        tokens: Tensor::stack(&samples, 1),
        mask: Tensor::from_slice(&flat)
            .view([b, steps as i64])
            .to_device(device),
        hard: Tensor::stack(&hard_steps, 1).to_kind(Kind::Int64),
        capped: finished.iter().map(|f| !f).collect(),
        lengths,
        max_prob: max_prob / positions.max(1) as f64,
        eos_mass: eos_mass / before_end.max(1) as f64,
        entropy: entropy / positions.max(1) as f64,
    })
}
