//! Safetensors I/O with strict checks: every model parameter must be found with its exact
//! shape, and every checkpoint tensor must either load into a parameter or be a known unused
//! buffer. A key map turns checkpoint names into variable names, which is how HF layouts
//! (`transformer.` or no prefix for GPT-2, `bert.` or none for BERT) load into one module.

use crate::error::{ModelError, Result, TorchContext};
use safetensors::tensor::{Dtype, SafeTensors, View};
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use tch::nn::VarStore;
use tch::{Device, Kind, Tensor};

/// What a checkpoint key means for the model being loaded.
pub enum KeyUse {
    /// Load into the variable of this name.
    Var(String),
    /// A known tensor the model does not need (causal-mask buffers, tied heads, poolers).
    Unused,
}

/// What [`load`] did besides loading: the checkpoint tensors it skipped as known-unused.
#[derive(Debug, Default)]
pub struct LoadReport {
    pub unused: Vec<String>,
    pub loaded: usize,
}

fn dtype_kind(d: Dtype) -> Option<Kind> {
    Some(match d {
        Dtype::F32 => Kind::Float,
        Dtype::F16 => Kind::Half,
        Dtype::BF16 => Kind::BFloat16,
        Dtype::F64 => Kind::Double,
        Dtype::I64 => Kind::Int64,
        Dtype::I32 => Kind::Int,
        Dtype::U8 => Kind::Uint8,
        Dtype::BOOL => Kind::Bool,
        _ => return None,
    })
}

fn kind_dtype(k: Kind) -> Option<Dtype> {
    Some(match k {
        Kind::Float => Dtype::F32,
        Kind::Half => Dtype::F16,
        Kind::BFloat16 => Dtype::BF16,
        Kind::Double => Dtype::F64,
        Kind::Int64 => Dtype::I64,
        Kind::Int => Dtype::I32,
        Kind::Uint8 => Dtype::U8,
        Kind::Bool => Dtype::BOOL,
        _ => return None,
    })
}

/// Reads every tensor of a safetensors file onto `device`, keeping dtypes.
pub fn read_all(path: &Path, device: Device) -> Result<BTreeMap<String, Tensor>> {
    let bytes = std::fs::read(path).map_err(|e| ModelError::io(path, e))?;
    let st = SafeTensors::deserialize(&bytes).map_err(|e| ModelError::Safetensors {
        path: path.to_path_buf(),
        message: aigen_data::features::safetensors::explain_invalid(&bytes)
            .unwrap_or_else(|| e.to_string()),
    })?;
    let mut out = BTreeMap::new();
    for (name, view) in st.tensors() {
        let kind = dtype_kind(view.dtype()).ok_or_else(|| ModelError::UnsupportedDtype {
            path: path.to_path_buf(),
            tensor: name.clone(),
            dtype: format!("{:?}", view.dtype()),
        })?;
        let shape: Vec<i64> = view.shape().iter().map(|&d| d as i64).collect();
        let t = Tensor::f_from_data_size(view.data(), &shape, kind)
            .ctx(&format!("{}: tensor `{name}`", path.display()))?
            .to_device(device);
        out.insert(name, t);
    }
    Ok(out)
}

