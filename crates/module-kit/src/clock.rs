//! Monotonic time for safety checks: the real clock in processes, a manual one in tests.

use std::cell::Cell;
use std::rc::Rc;
use std::time::{Duration, Instant};

/// Source of monotonic time (safety watchdogs and tick scheduling; control uses message time).
pub trait Clock {
    fn now(&self) -> Instant;
}

/// `Instant::now()`.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    fn now(&self) -> Instant {
        Instant::now()
    }
}

/// A clock that only moves when told to (tests); clones share the same time.
#[derive(Debug, Clone)]
pub struct ManualClock {
    base: Instant,
    offset: Rc<Cell<Duration>>,
}

impl Default for ManualClock {
    fn default() -> Self {
        Self::new()
    }
}

impl ManualClock {
    pub fn new() -> Self {
        ManualClock {
            base: Instant::now(),
            offset: Rc::new(Cell::new(Duration::ZERO)),
        }
    }

    pub fn advance(&self, by: Duration) {
        self.offset.set(self.offset.get() + by);
    }

    /// Moves to `instant` (never backwards).
    pub fn advance_to(&self, instant: Instant) {
        let target = instant.saturating_duration_since(self.base);
        if target > self.offset.get() {
            self.offset.set(target);
        }
    }

    /// Time since the clock was created.
    pub fn elapsed(&self) -> Duration {
        self.offset.get()
    }
}

impl Clock for ManualClock {
    fn now(&self) -> Instant {
        self.base + self.offset.get()
    }
}

/// Wall-clock time in µs since the Unix epoch: the `utime` of control-plane messages
/// (MODULE_STATUS, STACK_CONTROL, LAUNCH_STATUS), never used for control. 0 before 1970.
pub fn wall_utime() -> i64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_micros() as i64)
}

/// CLOCK_MONOTONIC in µs: the system-wide clock every process of the stack stamps its
/// diagnostics-only `host_utime` fields with, so latencies compare across processes of one
/// host. 0 if the clock cannot be read.
pub fn monotonic_utime() -> i64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec through a valid pointer.
    if unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) } != 0 {
        return 0;
    }
    // time_t and c_long are narrower than i64 on 32-bit targets.
    #[allow(clippy::unnecessary_cast, clippy::useless_conversion)]
    let us = i64::from(ts.tv_sec) * 1_000_000 + i64::from(ts.tv_nsec) / 1_000;
    us
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_utime_matches_instant_differences() {
        let (a, t0) = (monotonic_utime(), Instant::now());
        std::thread::sleep(Duration::from_millis(5));
        let (b, dt) = (monotonic_utime(), t0.elapsed());
        let diff = (b - a) - dt.as_micros() as i64;
        assert!(a > 0 && diff.abs() < 1000, "{a} {b} {dt:?}");
    }
}
