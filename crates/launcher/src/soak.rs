//! `dualarm bench --soak`: the plan, the lines and the verdict of a soak, a pure core (no
//! clock, no I/O). The bench ([`crate::bench`]) runs the stack and passes in what it heard
//! (sim-arm's `rt_win_*` figures of each window, module_kit::latency) and read (each
//! process's VmRSS from /proc at the end of each window).
//!
//! The rule: a soak fails (exit 1) if any round trip was lost (in a window, or in the whole
//! run's count at the stop) or if any process's RSS at the end of a later window exceeds its
//! RSS at the end of the first window by more than [`RSS_GROWTH_LIMIT`], or could not be
//! read. The peak is judged, not only the last window: memory that grows and is handed back
//! (a queue filling during a stall) still grew.

use std::fmt::Write as _;
use std::time::Duration;

use dualarm_config::SecondsRange;
use module_kit::latency::WindowFigures;

/// `--soak`: up to the time limit of launch/bench/stack-realtime.ron (`Duration(3600.0)`)
/// less start-up and stop.
pub const SOAK_RANGE: SecondsRange = SecondsRange::positive(3500.0);
/// `--soak-window`.
pub const WINDOW_RANGE: SecondsRange = SecondsRange::positive(1750.0);
/// Shortest `--soak-window`: sim-arm's MODULE_STATUS, which carries a window's figures,
/// comes once a second, so a shorter window could be replaced by the next before it is heard.
pub const MIN_WINDOW: Duration = Duration::from_secs(2);
/// Largest RSS growth after the first window: 1 MiB.
pub const RSS_GROWTH_LIMIT: u64 = 1 << 20;

/// The number of windows of a soak of `soak` in windows of `window`: a whole number, at
/// least 2 (the RSS drift is measured after the first).
pub fn windows_of(soak: Duration, window: Duration) -> Result<u64, String> {
    let (s, w) = (soak.as_secs_f64(), window.as_secs_f64());
    if window < MIN_WINDOW {
        return Err(format!(
            "--soak-window {w} s is shorter than {} s (sim-arm reports once a second)",
            MIN_WINDOW.as_secs()
        ));
    }
    let n = s / w;
    let whole = n.round();
    if (n - whole).abs() > 1e-6 * whole.max(1.0) {
        return Err(format!(
            "--soak {s} s is not a whole number of --soak-window {w} s windows"
        ));
    }
    if whole < 2.0 {
        return Err(format!(
            "--soak {s} s is less than two --soak-window {w} s windows (the RSS drift is \
             measured after the first)"
        ));
    }
    Ok(whole as u64)
}

/// The resident set size in bytes from the text of /proc/PID/status (its `VmRSS:` line, kB).
pub fn vm_rss(status: &str) -> Option<u64> {
    let line = status.lines().find_map(|l| l.strip_prefix("VmRSS:"))?;
    let kib: u64 = line.trim().strip_suffix("kB")?.trim().parse().ok()?;
    kib.checked_mul(1024)
}

/// What one window measured.
#[derive(Debug, Clone, PartialEq)]
pub struct Window {
    /// 1 for the first.
    pub index: u64,
    /// sim-arm's figures of the window; `None` when no status of it was heard (a window the
    /// bench missed; its losses are still in the whole run's count).
    pub round_trips: Option<WindowFigures>,
    /// Per process (in the order of the soak's process list): RSS in bytes at the end of the
    /// window, `None` if it could not be read (or the window was missed).
    pub rss: Vec<Option<u64>>,
}

/// One process's RSS after the first window.
#[derive(Debug, Clone, PartialEq)]
pub struct Drift {
    pub process: String,
    /// Bytes at the end of the first window.
    pub first: Option<u64>,
    /// Bytes at the end of the last window.
    pub last: Option<u64>,
    /// Largest RSS of the later windows minus `first`, bytes (negative: it shrank).
    pub peak_growth: Option<i64>,
    /// A later window (not missed) where its RSS could not be read, if any.
    pub unread_in: Option<u64>,
}

impl Drift {
    pub fn grew_too_much(&self) -> bool {
        self.peak_growth
            .is_some_and(|g| g > RSS_GROWTH_LIMIT as i64)
    }