/// Loads `path` into `vs`. `key_use` maps each checkpoint key; variables for which
/// `may_stay` is true may be absent from the checkpoint (they keep their initial values).
pub fn load(
    vs: &VarStore,
    path: &Path,
    key_use: impl Fn(&str) -> KeyUse,
    may_stay: impl Fn(&str) -> bool,
) -> Result<LoadReport> {
    let tensors = read_all(path, Device::Cpu)?;
    let vars = vs.variables();
    let mut report = LoadReport::default();
    let mut filled = std::collections::HashSet::new();
    let _guard = tch::no_grad_guard();
    for (key, src) in &tensors {
        let name = match key_use(key) {
            KeyUse::Unused => {
                report.unused.push(key.clone());
                continue;
            }
            KeyUse::Var(name) => name,
        };
        let Some(dst) = vars.get(&name) else {
            return Err(ModelError::UnexpectedTensor {
                path: path.to_path_buf(),
                tensor: key.clone(),
            });
        };
        if dst.size() != src.size() {
            return Err(ModelError::ShapeMismatch {
                path: path.to_path_buf(),
                tensor: key.clone(),
                expected: dst.size(),
                found: src.size(),
            });
        }
        // A NaN or infinite weight decodes to empty or garbage output without an error
        // anywhere downstream: refuse it here, by name.
        if src.is_floating_point() {
            let finite = src
                .f_isfinite()
                .and_then(|f| f.f_all())
                .ctx(&format!("{}: checking `{key}`", path.display()))?;
            if !bool::try_from(&finite).unwrap_or(false) {
                return Err(ModelError::NotFinite {
                    path: path.to_path_buf(),
                    tensor: key.clone(),
                });
            }
        }
        let mut dst = dst.shallow_clone();
        dst.f_copy_(&src.to_kind(dst.kind()).to_device(dst.device()))
            .ctx(&format!("{}: copying `{key}`", path.display()))?;
        filled.insert(name);
        report.loaded += 1;
    }
    let mut missing: Vec<(&String, &Tensor)> = vars
        .iter()
        .filter(|(n, _)| !filled.contains(*n) && !may_stay(n))
        .collect();
    missing.sort_by(|a, b| a.0.cmp(b.0));
    if let Some((name, t)) = missing.first() {
        return Err(ModelError::MissingTensor {
            path: path.to_path_buf(),
            tensor: name.to_string(),
            expected: t.size(),
        });
    }
    Ok(report)
}

struct Owned {
    dtype: Dtype,
    shape: Vec<usize>,
    data: Vec<u8>,
}

impl View for &Owned {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        &self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.data)
    }
    fn data_len(&self) -> usize {
        self.data.len()
    }
}

/// Writes `tensors` (name -> tensor, any device, dtype kept) with `{"format": "pt"}` metadata,
/// which `transformers` requires.
pub fn save(path: &Path, tensors: &[(String, Tensor)]) -> Result<()> {
    let mut owned = Vec::with_capacity(tensors.len());
    for (name, t) in tensors {
        let t = t.detach().to_device(Device::Cpu).contiguous();
        let dtype = kind_dtype(t.kind()).ok_or_else(|| ModelError::UnsupportedDtype {
            path: path.to_path_buf(),
            tensor: name.clone(),
            dtype: format!("{:?}", t.kind()),
        })?;
        let numel = t.numel();
        let mut data = vec![0u8; numel * t.kind().elt_size_in_bytes()];
        t.f_copy_data_u8(&mut data, numel)
            .ctx(&format!("saving `{name}`"))?;
        let shape = t.size().iter().map(|&d| d as usize).collect();
        owned.push((name.clone(), Owned { dtype, shape, data }));
    }
    let meta: HashMap<String, String> = [("format".to_string(), "pt".to_string())].into();
    // Serialised in memory and written by `write_atomic`, so a failed write is reported as
    // one (with the OS's message), not as an "invalid safetensors file", and leaves no
    // temporary behind.
    let bytes = safetensors::serialize(owned.iter().map(|(n, o)| (n.as_str(), o)), &Some(meta))
        .map_err(|e| ModelError::Safetensors {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    Ok(aigen_data::json::write_atomic(path, &bytes)?)
}

/// Every variable of `vs` under its own name, sorted.
pub fn named_vars(vs: &VarStore) -> Vec<(String, Tensor)> {
    let mut v: Vec<(String, Tensor)> = vs.variables().into_iter().collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_weights_are_refused_by_name() {
        let d = tempfile::tempdir().unwrap();
        let vs = VarStore::new(Device::Cpu);
        let _w = (vs.root() / "ln").var("weight", &[3], tch::nn::Init::Const(1.0));
        let path = d.path().join("w.safetensors");
        let bad = Tensor::from_slice(&[1.0f32, f32::NAN, 1.0]);
        save(&path, &[("ln.weight".into(), bad)]).unwrap();
        let e = load(&vs, &path, |k| KeyUse::Var(k.into()), |_| false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("`ln.weight`") && e.contains("NaN"), "{e}");
        save(
            &path,
            &[("ln.weight".into(), Tensor::from_slice(&[2.0f32; 3]))],
        )
        .unwrap();
        load(&vs, &path, |k| KeyUse::Var(k.into()), |_| false).unwrap();
    }
}
