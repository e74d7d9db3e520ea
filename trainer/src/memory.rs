//! How the trainer's process keeps tensor memory.
//!
//! libtorch takes every CPU tensor from the C library's `malloc`. glibc serves
//! large blocks with fresh `mmap`s and gives the heap's free top back to the
//! kernel, and its adaptive threshold never settles on a training step's mix
//! of sizes: measured on the default model, a step faulted in ~11,000 fresh
//! zeroed pages, 15% of its CPU time. With a fixed mmap threshold above the
//! step's tensors and no trimming, the step's working set stays mapped from
//! one step to the next. The cost is that the process keeps its peak heap.

/// Blocks up to this size come from the heap, not from a fresh `mmap`: above
/// every tensor of the default model (the largest is ~7 MB), and glibc's own
/// upper limit for the setting on 64-bit systems.
pub const MMAP_THRESHOLD: i32 = 32 << 20;

/// Free heap above this stays in the process: never trimmed in practice.
pub const TRIM_THRESHOLD: i32 = i32::MAX;

/// Keeps freed tensor memory in the process for the next step (see the module
/// docs). Call once, early in `main`, before tensors exist; process-wide.
/// Returns whether the C library took the settings (only glibc has them).
pub fn retain_freed_memory() -> bool {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[allow(unsafe_code)]
    {
        // SAFETY: mallopt only changes allocator parameters under the
        // allocator's own lock; it touches no memory the caller owns.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1
                && libc::mallopt(libc::M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
        }
    }
    #[cfg(not(all(target_os = "linux", target_env = "gnu")))]
    {
        false
    }
}

/// Minor page faults of this process so far (`/proc/self/stat`), where the
/// system reports them.
pub fn minor_page_faults() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // Fields after the command name, which is in parentheses and may hold spaces:
    // state is field 3, minflt field 10.
    let rest = &stat[stat.rfind(')')? + 2..];
    rest.split(' ').nth(7)?.parse().ok()
}
