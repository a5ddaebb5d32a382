//! Angles with an explicit unit in configuration files.
//!
//! A file writes `Deg(90)` or `Rad(1.5708)` for one angle and `Deg([90, 90, -90])` for a
//! list; code only ever sees radians.

use serde::{Deserialize, Serialize};

/// One angle, unit explicit in the file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Angle {
    Deg(f64),
    Rad(f64),
}

impl Angle {
    /// The angle in radians.
    pub fn radians(self) -> f64 {
        match self {
            Angle::Deg(d) => d.to_radians(),
            Angle::Rad(r) => r,
        }
    }

    /// The number as written (for finiteness checks with the user's own value).
    pub fn written(self) -> f64 {
        match self {
            Angle::Deg(v) | Angle::Rad(v) => v,
        }
    }
}

/// A list of angles in one unit (joint vectors, limits).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Angles {
    Deg(Vec<f64>),
    Rad(Vec<f64>),
}

impl Angles {
    /// The angles in radians.
    pub fn radians(&self) -> Vec<f64> {
        match self {
            Angles::Deg(v) => v.iter().map(|d| d.to_radians()).collect(),
            Angles::Rad(v) => v.clone(),
        }
    }

    /// Number of angles.
    pub fn len(&self) -> usize {
        self.written().len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The numbers as written.
    pub fn written(&self) -> &[f64] {
        match self {
            Angles::Deg(v) | Angles::Rad(v) => v,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degrees_and_radians_parse_from_ron() {
        let a: Angle = ron::from_str("Deg(90)").unwrap();
        assert!((a.radians() - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        let l: Angles = ron::from_str("Deg([90, -90, 20.5])").unwrap();
        assert_eq!(l.len(), 3);
        assert!((l.radians()[1] + std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        let r: Angles = ron::from_str("Rad([1.0, -2])").unwrap();
        assert_eq!(r.radians(), vec![1.0, -2.0]);
        assert!(ron::from_str::<Angle>("Grad(3)").is_err());
    }
}
