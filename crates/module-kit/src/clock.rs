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

/// Maps the runtime's [`Instant`]s to CLOCK_MONOTONIC µs (the clock other processes on the
/// host stamp `host_utime` with): anchored once, then offsets of the instants. Under a
/// [`ManualClock`] the differences are the manual clock's, so stamps stay deterministic in
/// tests.
#[derive(Debug, Clone, Copy)]
pub struct MonotonicMicros {
    origin: Instant,
    origin_us: i64,
}

impl MonotonicMicros {
    /// Anchors `now` (the runtime clock's) to CLOCK_MONOTONIC at this moment.
    pub fn new(now: Instant) -> Self {
        MonotonicMicros {
            origin: now,
            origin_us: monotonic_utime(),
        }
    }

    /// `t` in CLOCK_MONOTONIC µs (an instant before the anchor maps to the anchor).
    pub fn us(&self, t: Instant) -> i64 {
        self.origin_us + t.saturating_duration_since(self.origin).as_micros() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_micros_are_the_anchor_plus_the_instants_offset() {
        let t0 = Instant::now();
        let m = MonotonicMicros::new(t0);
        let base = m.us(t0);
        assert_eq!(m.us(t0 + Duration::from_micros(1500)), base + 1500);
        assert_eq!(
            m.us(t0 - Duration::from_millis(1)),
            base,
            "clamped at the anchor"
        );
        assert!((base - monotonic_utime()).abs() < 1_000_000);
    }

    #[test]
    fn monotonic_utime_matches_instant_differences() {
        let (a, t0) = (monotonic_utime(), Instant::now());
        std::thread::sleep(Duration::from_millis(5));
        let (b, dt) = (monotonic_utime(), t0.elapsed());
        let diff = (b - a) - dt.as_micros() as i64;
        assert!(a > 0 && diff.abs() < 1000, "{a} {b} {dt:?}");
    }
}
