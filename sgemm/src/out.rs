//! [`Out`]: an output buffer's start, shared by threads that write disjoint parts of it.

/// An output buffer's start, shared by threads that each write their own disjoint part of it
/// (rows of a product here, Winograd tiles in `zm-infer`). Whoever dereferences it promises
/// that the parts are disjoint and that the buffer outlives the threads.
#[derive(Debug, Clone, Copy)]
pub struct Out(*mut f32);

// SAFETY: a plain pointer; the dereferencing code upholds the disjointness contract above.
unsafe impl Send for Out {}
// SAFETY: as above.
unsafe impl Sync for Out {}

impl Out {
    /// The start of `buffer`.
    pub fn new(buffer: &mut [f32]) -> Self {
        Self(buffer.as_mut_ptr())
    }

    /// The pointer.
    pub fn get(self) -> *mut f32 {
        self.0
    }
}
