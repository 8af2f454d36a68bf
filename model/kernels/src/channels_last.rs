//! Activations kept channels-last between the project's convolutions: a flex tensor of logical
//! shape `[n, c, h, w]` whose storage is `[n, h, w, c]` (a permuted view).
//!
//! Why: [`zm_conv`] reads and writes channels-last, and burn's convolutions and most of its ops
//! are channels-first. Changing layout at every convolution (input, output, and three more
//! times in the backward) cost about a tenth of an ACT training step; a chain of the project's
//! ops that hands these views to one another changes layout only where burn's own ops start.
//! Every burn op still reads such a view correctly (it is an ordinary strided tensor).

use std::borrow::Cow;

use burn::backend::flex::{FlexTensor, Layout};
use burn::backend::{Bytes, DType, Shape};
use zm_conv::{Nhwc, recycle};

/// Channels-last values, borrowed from a tensor's storage or transposed into a new buffer.
pub(crate) type NhwcInput<'a> = Nhwc<Cow<'a, [f32]>>;

/// The channels-last values of a `[n, c, h, w]` f32 tensor: its own storage when it is a
/// channels-last view, else a transposed copy; `None` for other dtypes or ranks.
pub(crate) fn nhwc_of(t: &FlexTensor) -> Option<NhwcInput<'_>> {
    let layout = t.layout();
    if t.dtype() != DType::F32 || layout.num_dims() != 4 {
        return None;
    }
    let [n, c, h, w] = layout.shape().dims();
    let data = if is_channels_last(layout) {
        Cow::Borrowed(&t.storage::<f32>()[..n * c * h * w])
    } else {
        let x = t.to_contiguous();
        Cow::Owned(Nhwc::from_nchw(x.as_slice::<f32>()?, n, c, h, w).data)
    };
    Some(Nhwc { data, n, h, w, c })
}

/// Whether `layout` is `[n, c, h, w]` over dense `[n, h, w, c]` storage from its start.
fn is_channels_last(layout: &Layout) -> bool {
    let [_, c, h, w] = layout.shape().dims();
    let want = [h * w * c, 1, w * c, c].map(|s| s as isize);
    layout.start_offset() == 0 && layout.strides() == want
}

/// Return a transposed copy's buffer to the pool (a borrowed view has none).
pub(crate) fn release(x: NhwcInput<'_>) {
    if let Cow::Owned(v) = x.data {
        recycle(v);
    }
}

/// A `[n, c, h, w]` tensor over channels-last values, without copying them.
pub(crate) fn channels_last_tensor(x: Nhwc) -> FlexTensor {
    let Nhwc { data, n, h, w, c } = x;
    FlexTensor::new(
        Bytes::from_elems(data),
        Layout::contiguous(Shape::new([n, h, w, c])),
        DType::F32,
    )
    .permute(&[0, 3, 1, 2])
}

/// A contiguous f32 tensor of `shape` over `values`.
pub(crate) fn f32_tensor<const D: usize>(values: Vec<f32>, shape: [usize; D]) -> FlexTensor {
    FlexTensor::new(
        Bytes::from_elems(values),
        Layout::contiguous(Shape::new(shape)),
        DType::F32,
    )
}

/// The dims and a contiguous f32 copy (a view when already contiguous), or `None` for other
/// dtypes or ranks.
pub(crate) fn contiguous_f32<const D: usize>(t: &FlexTensor) -> Option<([usize; D], FlexTensor)> {
    if t.dtype() != DType::F32 {
        return None;
    }
    let shape = t.layout().shape();
    if shape.num_dims() != D {
        return None;
    }
    let dims: [usize; D] = shape.dims();
    Some((dims, t.to_contiguous()))
}
