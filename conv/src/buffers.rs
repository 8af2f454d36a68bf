//! Per-thread reuse of large f32 buffers: activations and patch matrices come back from a
//! pool instead of being freshly mapped (first-touch page faults were a fifth of the ACT
//! forward's time).

thread_local! {
    /// Buffers of earlier calls on this thread: the trunk's large activations and patch
    /// matrices are reused instead of freshly mapped (first-touch page faults were a fifth of
    /// the ACT forward's time).
    static POOL: std::cell::RefCell<Vec<Vec<f32>>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Buffers kept per thread.
const POOL_LEN: usize = 8;

/// A buffer of `len` values with unspecified contents (the caller overwrites every value).
pub fn take(len: usize) -> Vec<f32> {
    let reused = POOL.with(|p| {
        let mut p = p.borrow_mut();
        let best = (0..p.len())
            .filter(|&i| p[i].capacity() >= len)
            .min_by_key(|&i| p[i].capacity());
        best.map(|i| p.swap_remove(i))
    });
    let mut v = reused.unwrap_or_default();
    v.resize(len, 0.0);
    v.truncate(len);
    v
}

/// Return a buffer for reuse on this thread.
pub fn recycle(v: Vec<f32>) {
    POOL.with(|p| {
        let mut p = p.borrow_mut();
        p.push(v);
        if p.len() > POOL_LEN {
            // Drop the smallest: the large ones are what is worth keeping.
            if let Some(i) = (0..p.len()).min_by_key(|&i| p[i].capacity()) {
                p.swap_remove(i);
            }
        }
    });
}
