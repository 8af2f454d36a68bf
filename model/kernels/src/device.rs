//! Where the kernels run: burn's flex CPU backend (and autodiff over it, with the `autodiff`
//! feature), some of them only on a CPU with AVX-512.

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

/// Whether this CPU runs zm-sgemm's and zm-conv's AVX-512 kernels (the attention core, the
/// convolutions, the basic block and the stem need them).
pub fn avx512_available() -> bool {
    zm_sgemm::avx512_available()
}
