//! Device names (`cpu`, `cuda`, `cuda:N`, `mps`), parsed in one place for every command and
//! the training config, so a name that cannot be honoured is an error, never a silent CPU run.

use crate::error::{ModelError, Result};
use tch::Device;

/// Parses a device name without asking libtorch whether the device exists.
pub fn parse_device(name: &str) -> Result<Device> {
    let bad = || {
        ModelError::config(
            "device",
            format!("`{name}` is not a device (cpu, cuda, cuda:N or mps)"),
        )
    };
    Ok(match name {
        "cpu" => Device::Cpu,
        "mps" => Device::Mps,
        "cuda" => Device::Cuda(0),
        d => {
            let n = d.strip_prefix("cuda:").ok_or_else(bad)?;
            Device::Cuda(n.parse().map_err(|_| bad())?)
        }
    })
}

/// Parses a device name and checks that this libtorch can use it.
pub fn open_device(name: &str) -> Result<Device> {
    let device = parse_device(name)?;
    match device {
        Device::Cuda(n) => {
            let count = tch::Cuda::device_count();
            if n as i64 >= count {
                return Err(ModelError::config(
                    "device",
                    format!(
                        "`{name}` requested, but libtorch sees {count} CUDA device(s){}",
                        if count == 0 {
                            " (a CPU-only build or no GPU): use cpu"
                        } else {
                            ""
                        }
                    ),
                ));
            }
        }
        Device::Mps if !tch::utils::has_mps() => {
            return Err(ModelError::config(
                "device",
                "`mps` requested, but this libtorch has no MPS support",
            ))
        }
        _ => {}
    }
    Ok(device)
}

/// Number format of the generator's weights and KV cache at inference (logits, softmax and
/// sampling are always f32).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InferDtype {
    F32,
    Bf16,
}

impl InferDtype {
    pub fn name(self) -> &'static str {
        match self {
            InferDtype::F32 => "f32",
            InferDtype::Bf16 => "bf16",
        }
    }

    pub fn kind(self) -> tch::Kind {
        match self {
            InferDtype::F32 => tch::Kind::Float,
            InferDtype::Bf16 => tch::Kind::BFloat16,
        }
    }

    /// `f32`, `bf16`, or `auto` (bf16 where [`has_fast_bf16`] says the device computes it
    /// natively, else f32). Asking for bf16 on a CPU without bf16 units is an error: libtorch
    /// would emulate it, slower than f32.
    pub fn parse(name: &str, device: Device) -> Result<InferDtype> {
        match name {
            "f32" => Ok(InferDtype::F32),
            "auto" if has_fast_bf16(device) => Ok(InferDtype::Bf16),
            "auto" => Ok(InferDtype::F32),
            "bf16" if has_fast_bf16(device) => Ok(InferDtype::Bf16),
            "bf16" => Err(ModelError::config(
                "dtype",
                "bf16 asked for, but this CPU has neither AMX-BF16 nor AVX512-BF16 (it would be emulated, slower than f32): use f32",
            )),
            other => Err(ModelError::config(
                "dtype",
                format!("`{other}` is not a dtype (f32, bf16 or auto)"),
            )),
        }
    }
}

/// Whether `device` multiplies bf16 natively: any CUDA device, or a CPU with AMX-BF16 or
/// AVX512-BF16 (read from `/proc/cpuinfo`; elsewhere assumed absent).
pub fn has_fast_bf16(device: Device) -> bool {
    match device {
        Device::Cuda(_) => true,
        Device::Cpu => cpu_bf16_flags().is_some(),
        _ => false,
    }
}

/// The CPU's bf16 flags (`amx_bf16`, `avx512_bf16`), if any.
pub fn cpu_bf16_flags() -> Option<String> {
    let info = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    let flags = info.lines().find(|l| l.starts_with("flags"))?;
    let found: Vec<&str> = flags
        .split_whitespace()
        .filter(|f| *f == "amx_bf16" || *f == "avx512_bf16")
        .collect();
    (!found.is_empty()).then(|| found.join(" "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names() {
        assert_eq!(parse_device("cpu").unwrap(), Device::Cpu);
        assert_eq!(parse_device("cuda:3").unwrap(), Device::Cuda(3));
        for bad in ["cuda:x", "gpu", "cuda:", "cuda:-1", ""] {
            let e = parse_device(bad).unwrap_err().to_string();
            assert!(e.contains("device") && e.contains("cuda:N"), "{bad}: {e}");
        }
        if tch::Cuda::device_count() == 0 {
            let e = open_device("cuda:0").unwrap_err().to_string();
            assert!(e.contains("0 CUDA device"), "{e}");
        }
        assert_eq!(open_device("cpu").unwrap(), Device::Cpu);
    }

    #[test]
    fn dtypes() {
        assert_eq!(
            InferDtype::parse("f32", Device::Cpu).unwrap(),
            InferDtype::F32
        );
        let auto = InferDtype::parse("auto", Device::Cpu).unwrap();
        assert_eq!(auto == InferDtype::Bf16, has_fast_bf16(Device::Cpu));
        match InferDtype::parse("bf16", Device::Cpu) {
            Ok(d) => assert!(has_fast_bf16(Device::Cpu) && d == InferDtype::Bf16),
            Err(e) => assert!(e.to_string().contains("AMX"), "{e}"),
        }
        let e = InferDtype::parse("fp8", Device::Cpu)
            .unwrap_err()
            .to_string();
        assert!(e.contains("dtype") && e.contains("fp8"), "{e}");
    }
}