    /// Not judged: its RSS was not read at the end of the first window or of a later one.
    pub fn unmeasured(&self) -> bool {
        self.first.is_none() || self.unread_in.is_some()
    }

    /// Last minus first, bytes.
    pub fn drift(&self) -> Option<i64> {
        Some(self.last? as i64 - self.first? as i64)
    }
}

/// The soak's outcome.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Round trips lost over the whole run (sim-arm's `rt_lost` at the stop, or the sum of
    /// the windows' if larger).
    pub lost: u64,
    /// The windows with losses.
    pub windows_with_loss: Vec<u64>,
    /// Windows without figures (missed by the bench).
    pub windows_missed: Vec<u64>,
    pub drift: Vec<Drift>,
}

impl Verdict {
    /// Judges `windows` (in order, the first first) of the processes `processes` (the order
    /// of each window's `rss`), with `whole_run_lost` from sim-arm's final status.
    pub fn judge(processes: &[String], windows: &[Window], whole_run_lost: u64) -> Verdict {
        let windows_lost: u64 = windows
            .iter()
            .filter_map(|w| w.round_trips.map(|f| f.lost))
            .sum();
        let first = windows.first();
        let drift = processes
            .iter()
            .enumerate()
            .map(|(k, name)| {
                let of = |w: &Window| w.rss.get(k).copied().flatten();
                let base = first.and_then(of);
                let later = windows.iter().skip(1);
                let peak = later.clone().filter_map(of).max();
                Drift {
                    process: name.clone(),
                    first: base,
                    last: windows.last().filter(|_| windows.len() > 1).and_then(of),
                    peak_growth: base.zip(peak).map(|(b, p)| p as i64 - b as i64),
                    unread_in: later
                        .filter(|w| w.round_trips.is_some() && of(w).is_none())
                        .map(|w| w.index)
                        .next(),
                }
            })
            .collect();
        Verdict {
            lost: whole_run_lost.max(windows_lost),
            windows_with_loss: windows
                .iter()
                .filter(|w| w.round_trips.is_some_and(|f| f.lost > 0))
                .map(|w| w.index)
                .collect(),
            windows_missed: windows
                .iter()
                .filter(|w| w.round_trips.is_none())
                .map(|w| w.index)
                .collect(),
            drift,
        }
    }

    pub fn passed(&self) -> bool {
        self.lost == 0
            && self
                .drift
                .iter()
                .all(|d| !d.grew_too_much() && !d.unmeasured())
    }

    /// 0 when it passed, else 1.
    pub fn exit_code(&self) -> i32 {
        if self.passed() { 0 } else { 1 }
    }

    /// "verdict: pass (…)" or "verdict: FAIL: …".
    pub fn line(&self) -> String {
        if self.passed() {
            return format!(
                "verdict: pass (no round trip lost; no process's RSS grew more than {} after \
                 window 1)",
                mib(RSS_GROWTH_LIMIT as i64)
            );
        }
        let mut why = Vec::new();
        if self.lost > 0 {
            let mut s = format!("{} round trips lost", self.lost);
            if !self.windows_with_loss.is_empty() {
                let list: Vec<String> = self.windows_with_loss.iter().map(u64::to_string).collect();
                let _ = write!(s, " (windows {})", list.join(", "));
            }
            why.push(s);
        }
        for d in &self.drift {
            if d.grew_too_much() {
                let g = d.peak_growth.unwrap_or(0);
                why.push(format!(
                    "{}'s RSS grew {g} bytes ({}) after window 1 (limit {RSS_GROWTH_LIMIT} \
                     bytes)",
                    d.process,
                    mib(g),
                ));
            }
            if d.first.is_none() {
                why.push(format!("{}'s RSS was not read after window 1", d.process));
            } else if let Some(w) = d.unread_in {
                why.push(format!("{}'s RSS was not read after window {w}", d.process));
            }
        }
        format!("verdict: FAIL: {}", why.join("; "))
    }

