//! `dualarm hz`'s statistics, a pure core with time passed in: the arrival times of the last
//! `window` messages give the rate (periods / time spanned, as `ros2 topic hz`), and the
//! periods' minimum, maximum and standard deviation (population), the jitter.

use std::collections::VecDeque;

/// Arrival times (s, any origin, non-decreasing) of the latest messages.
#[derive(Debug, Clone)]
pub struct RateWindow {
    capacity: usize,
    arrivals: VecDeque<f64>,
    total: u64,
}

/// The rate over a window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RateStats {
    /// Hz: periods / time from the first to the last arrival of the window.
    pub rate_hz: f64,
    pub min_period_s: f64,
    pub max_period_s: f64,
    /// Population standard deviation of the periods (s).
    pub std_dev_s: f64,
    /// Periods in the window (messages − 1).
    pub periods: usize,
}

impl RateWindow {
    /// A window of the latest `capacity` arrivals (at least 2: one period).
    pub fn new(capacity: usize) -> RateWindow {
        let capacity = capacity.max(2);
        RateWindow {
            capacity,
            arrivals: VecDeque::with_capacity(capacity),
            total: 0,
        }
    }

    /// A message arrived at `t_s`. An arrival before the previous one (a clock that stepped
    /// back) is taken as simultaneous with it.
    pub fn push(&mut self, t_s: f64) {
        let t = self.arrivals.back().map_or(t_s, |&last| t_s.max(last));
        if self.arrivals.len() == self.capacity {
            self.arrivals.pop_front();
        }
        self.arrivals.push_back(t);
        self.total += 1;
    }

    /// Messages pushed since the start.
    pub fn total(&self) -> u64 {
        self.total
    }

    /// The latest arrival.
    pub fn last(&self) -> Option<f64> {
        self.arrivals.back().copied()
    }

    /// `None` until two messages spanning a nonzero time arrived.
    pub fn stats(&self) -> Option<RateStats> {
        let n = self.arrivals.len();
        let span = self.arrivals.back()? - self.arrivals.front()?;
        if n < 2 || span <= 0.0 {
            return None;
        }
        let periods: Vec<f64> = self
            .arrivals
            .iter()
            .zip(self.arrivals.iter().skip(1))
            .map(|(a, b)| b - a)
            .collect();
        let count = periods.len() as f64;
        let mean = span / count;
        let variance = periods.iter().map(|p| (p - mean).powi(2)).sum::<f64>() / count;
        Some(RateStats {
            rate_hz: count / span,
            min_period_s: periods.iter().copied().fold(f64::INFINITY, f64::min),
            max_period_s: periods.iter().copied().fold(0.0, f64::max),
            std_dev_s: variance.sqrt(),
            periods: periods.len(),
        })
    }
}

/// One report line: `average rate: 100.000 Hz  min: 0.009000 s  max: 0.011000 s  std dev:
/// 0.000816 s  window: 3`.
pub fn report(stats: &RateStats) -> String {
    format!(
        "average rate: {:.3} Hz  min: {:.6} s  max: {:.6} s  std dev: {:.6} s  window: {}",
        stats.rate_hz, stats.min_period_s, stats.max_period_s, stats.std_dev_s, stats.periods
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_steady_stream_has_its_rate_and_no_jitter() {
        let mut w = RateWindow::new(1000);
        for k in 0..=100 {
            w.push(5.0 + k as f64 * 0.01);
        }
        let s = w.stats().unwrap();
        assert!((s.rate_hz - 100.0).abs() < 1e-9, "{s:?}");
        assert!(s.std_dev_s < 1e-12, "{s:?}");
        assert_eq!(s.periods, 100);
        assert_eq!(w.total(), 101);
    }

    #[test]
    fn jitter_is_the_spread_of_the_periods() {
        let mut w = RateWindow::new(10);
        // Periods 0.009, 0.011, 0.009, 0.011: mean 0.01, std dev 0.001.
        for t in [0.0, 0.009, 0.020, 0.029, 0.040] {
            w.push(t);
        }
        let s = w.stats().unwrap();
        assert!((s.rate_hz - 100.0).abs() < 1e-9, "{s:?}");
        assert!((s.min_period_s - 0.009).abs() < 1e-12);
        assert!((s.max_period_s - 0.011).abs() < 1e-12);
        assert!((s.std_dev_s - 0.001).abs() < 1e-12, "{s:?}");
        assert_eq!(
            report(&s),
            "average rate: 100.000 Hz  min: 0.009000 s  max: 0.011000 s  std dev: 0.001000 s  window: 4"
        );
    }

    #[test]
    fn the_window_forgets_old_arrivals() {
        let mut w = RateWindow::new(3);
        // Slow at first (1 Hz), then 10 Hz: a window of 3 arrivals sees only the fast part.
        for t in [0.0, 1.0, 2.0, 2.1, 2.2] {
            w.push(t);
        }
        let s = w.stats().unwrap();
        assert!((s.rate_hz - 10.0).abs() < 1e-9, "{s:?}");
        assert_eq!(s.periods, 2);
        assert_eq!(w.total(), 5);
    }

    #[test]
    fn no_rate_from_one_message_or_a_zero_span_and_a_clock_step_back_is_no_negative_period() {
        let mut w = RateWindow::new(10);
        assert!(w.stats().is_none());
        w.push(1.0);
        assert!(w.stats().is_none());
        w.push(1.0);
        assert!(w.stats().is_none(), "zero span");
        w.push(0.5);
        w.push(1.5);
        let s = w.stats().unwrap();
        assert!(s.min_period_s >= 0.0, "{s:?}");
        assert_eq!(w.last(), Some(1.5));
    }
}
