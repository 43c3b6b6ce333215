//! The training losses, as functions of logits so each can be tested on its own.
//!
//! Discriminator logits `z` give `D = sigmoid(z)`; `-log D = softplus(-z)` and
//! `-log(1 - D) = softplus(z)`, which is how the paper's `L_D` and `L_G` are computed stably.

use crate::config::AdversarialLoss;
use tch::{Kind, Reduction, Tensor};

/// A teacher-forced update once the loss is known (and checked finite): backward, the global
/// gradient norm clipped at `grad_clip`, an Adam step at `lr`; returns the norm before
/// clipping. The MLE stage and `aigen bench train` (which times it) share it.
pub fn mle_update(opt: &mut crate::optim::Adam, loss: &Tensor, grad_clip: f64, lr: f64) -> f64 {
    loss.backward();
    let grad_norm = opt.clip_grad_norm(grad_clip);
    opt.step(lr);
    grad_norm
}

/// Masked mean cross-entropy of `logits (B, T, V)` against `targets (B, T)` where `mask` is 1,
/// with `label_smoothing` of the targets (0 = none; libtorch's definition).
pub fn masked_cross_entropy(
    logits: &Tensor,
    targets: &Tensor,
    mask: &Tensor,
    label_smoothing: f64,
) -> Tensor {
    let v = logits.size()[2];
    let nll = logits.view([-1, v]).cross_entropy_loss::<Tensor>(
        &targets.view([-1]),
        None,
        Reduction::None,
        -100,
        label_smoothing,
    );
    let m = mask.view([-1]).to_kind(Kind::Float);
    (nll * &m).sum(Kind::Float) / m.sum(Kind::Float).clamp_min(1.0)
}

/// Token-level unlikelihood (Welleck et al., ICLR 2020) of `scores (B, T, V)` (logits or
/// log-probabilities: they are normalised here) for `targets (B, T)`: at each real position
/// `t`, `-sum_c log(1 - p(c))` over the distinct real targets before `t` other than target
/// `t`, averaged over the real positions where `mask` is 1.
pub fn masked_unlikelihood(scores: &Tensor, targets: &Tensor, mask: &Tensor) -> Tensor {
    let v = scores.size()[2];
    let m: Tensor = mask.to_kind(Kind::Float);
    let onehot: Tensor = targets.one_hot(v).to_kind(Kind::Float) * m.unsqueeze(-1);
    // Tokens seen strictly before each position: the inclusive running count less its own.
    let before: Tensor = onehot.cumsum(1, Kind::Float) - &onehot;
    let others: Tensor = onehot.neg().g_add_scalar(1.0);
    let candidates: Tensor = before.gt(0.0).to_kind(Kind::Float) * others;
    let p: Tensor = scores.softmax(-1, Kind::Float);
    let log_not: Tensor = p.neg().g_add_scalar(1.0).clamp_min(1e-5).log();
    let per_position: Tensor = (candidates * log_not)
        .sum_dim_intlist(-1, false, Kind::Float)
        .neg();
    (per_position * &m).sum(Kind::Float) / m.sum(Kind::Float).clamp_min(1.0)
}

/// Mean entropy (nats) of `softmax(logits (B, T, V))` over the positions where `mask` is 1.
pub fn masked_entropy(logits: &Tensor, mask: &Tensor) -> f64 {
    let _guard = tch::no_grad_guard();
    let logp = logits.log_softmax(-1, Kind::Float);
    let h = -(logp.exp() * &logp).sum_dim_intlist(-1, false, Kind::Float);
    let m = mask.to_kind(Kind::Float);
    ((h * &m).sum(Kind::Float) / m.sum(Kind::Float).clamp_min(1.0)).double_value(&[])
}

/// Binary cross-entropy of logits `z` against target `y` (1 = real): `y softplus(-z) +
/// (1 - y) softplus(z)`, per item.
pub fn bce(z: &Tensor, y: f64) -> Tensor {
    (-z).softplus() * y + z.softplus() * (1.0 - y)
}