    /// "RSS after window 1 (largest growth / at the end): kinematics +0.004 / +0.000 MiB, …".
    pub fn drift_line(&self) -> String {
        let parts: Vec<String> = self
            .drift
            .iter()
            .map(|d| {
                let show = |v: Option<i64>| v.map_or("-".to_string(), signed_mib);
                format!(
                    "{} {} / {}",
                    d.process,
                    show(d.peak_growth),
                    show(d.drift())
                )
            })
            .collect();
        format!(
            "RSS drift after window 1 (largest growth / at the end, MiB): {}",
            parts.join(", ")
        )
    }
}

fn signed_mib(bytes: i64) -> String {
    format!("{:+.3}", bytes as f64 / (1 << 20) as f64)
}

fn mib(bytes: i64) -> String {
    format!("{:.3} MiB", bytes as f64 / (1 << 20) as f64)
}

/// Width of a process's RSS column.
fn column(name: &str) -> usize {
    name.len().max(16)
}

/// The header of the window table.
pub fn header(processes: &[String]) -> String {
    let mut s = String::from("  window  round trips   lost   p50 µs   p99 µs   max µs");
    for p in processes {
        let _ = write!(s, "  {p:<w$}", w = column(p));
    }
    s.trim_end().to_string()
}

/// One window's line: its round trips and each process's RSS (MiB, change since window 1).
pub fn row(processes: &[String], window: &Window, first: Option<&Window>) -> String {
    let mut s = match window.round_trips {
        Some(f) => format!(
            "  {:>6}  {:>11}  {:>5}  {:>7}  {:>7}  {:>7}",
            window.index, f.samples, f.lost, f.p50_us, f.p99_us, f.max_us
        ),
        None => format!(
            "  {:>6}  {:>11}  {:>5}  {:>7}  {:>7}  {:>7}",
            window.index, "not heard", "-", "-", "-", "-"
        ),
    };
    for (k, p) in processes.iter().enumerate() {
        let rss = window.rss.get(k).copied().flatten();
        let base = first.and_then(|f| f.rss.get(k).copied().flatten());
        let cell = match (rss, base) {
            (Some(r), Some(b)) => format!(
                "{:.3} ({})",
                r as f64 / (1 << 20) as f64,
                signed_mib(r as i64 - b as i64)
            ),
            (Some(r), None) => format!("{:.3}", r as f64 / (1 << 20) as f64),
            (None, _) => "-".into(),
        };
        let _ = write!(s, "  {cell:<w$}", w = column(p));
    }
    s.trim_end().to_string()
}

#[cfg(test)]
mod tests {
    use super::*;

    const MIB: u64 = 1 << 20;

    fn names() -> Vec<String> {
        vec!["planner".into(), "sim-arm".into()]
    }

    fn figures(index: u64, lost: u64) -> WindowFigures {
        WindowFigures {
            index,
            samples: 120_000,
            p50_us: 300,
            p99_us: 550,
            max_us: 2000,
            lost,
        }
    }

    fn window(index: u64, lost: u64, rss: [u64; 2]) -> Window {
        Window {
            index,
            round_trips: Some(figures(index, lost)),
            rss: rss.iter().map(|&r| Some(r)).collect(),
        }
    }

    #[test]
    fn a_steady_soak_passes() {
        // Growth during the first window does not count; up to 1 MiB after it is allowed.
        let w = [
            window(1, 0, [50 * MIB, 8 * MIB]),
            window(2, 0, [50 * MIB + MIB, 8 * MIB]),
            window(3, 0, [50 * MIB + 512 * 1024, 8 * MIB - 4096]),
        ];
        let v = Verdict::judge(&names(), &w, 0);
        assert!(v.passed(), "{v:?}");
        assert_eq!(v.exit_code(), 0);
        assert_eq!(v.drift[0].peak_growth, Some(MIB as i64));
        assert_eq!(v.drift[0].drift(), Some(512 * 1024));
        assert_eq!(v.drift[1].drift(), Some(-4096));
        assert!(v.line().starts_with("verdict: pass"), "{}", v.line());
    }

