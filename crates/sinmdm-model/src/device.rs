//! Run-time backend selection. The network code has no backend type parameter (Burn 0.22); the
//! backend is the `Device` a tensor lives on. We never call `Device::default()`, whose priority
//! order would silently pick wgpu (llvmpipe) over Flex when both are compiled in.

use std::fmt;
use std::str::FromStr;

use burn::prelude::Device;

use crate::error::{Error, Result};

/// The compute backends this crate knows. Which ones are usable depends on cargo features
/// (`flex`, `wgpu`, `cuda`); asking for one that is not compiled in is an [`Error::Config`].
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum DeviceKind {
    /// Burn's pure-Rust CPU backend (feature `flex`, the default).
    Flex,
    /// wgpu (Vulkan/Metal/GL/WebGPU), feature `wgpu`.
    Wgpu,
    /// NVIDIA CUDA, device 0, feature `cuda`.
    Cuda,
}

impl DeviceKind {
    /// Whether this backend was compiled into this build.
    pub fn is_compiled(self) -> bool {
        match self {
            DeviceKind::Flex => cfg!(feature = "flex"),
            DeviceKind::Wgpu => cfg!(feature = "wgpu"),
            DeviceKind::Cuda => cfg!(feature = "cuda"),
        }
    }

    /// The cargo feature that enables this backend.
    pub fn feature(self) -> &'static str {
        match self {
            DeviceKind::Flex => "flex",
            DeviceKind::Wgpu => "wgpu",
            DeviceKind::Cuda => "cuda",
        }
    }
}

impl fmt::Display for DeviceKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.feature())
    }
}

impl FromStr for DeviceKind {
    type Err = Error;

    /// Parses `cpu`/`flex`, `wgpu` or `cuda` (case-insensitive); fails if the backend is unknown
    /// or not compiled in.
    fn from_str(s: &str) -> Result<Self> {
        let kind = match s.trim().to_ascii_lowercase().as_str() {
            "cpu" | "flex" => DeviceKind::Flex,
            "wgpu" => DeviceKind::Wgpu,
            "cuda" | "gpu" => DeviceKind::Cuda,
            other => {
                return Err(Error::Config(format!(
                    "unknown device `{other}` (expected cpu, flex, wgpu or cuda)"
                )));
            }
        };
        if !kind.is_compiled() {
            return Err(not_compiled(kind));
        }
        Ok(kind)
    }
}

fn not_compiled(kind: DeviceKind) -> Error {
    Error::Config(format!(
        "device `{kind}` is not compiled into this build (rebuild with `--features {}`)",
        kind.feature()
    ))
}

/// The (non-autodiff) Burn device for `kind`. Call `.autodiff()` on it for training.
pub fn device(kind: DeviceKind) -> Result<Device> {
    match kind {
        #[cfg(feature = "flex")]
        DeviceKind::Flex => Ok(Device::flex()),
        #[cfg(feature = "wgpu")]
        DeviceKind::Wgpu => Ok(Device::wgpu(burn::tensor::DeviceKind::DefaultDevice)),
        #[cfg(feature = "cuda")]
        DeviceKind::Cuda => Ok(Device::cuda(0)),
        #[allow(unreachable_patterns)]
        other => Err(not_compiled(other)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names() {
        assert_eq!("CPU".parse::<DeviceKind>().unwrap(), DeviceKind::Flex);
        assert_eq!("flex".parse::<DeviceKind>().unwrap(), DeviceKind::Flex);
        assert!("tpu".parse::<DeviceKind>().is_err());
        let wgpu = "wgpu".parse::<DeviceKind>();
        assert_eq!(wgpu.is_ok(), cfg!(feature = "wgpu"));
    }

    #[test]
    fn flex_device_works() {
        let dev = device(DeviceKind::Flex).unwrap();
        assert!(!dev.is_autodiff());
    }
}
