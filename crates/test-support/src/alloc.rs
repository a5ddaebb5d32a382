//! A global allocator that forwards to the system allocator and counts, per thread, the
//! allocations (and reallocations) and the largest single request. Per thread, so tests
//! running in parallel in one binary do not count each other.
//!
//! A test binary installs it with
//! `#[global_allocator] static GLOBAL: CountingAllocator = CountingAllocator;`
//! and measures a piece of code with [`measure`] (or [`allocations`] before and after).

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// The counting allocator (see the module documentation).
pub struct CountingAllocator;

thread_local! {
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static LARGEST: Cell<usize> = const { Cell::new(0) };
}

fn note(size: usize) {
    // `try_with`: the allocator also runs while thread-locals are being torn down.
    let _ = ALLOCATIONS.try_with(|a| a.set(a.get() + 1));
    let _ = LARGEST.try_with(|l| l.set(l.get().max(size)));
}

// SAFETY: every call goes to the system allocator unchanged; the counting touches only
// const-initialised thread-locals (no allocation, no reentry).
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: the caller's contract, passed on.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: the caller's contract, passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract, passed on.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations and reallocations of this thread so far (0 unless [`CountingAllocator`] is
/// the binary's global allocator).
pub fn allocations() -> u64 {
    ALLOCATIONS.with(Cell::get)
}

/// What [`measure`] saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Allocated {
    /// Allocations and reallocations.
    pub count: u64,
    /// The largest single request, bytes (0 if none).
    pub largest: usize,
}

/// Runs `f` and reports what it allocated on this thread.
pub fn measure<R>(f: impl FnOnce() -> R) -> (R, Allocated) {
    let before = allocations();
    let largest_before = LARGEST.with(|l| l.replace(0));
    let result = f();
    let count = allocations() - before;
    let largest = LARGEST.with(|l| l.replace(l.get().max(largest_before)));
    (result, Allocated { count, largest })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[global_allocator]
    static GLOBAL: CountingAllocator = CountingAllocator;

    #[test]
    fn measure_counts_this_threads_allocations_and_the_largest() {
        let (v, a) = measure(|| {
            let mut v: Vec<u8> = Vec::with_capacity(100);
            v.extend_from_slice(&[1; 300]);
            v
        });
        assert_eq!(a.count, 2, "one allocation, one growth");
        assert!(a.largest >= 300, "{a:?}");
        let (sum, none) = measure(|| v.iter().map(|&b| u64::from(b)).sum::<u64>());
        assert_eq!(
            (sum, none),
            (
                300,
                Allocated {
                    count: 0,
                    largest: 0
                }
            )
        );
        // Another thread's allocations are its own.
        let (_, a) = measure(|| std::thread::spawn(|| vec![0u8; 1 << 20]).join().unwrap());
        assert!(a.largest < 1 << 20, "{a:?}");
    }
}