/// `sum(w x) / max(sum(w), 1e-8)`: a mean over the items whose weight is 1.
pub fn weighted_mean(x: &Tensor, w: &Tensor) -> Tensor {
    (x * w).sum(Kind::Float) / w.sum(Kind::Float).clamp_min(1e-8)
}

/// The discriminator's loss. `z_real (B)` with weights `w_real`, `z_fake (B k)` (k samples per
/// item, item-major) with `w_fake`; `real_label` below 1 smooths the real targets.
/// Relativistic (RSGAN): each fake against its own item's real, `-log sigmoid(z_r - z_f)`.
pub fn discriminator_loss(
    loss: AdversarialLoss,
    z_real: &Tensor,
    w_real: &Tensor,
    z_fake: &Tensor,
    w_fake: &Tensor,
    real_label: f64,
) -> Tensor {
    match loss {
        AdversarialLoss::Standard => {
            weighted_mean(&bce(z_real, real_label), w_real)
                + weighted_mean(&z_fake.softplus(), w_fake)
        }
        AdversarialLoss::Relativistic => {
            let (zr, wr) = per_sample(z_real, w_real, z_fake);
            weighted_mean(&bce(&(zr - z_fake), real_label), &(wr * w_fake))
        }
    }
}

/// The generator's adversarial term: non-saturating `-log D(fake)`, or the relativistic
/// mirror `-log sigmoid(z_f - z_r)` with the reals' logits held fixed.
pub fn generator_adversarial_loss(
    loss: AdversarialLoss,
    z_fake: &Tensor,
    w_fake: &Tensor,
    z_real: &Tensor,
    w_real: &Tensor,
) -> Tensor {
    match loss {
        AdversarialLoss::Standard => weighted_mean(&(-z_fake).softplus(), w_fake),
        AdversarialLoss::Relativistic => {
            let (zr, wr) = per_sample(&z_real.detach(), w_real, z_fake);
            weighted_mean(&(-(z_fake - zr)).softplus(), &(wr * w_fake))
        }
    }
}

/// `|mean_i pooled_real_i - mean_j pooled_fake_j|^2` with the reals fixed (Salimans et al.
/// 2016's feature matching on D's pooled features).
pub fn feature_matching(pooled_real: &Tensor, pooled_fake: &Tensor) -> Tensor {
    let r = pooled_real.detach().mean_dim(0, false, Kind::Float);
    let f = pooled_fake.mean_dim(0, false, Kind::Float);
    (r - f).square().sum(Kind::Float)
}

