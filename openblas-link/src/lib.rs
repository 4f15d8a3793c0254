//! The system OpenBLAS, linked for clarabel's SDP cone, and its thread count.
//!
//! clarabel calls BLAS and LAPACK through the `blas`/`lapack` crates, which only declare the
//! Fortran symbols; this crate's build script supplies them by linking `libopenblas`
//! (dynamically, so neither gfortran's development files nor a source build of OpenBLAS are
//! needed). It must be linked into every binary that runs the design: `observer` with feature
//! `design` depends on it.
//!
//! # Why the thread count is pinned
//!
//! The LMI design's optimal face is not a single point, and where the interior-point method
//! lands on it depends on the last bits of the BLAS results. OpenBLAS's threaded kernels round
//! differently from its single-threaded ones, so the designed gains used to change with
//! `OPENBLAS_NUM_THREADS` (one thread against two or more: l2 of L_1 86.51 against 85.04 1/s at
//! the same γ). [`pin_single_thread`] makes the count part of the design instead of the
//! environment. OpenBLAS reads that variable once, when the library is loaded, so only a call
//! into the library can change it later.

#![deny(unsafe_code)]

use std::ffi::c_int;
use std::sync::Once;

// The one exception to the workspace's `forbid(unsafe_code)`: OpenBLAS's thread-count API,
// two C functions that take and return a plain int, have no preconditions and are declared
// `safe` here (OpenBLAS clamps the count to the threads it was started with).
#[allow(unsafe_code)]
unsafe extern "C" {
    safe fn openblas_set_num_threads(num_threads: c_int);
    safe fn openblas_get_num_threads() -> c_int;
}

/// Makes OpenBLAS run single-threaded from now on, whatever `OPENBLAS_NUM_THREADS` said.
/// Idempotent; the first call wins (it runs once per process, before any solve that calls
/// it, so it never races a BLAS call of its own caller).
pub fn pin_single_thread() {
    static PIN: Once = Once::new();
    PIN.call_once(|| openblas_set_num_threads(1));
}

/// The number of threads OpenBLAS will use for the next call.
pub fn num_threads() -> usize {
    usize::try_from(openblas_get_num_threads()).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pinning_leaves_one_thread() {
        pin_single_thread();
        assert_eq!(num_threads(), 1);
        pin_single_thread();
        assert_eq!(num_threads(), 1);
    }
}
