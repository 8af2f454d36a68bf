//! Where the kernels run: burn's flex CPU backend (and autodiff over it, with the `autodiff`
//! feature), some of them only under a packed ISA (zm-sgemm's `Isa`).

use burn::backend::DispatchDevice;
use burn::tensor::Device;

/// Whether `device` is flex, or autodiff over flex when this build has the `autodiff` feature.
pub fn is_flex(device: &Device) -> bool {
    match device.as_dispatch() {
        DispatchDevice::Flex(_) => true,
        #[cfg(feature = "autodiff")]
        DispatchDevice::Autodiff(inner) => {
            matches!(inner.clone().inner(), DispatchDevice::Flex(_))
        }
        #[allow(unreachable_patterns)]
        _ => false,
    }
}

/// Whether zm-sgemm's and zm-conv's packed kernels run now (the attention core, the
/// convolutions, the basic block and the stem need them): any ISA but `ZM_ISA=scalar`.
pub fn packed_available() -> bool {
    zm_sgemm::packed_available()
}