/// The reals' logits and weights repeated to line up with `k` fakes per item.
fn per_sample(z_real: &Tensor, w_real: &Tensor, z_fake: &Tensor) -> (Tensor, Tensor) {
    let b = z_real.size()[0];
    let k = z_fake.size()[0] / b.max(1);
    (
        z_real.repeat_interleave_self_int(k, 0, None),
        w_real.repeat_interleave_self_int(k, 0, None),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the definition written out by hand: targets [a, b, a, pad] over V = 3 with
    /// uniform scores (p = 1/3 everywhere): position 0 has no earlier token, position 1 has `a`,
    /// position 2 has `b` (`a` is its own target), the padded position does not count.
    #[test]
    fn unlikelihood_penalises_earlier_tokens_only() {
        let scores = Tensor::zeros([1, 4, 3], (Kind::Float, tch::Device::Cpu));
        let targets = Tensor::from_slice(&[0i64, 1, 0, 0]).view([1, 4]);
        let mask = Tensor::from_slice(&[1i64, 1, 1, 0]).view([1, 4]);
        let ul = masked_unlikelihood(&scores, &targets, &mask).double_value(&[]);
        let one = -(1.0f64 - 1.0 / 3.0).ln();
        assert!((ul - 2.0 * one / 3.0).abs() < 1e-6, "{ul}");
        // A model sure of the repeat pays much more than one that avoids it.
        let sure = Tensor::zeros([1, 4, 3], (Kind::Float, tch::Device::Cpu));
        let _ = sure.narrow(1, 2, 1).narrow(2, 1, 1).fill_(10.0); // p(b) at position 2
        let worse = masked_unlikelihood(&sure, &targets, &mask).double_value(&[]);
        assert!(worse > ul + 1.0, "{worse} vs {ul}");
    }

    fn t(v: &[f32]) -> Tensor {
        Tensor::from_slice(v)
    }
    fn val(x: &Tensor) -> f64 {
        x.double_value(&[])
    }

    #[test]
    fn standard_loss_is_the_papers_with_smoothing_and_weights() {
        let (zr, zf) = (t(&[2.0, -1.0]), t(&[0.5, 3.0]));
        let ones = t(&[1.0, 1.0]);
        let sig = |x: f64| 1.0 / (1.0 + (-x).exp());
        let paper = -((sig(2.0).ln() + sig(-1.0).ln()) / 2.0)
            - ((1.0 - sig(0.5)).ln() + (1.0 - sig(3.0)).ln()) / 2.0;
        let l = discriminator_loss(AdversarialLoss::Standard, &zr, &ones, &zf, &ones, 1.0);
        assert!((val(&l) - paper).abs() < 1e-5, "{} vs {paper}", val(&l));
        // A zero weight removes the item from its mean.
        let w = t(&[1.0, 0.0]);
        let l = discriminator_loss(AdversarialLoss::Standard, &zr, &w, &zf, &w, 1.0);
        let expect = -sig(2.0).ln() - (1.0 - sig(0.5)).ln();
        assert!((val(&l) - expect).abs() < 1e-5);
        // Smoothing: a real at target 0.9 also pays for confidence.
        let smooth = val(&bce(&t(&[5.0]), 0.9).sum(Kind::Float));
        let hard = val(&bce(&t(&[5.0]), 1.0).sum(Kind::Float));
        assert!(smooth > hard);
        let g = generator_adversarial_loss(AdversarialLoss::Standard, &zf, &ones, &zr, &ones);
        assert!((val(&g) - -(sig(0.5).ln() + sig(3.0).ln()) / 2.0).abs() < 1e-5);
    }

    #[test]
    fn relativistic_pairs_each_fake_with_its_items_real() {
        // Two items, two fakes each.
        let zr = t(&[1.0, -2.0]);
        let zf = t(&[0.0, 1.0, -2.0, -3.0]);
        let ones2 = t(&[1.0, 1.0]);
        let ones4 = t(&[1.0; 4]);
        let sp = |x: f64| (1.0 + x.exp()).ln();
        let d = discriminator_loss(AdversarialLoss::Relativistic, &zr, &ones2, &zf, &ones4, 1.0);
        let expect = (sp(-1.0) + sp(0.0) + sp(0.0) + sp(-1.0)) / 4.0;
        assert!((val(&d) - expect).abs() < 1e-5, "{} {expect}", val(&d));
        let g = generator_adversarial_loss(AdversarialLoss::Relativistic, &zf, &ones4, &zr, &ones2);
        let expect = (sp(1.0) + sp(0.0) + sp(0.0) + sp(1.0)) / 4.0;
        assert!((val(&g) - expect).abs() < 1e-5);
    }

    #[test]
    fn feature_matching_and_entropy() {
        let r = Tensor::from_slice(&[1.0f32, 0.0, 3.0, 0.0]).view([2, 2]);
        let f = Tensor::from_slice(&[0.0f32, 0.0, 0.0, 2.0]).view([2, 2]);
        assert!((val(&feature_matching(&r, &f)) - (4.0 + 1.0)).abs() < 1e-6);
        let uniform = Tensor::zeros([1, 2, 4], (Kind::Float, tch::Device::Cpu));
        let mask = t(&[1.0, 0.0]).view([1, 2]);
        assert!((masked_entropy(&uniform, &mask) - 4f64.ln()).abs() < 1e-6);
    }
}
