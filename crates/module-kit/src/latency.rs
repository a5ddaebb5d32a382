//! Round-trip latency of a driver's statuses: when each status was published, when the
//! commands answering it arrived, a histogram of the differences and the statuses never
//! answered. sim-arm and the benchmark relay measure the same way, so their figures compare.
//!
//! Monotonic clock only (diagnostics, never control). The figures go to MODULE_STATUS as
//! custom counters ([`RoundTrips::report`]): `rt_samples`, `rt_p50_us`, `rt_p99_us`,
//! `rt_p999_us`, `rt_max_us` (µs, each percentile the upper edge of its histogram bucket:
//! within 1/64 of the value), and `rt_lost` (status × stream pairs not answered within
//! [`LOST_AFTER`]), all over the whole run.
//!
//! Windows (`dualarm bench --soak`): with [`WINDOW_ENV`] set to a length W, the same figures
//! are also kept per window of W from the first publication, and the last complete window's
//! go out as `rt_win_index` (windows completed), `rt_win_samples`, `rt_win_p50_us`,
//! `rt_win_p99_us`, `rt_win_max_us`, `rt_win_lost`. A sample belongs to the window in which
//! its answer arrived, a loss to the window in which it was judged (1 s after publication).
//! Percentiles of a window cannot be recovered from whole-run counters, hence the module
//! keeps them; the whole-run counters do not change.

use std::time::{Duration, Instant};

use dualarm_config::SecondsRange;

use crate::Context;

/// Environment variable: the length of the `rt_win_*` windows, seconds in
/// [`WINDOW_RANGE`]. Unset (the default), no windows are kept or reported.
pub const WINDOW_ENV: &str = "DUALARM_RT_WINDOW";
/// The windows' lengths accepted from [`WINDOW_ENV`]: up to a day.
pub const WINDOW_RANGE: SecondsRange = SecondsRange::positive(86_400.0);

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

    /// Forgets every sample.
    pub fn clear(&mut self) {
        self.counts.fill(0);
        self.total = 0;
        self.max = 0;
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

/// The figures of one complete window (`rt_win_*`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct WindowFigures {
    /// 1 for the first window.
    pub index: u64,
    pub samples: u64,
    pub p50_us: u64,
    pub p99_us: u64,
    pub max_us: u64,
    pub lost: u64,
}

/// The window in progress and the last complete one.
#[derive(Debug, Clone)]
struct Windows {
    length: Duration,
    /// End of the window in progress; `None` until the first publication starts the first.
    end: Option<Instant>,
    histogram: Histogram,
    lost: u64,
    last: WindowFigures,
}

impl Windows {
    /// Closes the window in progress if `at` is past its end. After a pause longer than a
    /// window (nothing recorded in it) the next window ends at the next boundary after `at`,
    /// so the indices stay consecutive and the boundaries on the first window's grid.
    fn roll(&mut self, at: Instant) {
        let Some(end) = self.end else { return };
        if at < end {
            return;
        }
        self.last = WindowFigures {
            index: self.last.index + 1,
            samples: self.histogram.count(),
            p50_us: self.histogram.quantile(0.5),
            p99_us: self.histogram.quantile(0.99),
            max_us: self.histogram.max(),
            lost: self.lost,
        };
        self.histogram.clear();
        self.lost = 0;
        let behind = at.duration_since(end).as_nanos() / self.length.as_nanos().max(1);
        let skip = u32::try_from(behind + 1).unwrap_or(u32::MAX);
        self.end = Some(end + self.length.saturating_mul(skip));
    }
}

/// Publication times of recent statuses and the answers per stream (e.g. one command
/// channel per arm).
#[derive(Debug, Clone)]
pub struct RoundTrips {
    streams: usize,
    ring: Vec<Option<Published>>,
    histogram: Histogram,
    lost: u64,
    windows: Option<Windows>,
}

/// The window length of [`WINDOW_ENV`], if set; a value out of [`WINDOW_RANGE`] is
/// reported (a warning) and means no windows.
pub fn window_from_env() -> Option<Duration> {
    let text = std::env::var(WINDOW_ENV).ok()?;
    WINDOW_RANGE
        .parse(&text)
        .map_err(|e| tracing::warn!("{WINDOW_ENV}: {e}; no rt_win_* windows"))
        .ok()
}

impl RoundTrips {
    /// `streams` answers expected per status (1 to 64; streams beyond 64 are not measured),
    /// with the windows of [`WINDOW_ENV`] if it is set.
    pub fn new(streams: usize) -> Self {
        Self::with_window(streams, window_from_env())
    }

    /// [`RoundTrips::new`] with windows of `window` (`None`: none).
    pub fn with_window(streams: usize, window: Option<Duration>) -> Self {
        RoundTrips {
            streams: streams.clamp(1, 64),
            ring: vec![None; RING],
            histogram: Histogram::new(),
            lost: 0,
            windows: window.filter(|w| !w.is_zero()).map(|length| Windows {
                length,
                end: None,
                histogram: Histogram::new(),
                lost: 0,
                last: WindowFigures::default(),
            }),
        }
    }

