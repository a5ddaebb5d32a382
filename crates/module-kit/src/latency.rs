//! Round-trip latency of a driver's statuses: when each status was published, when the
//! commands answering it arrived, a histogram of the differences and the statuses never
//! answered. sim-arm and the benchmark relay measure the same way, so their figures compare.
//!
//! Monotonic clock only (diagnostics, never control). The figures go to MODULE_STATUS as
//! custom counters ([`RoundTrips::report`]): `rt_samples`, `rt_p50_us`, `rt_p99_us`,
//! `rt_p999_us`, `rt_max_us` (µs, each percentile the upper edge of its histogram bucket:
//! within 1/64 of the value), and `rt_lost` (status × stream pairs not answered within
//! [`LOST_AFTER`]).

use std::time::{Duration, Instant};

use crate::Context;

/// A status not answered this long after its publication counts as lost.
pub const LOST_AFTER: Duration = Duration::from_secs(1);
/// Statuses remembered: 4 s at 1 kHz (more than [`LOST_AFTER`] at any rate up to 4 kHz;
/// beyond that the oldest are judged when they are overwritten).
const RING: usize = 4096;
/// Sub-buckets per power of two (1/64 ≈ 1.6 % resolution).
const SUB_BITS: u32 = 6;
const SUB: u64 = 1 << SUB_BITS;
/// Largest recorded value (µs, ~18 min): larger ones are clamped.
const MAX_US: u64 = 1 << 40;

/// Log-linear histogram of integer values (µs for round trips, ns for busy times): exact
/// below 128, then 64 buckets per octave.
#[derive(Debug, Clone)]
pub struct Histogram {
    counts: Vec<u64>,
    total: u64,
    max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

fn bucket(v: u64) -> usize {
    if v < 2 * SUB {
        return v as usize;
    }
    let e = 63 - v.leading_zeros(); // v in [2^e, 2^(e+1)), e >= SUB_BITS + 1
    let shift = e - SUB_BITS;
    let mantissa = v >> shift; // in [SUB, 2 SUB)
    (2 * SUB + (e - SUB_BITS - 1) as u64 * SUB + (mantissa - SUB)) as usize
}

/// Largest value of bucket `i`.
fn upper(i: usize) -> u64 {
    let i = i as u64;
    if i < 2 * SUB {
        return i;
    }
    let e = (i - 2 * SUB) / SUB + SUB_BITS as u64 + 1;
    let mantissa = (i - 2 * SUB) % SUB + SUB;
    let shift = e - SUB_BITS as u64;
    ((mantissa + 1) << shift) - 1
}

impl Histogram {
    pub fn new() -> Self {
        Histogram {
            counts: vec![0; bucket(MAX_US) + 1],
            total: 0,
            max: 0,
        }
    }

    pub fn record(&mut self, us: u64) {
        let v = us.min(MAX_US);
        self.counts[bucket(v)] += 1;
        self.total += 1;
        self.max = self.max.max(v);
    }

    pub fn count(&self) -> u64 {
        self.total
    }

    pub fn max(&self) -> u64 {
        self.max
    }

    /// The value below which a fraction `q` of the samples lie (bucket upper edge, at most
    /// the largest sample); 0 without samples.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((q.clamp(0.0, 1.0) * self.total as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c;
            if seen >= rank {
                return upper(i).min(self.max);
            }
        }
        self.max
    }
}

#[derive(Debug, Clone, Copy)]
struct Published {
    seq: i64,
    at: Instant,
    /// Bit s: stream s answered.
    answered: u64,
    /// Already counted as lost.
    judged: bool,
}

/// Publication times of recent statuses and the answers per stream (e.g. one command
/// channel per arm).
#[derive(Debug, Clone)]
pub struct RoundTrips {
    streams: usize,
    ring: Vec<Option<Published>>,
    histogram: Histogram,
    lost: u64,
}

impl RoundTrips {
    /// `streams` answers expected per status (1 to 64; streams beyond 64 are not measured).
    pub fn new(streams: usize) -> Self {
        RoundTrips {
            streams: streams.clamp(1, 64),
            ring: vec![None; RING],
            histogram: Histogram::new(),
            lost: 0,
        }
    }

    fn unanswered(&self, p: &Published) -> u64 {
        (self.streams as u32 - p.answered.count_ones()) as u64
    }

    /// Status `seq` published at `at`: the moment the driver begins publishing the seq's
    /// statuses (sim-arm stamps once per seq, before its first arm status goes out, so a
    /// round trip includes sending every status of the seq). A re-publication of the same
    /// seq keeps the first time.
    pub fn published(&mut self, seq: i64, at: Instant) {
        let slot = seq.rem_euclid(RING as i64) as usize;
        match self.ring[slot] {
            Some(p) if p.seq == seq => return,
            Some(p) if !p.judged => self.lost += self.unanswered(&p),
            _ => {}
        }
        self.ring[slot] = Some(Published {
            seq,
            at,
            answered: 0,
            judged: false,
        });
    }

