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
}
