//! Durations from users (config files, launch files, command-line flags): a number of seconds
//! checked against its range before it becomes a [`Duration`], so that no value (1e300, inf,
//! NaN, −1) reaches `Duration::from_secs_f64` (which panics) or an `Instant` addition (which
//! overflows). Every duration has an upper bound; the bounds are in docs/formats.md.

use std::fmt;
use std::time::Duration;

/// The seconds a duration may take: `(0, max]`, or `[0, max]` when zero means something.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SecondsRange {
    pub zero_allowed: bool,
    pub max: f64,
}

impl SecondsRange {
    /// `(0, max]`.
    pub const fn positive(max: f64) -> Self {
        SecondsRange {
            zero_allowed: false,
            max,
        }
    }

    /// `[0, max]`.
    pub const fn non_negative(max: f64) -> Self {
        SecondsRange {
            zero_allowed: true,
            max,
        }
    }

    pub fn contains(self, seconds: f64) -> bool {
        seconds.is_finite()
            && seconds <= self.max
            && (seconds > 0.0 || (self.zero_allowed && seconds == 0.0))
    }

    /// `seconds` as a [`Duration`], or why not ("must be in (0, 3600] s, got inf").
    pub fn check(self, seconds: f64) -> Result<Duration, String> {
        if !self.contains(seconds) {
            return Err(format!("must be in {self} s, got {seconds:?}"));
        }
        Duration::try_from_secs_f64(seconds).map_err(|e| format!("{seconds} s: {e}"))
    }

    /// A command-line value: a number of seconds in the range.
    pub fn parse(self, text: &str) -> Result<Duration, String> {
        let seconds: f64 = text
            .trim()
            .parse()
            .map_err(|_| format!("`{text}` is not a number of seconds"))?;
        self.check(seconds)
    }
}

impl fmt::Display for SecondsRange {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let open = if self.zero_allowed { '[' } else { '(' };
        write!(f, "{open}0, {}]", self.max)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_finite_values_in_range_become_durations() {
        let r = SecondsRange::positive(3600.0);
        assert_eq!(r.check(2.5), Ok(Duration::from_millis(2500)));
        assert_eq!(r.check(3600.0), Ok(Duration::from_secs(3600)));
        for bad in [
            0.0,
            -1.0,
            -0.0,
            3600.5,
            1e20,
            1e300,
            f64::INFINITY,
            f64::NAN,
        ] {
            let e = r.check(bad).unwrap_err();
            assert!(e.starts_with("must be in (0, 3600] s, got"), "{bad}: {e}");
        }
        let z = SecondsRange::non_negative(1.0);
        assert_eq!(z.check(0.0), Ok(Duration::ZERO));
        assert!(z.check(-1e-9).unwrap_err().contains("[0, 1]"));
    }

    #[test]
    fn flags_parse_or_say_why() {
        let r = SecondsRange::positive(60.0);
        assert_eq!(r.parse(" 1.5 "), Ok(Duration::from_millis(1500)));
        assert_eq!(
            r.parse("abc").unwrap_err(),
            "`abc` is not a number of seconds"
        );
        for bad in ["1e300", "inf", "nan", "-1", "0"] {
            assert!(
                r.parse(bad).unwrap_err().contains("must be in (0, 60] s"),
                "{bad}"
            );
        }
    }
}