    /// The answer of `stream` to status `seq` arrived at `at`; the first answer per stream
    /// and status is measured. Returns the latency when it was.
    pub fn answered(&mut self, stream: usize, seq: i64, at: Instant) -> Option<Duration> {
        let slot = seq.rem_euclid(RING as i64) as usize;
        if stream >= self.streams {
            return None;
        }
        let p = self.ring[slot].as_mut()?;
        let bit = 1u64 << stream;
        if p.seq != seq || p.answered & bit != 0 {
            return None;
        }
        p.answered |= bit;
        let latency = at.saturating_duration_since(p.at);
        if !p.judged {
            self.histogram.record(latency.as_micros() as u64);
        }
        Some(latency)
    }

    /// Counts as lost the statuses older than [`LOST_AFTER`] at `now` not fully answered.
    fn judge(&mut self, now: Instant) {
        let streams = self.streams as u32;
        let mut lost = 0;
        for p in self.ring.iter_mut().flatten() {
            if !p.judged && now.saturating_duration_since(p.at) > LOST_AFTER {
                p.judged = true;
                lost += (streams - p.answered.count_ones()) as u64;
            }
        }
        self.lost += lost;
    }

    pub fn histogram(&self) -> &Histogram {
        &self.histogram
    }

    /// Status × stream pairs not answered within [`LOST_AFTER`], as of the last report.
    pub fn lost(&self) -> u64 {
        self.lost
    }

    /// Judges the old statuses and puts the figures into MODULE_STATUS counters.
    pub fn report<M: 'static>(&mut self, ctx: &mut Context<M>) {
        self.judge(ctx.now());
        let h = &self.histogram;
        let figures = [
            ("rt_samples", h.count()),
            ("rt_p50_us", h.quantile(0.5)),
            ("rt_p99_us", h.quantile(0.99)),
            ("rt_p999_us", h.quantile(0.999)),
            ("rt_max_us", h.max()),
            ("rt_lost", self.lost),
        ];
        for (name, value) in figures {
            ctx.set_counter(name, value.min(i64::MAX as u64) as i64);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buckets_are_exact_below_128_and_within_one_64th_above() {
        for v in [0u64, 1, 127, 128, 129, 1000, 65_535, 1_000_000, MAX_US] {
            let i = bucket(v);
            assert!(upper(i) >= v, "{v}: upper {}", upper(i));
            if i > 0 {
                assert!(
                    upper(i - 1) < v,
                    "{v}: previous bucket ends at {}",
                    upper(i - 1)
                );
            }
            assert!(
                (upper(i) - v) as f64 <= v as f64 / 64.0,
                "{v}: {}",
                upper(i)
            );
        }
        assert_eq!(bucket(127), 127);
        assert_eq!(bucket(128), 128);
    }

    #[test]
    fn quantiles_of_a_known_distribution() {
        let mut h = Histogram::new();
        for v in 1..=1000u64 {
            h.record(v);
        }
        let p50 = h.quantile(0.5);
        assert!((500..=508).contains(&p50), "{p50}");
        let p99 = h.quantile(0.99);
        assert!((990..=1000).contains(&p99), "{p99}");
        assert_eq!(h.quantile(1.0), 1000);
        assert_eq!(h.max(), 1000);
        assert_eq!(Histogram::new().quantile(0.5), 0);
    }

    #[test]
    fn round_trips_measure_first_answers_and_count_the_unanswered_as_lost() {
        let t0 = Instant::now();
        let ms = Duration::from_millis(1);
        let mut rt = RoundTrips::new(2);
        rt.published(1, t0);
        rt.published(1, t0 + ms); // re-publication: the first time counts
        rt.published(2, t0 + 2 * ms);
        assert_eq!(rt.answered(0, 1, t0 + 3 * ms), Some(3 * ms));
        assert_eq!(
            rt.answered(0, 1, t0 + 4 * ms),
            None,
            "second answer of a stream"
        );
        assert_eq!(rt.answered(1, 1, t0 + 5 * ms), Some(5 * ms));
        assert_eq!(rt.answered(0, 2, t0 + 3 * ms), Some(ms));
        assert_eq!(rt.answered(0, 9, t0), None, "never published");
        rt.judge(t0 + Duration::from_millis(500));
        assert_eq!(rt.lost(), 0, "seq 2 stream 1 is still in flight");
        rt.judge(t0 + Duration::from_secs(2));
        assert_eq!(rt.lost(), 1, "seq 2 stream 1 never answered");
        assert_eq!(rt.histogram().count(), 3);
        // Overwritten slots are judged too.
        rt.published(3, t0);
        rt.published(3 + RING as i64, t0);
        assert_eq!(rt.lost(), 3);
    }
}
