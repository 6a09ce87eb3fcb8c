//! The bridge between Burn's high-level `Tensor<D>` (which routes through the runtime `Dispatch`
//! backend) and the concrete Flex primitives our kernels work on: plain `FlexTensor`s for
//! inference, `AutodiffTensor<Flex>` for training. Anything else (wgpu, cuda, a checkpointing
//! autodiff device) is reported as [`Placement::Other`] so callers can fall back to generic ops.

use burn::prelude::Tensor;
use burn::tensor::DispatchTensor;
use burn_autodiff::Autodiff;
use burn_autodiff::checkpoint::strategy::NoCheckpointing;
use burn_backend::tensor::FloatTensor;
use burn_dispatch::{
    BackendTensor, DispatchAutodiffContext, DispatchTensorKind, GradientCheckpointingStrategy,
};
use burn_flex::{Flex, FlexTensor};

/// The backend our autodiff ops are written for (no gradient checkpointing).
pub(crate) type AdFlex = Autodiff<Flex, NoCheckpointing>;

/// The autodiff-wrapped Flex tensor primitive.
pub(crate) type AdTensor = FloatTensor<AdFlex>;

/// Where a set of float tensors lives, as far as the fused kernels care.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Placement {
    /// All plain Flex tensors (no autodiff).
    Flex,
    /// All on Flex, at least one tracked by autodiff without checkpointing.
    FlexAutodiff,
    /// Some other backend or autodiff flavour: use the generic formulation.
    Other,
}

fn placement_of(t: &DispatchTensor) -> Placement {
    match (&t.autodiff, &t.kind) {
        (DispatchAutodiffContext::Disabled, DispatchTensorKind::Flex(BackendTensor::Float(_))) => {
            Placement::Flex
        }
        (
            DispatchAutodiffContext::Enabled(GradientCheckpointingStrategy::Disabled),
            DispatchTensorKind::Autodiff(inner),
        ) => match inner.as_ref() {
            DispatchTensorKind::Flex(BackendTensor::Autodiff(_)) => Placement::FlexAutodiff,
            _ => Placement::Other,
        },
        _ => Placement::Other,
    }
}

/// The common placement of `tensors`: Flex if all are plain Flex, FlexAutodiff if all are on
/// Flex and at least one is an autodiff tensor, else Other.
pub(crate) fn placement(tensors: &[DispatchTensor]) -> Placement {
    let mut any_ad = false;
    for t in tensors {
        match placement_of(t) {
            Placement::Flex => {}
            Placement::FlexAutodiff => any_ad = true,
            Placement::Other => return Placement::Other,
        }
    }
    if any_ad {
        Placement::FlexAutodiff
    } else {
        Placement::Flex
    }
}

/// Whether `device` runs on Flex (plain, or autodiff without checkpointing): the CPU path.
pub(crate) fn on_flex(device: &burn::prelude::Device) -> bool {
    let probe = Tensor::<1>::zeros([1], device);
    placement(&[peek(&probe)]) != Placement::Other
}

/// A cheap handle copy of `t` as a dispatch tensor (tensors are reference counted).
pub(crate) fn peek<const D: usize>(t: &Tensor<D>) -> DispatchTensor {
    t.clone().into_dispatch()
}

/// The plain Flex primitive of a tensor whose placement is [`Placement::Flex`].
pub(crate) fn into_flex(t: DispatchTensor) -> FlexTensor {
    match t.kind {
        DispatchTensorKind::Flex(BackendTensor::Float(f)) => f,
        // Callers check the placement first.
        _ => unreachable!("not a plain Flex float tensor"),
    }
}

/// The autodiff Flex primitive of a tensor on Flex; a plain one becomes an untracked constant.
pub(crate) fn into_ad(t: DispatchTensor) -> AdTensor {
    match t.kind {
        DispatchTensorKind::Flex(BackendTensor::Float(f)) => AdTensor::new(f),
        DispatchTensorKind::Autodiff(inner) => match *inner {
            DispatchTensorKind::Flex(BackendTensor::Autodiff(a)) => a,
            _ => unreachable!("not an autodiff Flex tensor"),
        },
        _ => unreachable!("not a Flex tensor"),
    }
}

/// Wraps a plain Flex result.
pub(crate) fn from_flex<const D: usize>(t: FlexTensor) -> Tensor<D> {
    Tensor::from_dispatch(DispatchTensor {
        kind: DispatchTensorKind::Flex(BackendTensor::Float(t)),
        autodiff: DispatchAutodiffContext::Disabled,
    })
}

/// Wraps an autodiff Flex result.
pub(crate) fn from_ad<const D: usize>(t: AdTensor) -> Tensor<D> {
    Tensor::from_dispatch(DispatchTensor {
        kind: DispatchTensorKind::Autodiff(Box::new(DispatchTensorKind::Flex(
            BackendTensor::Autodiff(t),
        ))),
        autodiff: DispatchAutodiffContext::Enabled(GradientCheckpointingStrategy::Disabled),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::prelude::Device;

    #[test]
    fn flex_devices_are_recognised() {
        assert!(on_flex(&Device::flex()));
        assert!(on_flex(&Device::flex().autodiff()));
    }
}