    fn count_lost(&mut self, n: u64) {
        self.lost += n;
        if let Some(w) = &mut self.windows {
            w.lost += n;
        }
    }

    /// The last complete window (`index` 0 before the first ends); `None` without windows.
    pub fn last_window(&self) -> Option<WindowFigures> {
        self.windows.as_ref().map(|w| w.last)
    }

    fn unanswered(&self, p: &Published) -> u64 {
        (self.streams as u32 - p.answered.count_ones()) as u64
    }

    /// Status `seq` published at `at`: the moment the driver begins publishing the seq's
    /// statuses (sim-arm stamps once per seq, before its first arm status goes out, so a
    /// round trip includes sending every status of the seq). A re-publication of the same
    /// seq keeps the first time.
    pub fn published(&mut self, seq: i64, at: Instant) {
        if let Some(w) = &mut self.windows {
            // The first publication starts the first window.
            w.end.get_or_insert(at + w.length);
            w.roll(at);
        }
        let slot = seq.rem_euclid(RING as i64) as usize;
        match self.ring[slot] {
            Some(p) if p.seq == seq => return,
            Some(p) if !p.judged => self.count_lost(self.unanswered(&p)),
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
            let us = latency.as_micros() as u64;
            self.histogram.record(us);
            if let Some(w) = &mut self.windows {
                w.roll(at);
                w.histogram.record(us);
            }
        }
        Some(latency)
    }

    /// Counts as lost the statuses older than [`LOST_AFTER`] at `now` not fully answered.
    fn judge(&mut self, now: Instant) {
        if let Some(w) = &mut self.windows {
            w.roll(now);
        }
        let streams = self.streams as u32;
        let mut lost = 0;
        for p in self.ring.iter_mut().flatten() {
            if !p.judged && now.saturating_duration_since(p.at) > LOST_AFTER {
                p.judged = true;
                lost += (streams - p.answered.count_ones()) as u64;
            }
        }
        self.count_lost(lost);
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
        if let Some(w) = self.last_window() {
            let figures = [
                ("rt_win_index", w.index),
                ("rt_win_samples", w.samples),
                ("rt_win_p50_us", w.p50_us),
                ("rt_win_p99_us", w.p99_us),
                ("rt_win_max_us", w.max_us),
                ("rt_win_lost", w.lost),
            ];
            for (name, value) in figures {
                ctx.set_counter(name, value.min(i64::MAX as u64) as i64);
            }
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
        let mut rt = RoundTrips::with_window(2, None);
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

    #[test]
    fn windows_keep_their_own_figures_beside_the_whole_run() {
        let t0 = Instant::now();
        let us = Duration::from_micros;
        let s = Duration::from_secs;
        let mut rt = RoundTrips::with_window(1, Some(s(10)));
        assert_eq!(rt.last_window().map(|w| w.index), Some(0));
        // Window 1 (t0..t0+10 s): 100 round trips of 200 µs; window 2: 100 of 5000 µs and
        // one status never answered.
        for k in 0..100 {
            let at = t0 + Duration::from_millis(50 * k);
            rt.published(k as i64, at);
            rt.answered(0, k as i64, at + us(200));
        }
        assert_eq!(rt.last_window().unwrap().index, 0, "window 1 still open");
        for k in 100..200 {
            let at = t0 + s(10) + Duration::from_millis(40 * (k - 100));
            rt.published(k as i64, at);
            if k != 150 {
                rt.answered(0, k as i64, at + us(5000));
            }
        }
        let w1 = rt.last_window().unwrap();
        assert_eq!(
            w1,
            WindowFigures {
                index: 1,
                samples: 100,
                p50_us: 200,
                p99_us: 200,
                max_us: 200,
                lost: 0
            }
        );
        rt.judge(t0 + s(20)); // closes window 2; seq 150 is judged lost in window 3
        let w2 = rt.last_window().unwrap();
        assert_eq!((w2.index, w2.samples, w2.lost), (2, 99, 0));
        assert!((4990..=5000).contains(&w2.p50_us), "{w2:?}");
        assert_eq!(w2.max_us, 5000);
        rt.judge(t0 + s(30));
        let w3 = rt.last_window().unwrap();
        assert_eq!((w3.index, w3.samples, w3.lost), (3, 0, 1));
        // The whole run is unchanged by the windows.
        assert_eq!(rt.histogram().count(), 199);
        assert_eq!(rt.lost(), 1);
        assert!((200..=201).contains(&rt.histogram().quantile(0.25)));
        // A pause of 35 s: one window closes, the next ends on the first window's grid.
        rt.published(500, t0 + s(65));
        assert_eq!(rt.last_window().unwrap().index, 4);
        rt.published(501, t0 + s(69));
        assert_eq!(rt.last_window().unwrap().index, 4, "window 5 ends at 70 s");
        rt.published(502, t0 + s(70));
        assert_eq!(rt.last_window().unwrap().index, 5);
    }

    #[test]
    fn no_window_counters_without_windows() {
        let mut rt = RoundTrips::with_window(1, None);
        rt.published(1, Instant::now());
        assert_eq!(rt.last_window(), None);
    }
}
