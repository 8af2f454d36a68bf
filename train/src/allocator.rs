//! Keep freed memory in the process for the next training step (glibc only).
//!
//! Why: glibc serves every block over 32 MiB with a fresh `mmap` and unmaps it on free, so each
//! step's gradients, optimizer temporaries and large activations were new pages that the kernel
//! zeroed on first touch: a quarter of a Diffusion Policy step (263 M parameters) went to page
//! faults. With `mmap` off and trimming deferred, the blocks of one step are reused by the
//! next. Peak RSS is unchanged (the same blocks are live at the peak either way); memory is
//! returned when the process ends.

/// Apply the settings (unless `ZM_KEEP_FREED_MEMORY=0`); call once, before the first large
/// allocation.
pub fn keep_freed_memory() {
    if std::env::var_os("ZM_KEEP_FREED_MEMORY").is_some_and(|v| v == "0") {
        return;
    }
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: `mallopt` only changes glibc's allocation policy; it is called before any other
    // thread exists.
    unsafe {
        libc::mallopt(libc::M_MMAP_MAX, 0);
        libc::mallopt(libc::M_TRIM_THRESHOLD, i32::MAX);
        libc::mallopt(libc::M_TOP_PAD, 256 << 20);
    }
}
