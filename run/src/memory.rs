//! Handing freed memory back to the system between paths.
//!
//! glibc's allocator raises its mmap threshold each time a large block is freed, so later
//! blocks of 128 KB – 1 MB (a step's per-annotation buffers) come from its arenas, and the
//! space they free stays resident: on the Helsinki demo, the learned-matcher run
//! (`--methods loci-landmarks-only`) held 140 MB of live heap (heaptrack) but grew by
//! ~1.5 MB of RSS per path, 533 MB at 250 paths. [`release_free_memory`] asks glibc to
//! return its free pages (`malloc_trim`) once per finished path; on other C libraries it
//! does nothing.

/// Returns the allocator's free pages to the system (glibc); a no-op elsewhere.
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[allow(unsafe_code)]
    // SAFETY: `malloc_trim` takes no pointer and is thread-safe (it locks each arena in
    // turn); it only gives free pages back, never memory in use.
    unsafe {
        libc::malloc_trim(0);
    }
}