    #[test]
    fn one_lost_round_trip_fails() {
        let w = [
            window(1, 0, [MIB; 2]),
            window(2, 1, [MIB; 2]),
            window(3, 0, [MIB; 2]),
        ];
        let v = Verdict::judge(&names(), &w, 1);
        assert_eq!(v.exit_code(), 1);
        assert_eq!(v.windows_with_loss, [2]);
        assert_eq!(v.line(), "verdict: FAIL: 1 round trips lost (windows 2)");
        // Lost after the last window (heard only in the final whole-run count) fails too.
        let w = [window(1, 0, [MIB; 2]), window(2, 0, [MIB; 2])];
        let v = Verdict::judge(&names(), &w, 2);
        assert_eq!(v.exit_code(), 1);
        assert_eq!(v.line(), "verdict: FAIL: 2 round trips lost");
    }

    #[test]
    fn growth_over_one_mib_after_the_first_window_fails_even_if_it_shrinks_again() {
        let w = [
            window(1, 0, [10 * MIB, 8 * MIB]),
            window(2, 0, [10 * MIB, 8 * MIB + MIB + 1]),
            window(3, 0, [10 * MIB, 8 * MIB]),
        ];
        let v = Verdict::judge(&names(), &w, 0);
        assert_eq!(v.exit_code(), 1);
        assert!(v.drift[1].grew_too_much());
        assert_eq!(v.drift[1].drift(), Some(0));
        assert!(!v.drift[0].grew_too_much());
        assert_eq!(
            v.line(),
            "verdict: FAIL: sim-arm's RSS grew 1048577 bytes (1.000 MiB) after window 1 \
             (limit 1048576 bytes)"
        );
    }

    #[test]
    fn an_unread_rss_is_not_a_pass_and_a_missed_window_is_listed() {
        let mut w = vec![
            window(1, 0, [MIB; 2]),
            window(2, 0, [MIB; 2]),
            Window {
                index: 3,
                round_trips: None,
                rss: vec![None, None],
            },
            window(4, 0, [MIB; 2]),
        ];
        let v = Verdict::judge(&names(), &w, 0);
        assert!(v.passed(), "a missed window alone: {v:?}");
        assert_eq!(v.windows_missed, [3]);
        w[3].rss[0] = None;
        let v = Verdict::judge(&names(), &w, 0);
        assert_eq!(v.exit_code(), 1);
        assert_eq!(
            v.line(),
            "verdict: FAIL: planner's RSS was not read after window 4"
        );
    }

    #[test]
    fn windows_of_a_soak() {
        let s = Duration::from_secs_f64;
        assert_eq!(windows_of(s(600.0), s(60.0)), Ok(10));
        assert_eq!(windows_of(s(6.0), s(2.0)), Ok(3));
        assert_eq!(windows_of(s(7.5), s(2.5)), Ok(3));
        assert!(
            windows_of(s(0.3), s(0.1))
                .unwrap_err()
                .contains("shorter than 2 s")
        );
        assert!(
            windows_of(s(90.0), s(60.0))
                .unwrap_err()
                .contains("whole number")
        );
        assert!(windows_of(s(60.0), s(60.0)).unwrap_err().contains("two"));
    }

    #[test]
    fn rss_from_proc_status() {
        let text =
            "Name:\tdualarm-planner\nVmPeak:\t  20000 kB\nVmRSS:\t    5236 kB\nThreads:\t2\n";
        assert_eq!(vm_rss(text), Some(5236 * 1024));
        assert_eq!(vm_rss("Name:\tx\n"), None, "a kernel thread has no VmRSS");
        assert_eq!(vm_rss("VmRSS:\tlots kB\n"), None);
    }

    #[test]
    fn lines_of_the_table() {
        let p = names();
        let w1 = window(1, 0, [50 * MIB, 8 * MIB]);
        let w2 = window(2, 0, [50 * MIB + MIB / 2, 8 * MIB]);
        assert_eq!(
            header(&p),
            "  window  round trips   lost   p50 µs   p99 µs   max µs  planner           sim-arm"
        );
        assert_eq!(
            row(&p, &w2, Some(&w1)),
            "       2       120000      0      300      550     2000  50.500 (+0.500)   8.000 (+0.000)"
        );
        let v = Verdict::judge(&p, &[w1, w2], 0);
        assert_eq!(
            v.drift_line(),
            "RSS drift after window 1 (largest growth / at the end, MiB): planner +0.500 / +0.500, \
             sim-arm +0.000 / +0.000"
        );
    }
}
