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

#[cfg(test)]
mod tests {
    use super::*;
    use aigen_model::batch::{PrefixBatch, StepGeometry, TrajectoryInput};
    use aigen_model::config::Gpt2Config;
    use aigen_model::generator::GeneratorConfig;
    use aigen_model::prefix::PrefixConfig;
    use rand::SeedableRng;

    const V: i64 = 12;
    const EOS: i64 = V - 1;

    fn run(straight_through: bool, seed: u64) -> Rollout {
        let config = GeneratorConfig {
            gpt2: Gpt2Config::sized(V, 64, 16, 1, 2),
            prefix: PrefixConfig {
                visual_width: 1,
                use_visual: false,
                use_objects: true,
                use_geometry: true,
            },
            bos_token_id: EOS,
            eos_token_id: EOS,
            copy: false,
            copy_unit: Default::default(),
        };
        let generator = {
            let _rng = aigen_model::torch_rng_lock();
            tch::manual_seed(5);
            Generator::new(&config, tch::Device::Cpu).unwrap()
        };
        // Trajectories of different lengths, so the prefixes are left-padded.
        let inputs: Vec<TrajectoryInput> = (0..8)
            .map(|i| TrajectoryInput {
                visual: Vec::new(),
                geometry: (0..1 + i % 3)
                    .map(|s| StepGeometry {
                        turn_rad: s as f32 * 0.3,
                        elevation_change_rad: 0.0,
                        distance_m: 2.0,
                        level: 0.0,
                    })
                    .collect(),
                object_tokens: vec![1 + (i as i64) % 5],
            })
            .collect();
        let prefix = PrefixBatch::new(&inputs, &config.prefix, V)
            .unwrap()
            .to_device(tch::Device::Cpu);
        let options = RolloutOptions {
            gumbel: GumbelSoftmax {
                temperature: 1.0,
                straight_through,
            },
            temperature: 1.0,
            max_tokens: 6,
            eos: EOS,
            train: false,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let _guard = tch::no_grad_guard();
        rollout(&generator, &prefix, &options, &mut rng).unwrap()
    }

    /// Masks, lengths and caps agree with the hard tokens: a row ends at its first EOS (kept),
    /// or is capped with no EOS at all; the same noise gives the same rollout.
    #[test]
    fn rollout_rows_end_at_their_first_eos_or_the_cap() {
        for straight_through in [false, true] {
            let r = run(straight_through, 3);
            let (b, t) = (r.mask.size()[0], r.mask.size()[1]);
            assert_eq!(r.tokens.size(), [b, t, V]);
            assert!(t <= 6);
            let hard: Vec<Vec<i64>> = (0..b)
                .map(|i| Vec::try_from(&r.hard.get(i)).unwrap())
                .collect();
            let mask: Vec<Vec<i64>> = (0..b)
                .map(|i| Vec::try_from(&r.mask.get(i)).unwrap())
                .collect();
            let (mut capped, mut ended) = (0, 0);
            for row in 0..b as usize {
                let len = r.lengths[row];
                assert_eq!(mask[row].iter().sum::<i64>() as usize, len);
                assert!(mask[row][..len].iter().all(|&m| m == 1));
                let first_eos = hard[row].iter().position(|&x| x == EOS);
                if r.capped[row] {
                    capped += 1;
                    assert_eq!((len, first_eos), (6, None), "row {row}: {:?}", hard[row]);
                } else {
                    ended += 1;
                    assert_eq!(first_eos, Some(len - 1), "row {row}: {:?}", hard[row]);
                }
            }
            assert!(capped > 0 && ended > 0, "{capped} capped, {ended} ended");
            assert!((0.0..=1.0).contains(&r.eos_mass) && r.max_prob > 0.0 && r.entropy > 0.0);
            if straight_through {
                let top = r.tokens.amax(-1, false);
                assert!((top - 1.0).abs().max().double_value(&[]) < 1e-6);
            }
            let again = run(straight_through, 3);
            assert_eq!(r.hard, again.hard);
            assert_eq!(r.tokens, again.tokens);
        }
    }
}
