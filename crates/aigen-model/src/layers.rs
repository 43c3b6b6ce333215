//! Leaf layers shared by GPT-2 and BERT, with HF parameter names (`weight`, `bias`) and HF's
//! initialisation (normal(0, initializer_range) weights, zero biases, unit LayerNorm).

use tch::nn::{Init, Path};
use tch::{Kind, Tensor};

/// `y = x W^T + b` with `W: (out, in)` as in `torch.nn.Linear`.
#[derive(Debug)]
pub struct Linear {
    pub weight: Tensor,
    pub bias: Tensor,
}

impl Linear {
    pub fn new(p: Path, input: i64, output: i64, std: f64) -> Self {
        Linear {
            weight: p.var(
                "weight",
                &[output, input],
                Init::Randn {
                    mean: 0.0,
                    stdev: std,
                },
            ),
            bias: p.var("bias", &[output], Init::Const(0.0)),
        }
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        x.linear(&self.weight, Some(&self.bias))
    }
}

/// GPT-2's `Conv1D`: `y = x W + b` with `W: (in, out)` (transposed relative to `Linear`), which is
/// exactly how HF GPT-2 checkpoints store `c_attn`, `c_proj` and `c_fc`.
#[derive(Debug)]
pub struct Conv1D {
    pub weight: Tensor,
    pub bias: Tensor,
}

impl Conv1D {
    pub fn new(p: Path, input: i64, output: i64, std: f64) -> Self {
        Conv1D {
            weight: p.var(
                "weight",
                &[input, output],
                Init::Randn {
                    mean: 0.0,
                    stdev: std,
                },
            ),
            bias: p.var("bias", &[output], Init::Const(0.0)),
        }
    }

    /// `addmm` on the flattened input, as HF does, so results agree to the last bits.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        let mut shape = x.size();
        let input = shape.pop().unwrap_or(1);
        let out = self.weight.size()[1];
        let y = self.bias.addmm(&x.reshape([-1, input]), &self.weight);
        shape.push(out);
        y.reshape(shape)
    }
}

#[derive(Debug)]
pub struct LayerNorm {
    pub weight: Tensor,
    pub bias: Tensor,
    pub eps: f64,
}

impl LayerNorm {
    pub fn new(p: Path, size: i64, eps: f64) -> Self {
        LayerNorm {
            weight: p.var("weight", &[size], Init::Const(1.0)),
            bias: p.var("bias", &[size], Init::Const(0.0)),
            eps,
        }
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        let h = *x.size().last().unwrap_or(&1);
        x.layer_norm([h], Some(&self.weight), Some(&self.bias), self.eps, true)
    }
}

/// An embedding table `(rows, dim)` named `weight`.
pub fn embedding(p: Path, rows: i64, dim: i64, std: f64) -> Tensor {
    p.var(
        "weight",
        &[rows, dim],
        Init::Randn {
            mean: 0.0,
            stdev: std,
        },
    )
}

/// Splits `(B, T, H)` into heads `(B, nh, T, hd)`.
pub fn split_heads(x: &Tensor, heads: i64) -> Tensor {
    let (b, t, h) = x.size3().unwrap_or((1, 1, 1));
    x.view([b, t, heads, h / heads]).transpose(1, 2)
}

/// Merges heads `(B, nh, T, hd)` back into `(B, T, H)`.
pub fn merge_heads(x: &Tensor) -> Tensor {
    let (b, nh, t, hd) = x.size4().unwrap_or((1, 1, 1, 1));
    x.transpose(1, 2).contiguous().view([b, t, nh * hd])
}

/// Which keys each query may attend to, built once per forward and shared by all layers.
#[derive(Debug)]
pub enum AttnMask {
    /// Every query sees every key (BERT without padding; one-token decode without padding).
    Full,
    /// Plain causal mask, `T_q == T_k` and no padding: lets SDPA use its fused causal path.
    Causal,
    /// Explicit boolean mask `(B, 1, T_q, T_k)`, `true` = may attend.
    Explicit(Tensor),
}

impl AttnMask {
    /// Causal attention for queries at absolute positions `past .. past + t_q` over keys
    /// `0 .. past + t_q`, where `key_valid: (B, T_k)` marks real (non-padding) keys. Each query
    /// also sees itself, so padding queries never get an all-masked (NaN) row.
    pub fn causal(key_valid: Option<&Tensor>, past: i64, t_q: i64) -> AttnMask {
        match key_valid {
            None if past == 0 => AttnMask::Causal,
            None if t_q == 1 => AttnMask::Full,
            _ => {
                let t_k = past + t_q;
                let device = key_valid.map(|k| k.device()).unwrap_or(tch::Device::Cpu);
                let q = Tensor::arange_start(past, t_k, (Kind::Int64, device)).view([t_q, 1]);
                let k = Tensor::arange(t_k, (Kind::Int64, device)).view([1, t_k]);
                let causal = k.le_tensor(&q); // (T_q, T_k)
                let mask = match key_valid {
                    Some(valid) => {
                        let valid = valid.to_kind(Kind::Bool).unsqueeze(1); // (B, 1, T_k)
                        let own = k.eq_tensor(&q).unsqueeze(0); // (1, T_q, T_k)
                        causal.unsqueeze(0).logical_and(&valid.logical_or(&own))
                    }
                    None => causal.unsqueeze(0),
                };
                AttnMask::Explicit(mask.unsqueeze(1))
            }
        }
    }

    /// Bidirectional attention over real keys, `key_valid: (B, T)`.
    pub fn padding(key_valid: Option<&Tensor>) -> AttnMask {
        match key_valid {
            None => AttnMask::Full,
            Some(valid) => AttnMask::Explicit(valid.to_kind(Kind::Bool).unsqueeze(1).unsqueeze(1)),
        }
    }

    /// Fused scaled dot-product attention over `(B, nh, T, hd)` tensors.
    pub fn attend(&self, q: &Tensor, k: &Tensor, v: &Tensor, dropout: f64) -> Tensor {
        match self {
            AttnMask::Full => Tensor::scaled_dot_product_attention::<Tensor>(
                q, k, v, None, dropout, false, None, false,
            ),
            AttnMask::Causal => Tensor::scaled_dot_product_attention::<Tensor>(
                q, k, v, None, dropout, true, None, false,
            ),
            AttnMask::Explicit(m) => {
                Tensor::scaled_dot_product_attention(q, k, v, Some(m), dropout, false, None, false)
            }
        }
    }
}
