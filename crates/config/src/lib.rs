//! Typed RON configuration of the dualarm stack.
//!
//! Layout: [`load()`] reads and deserializes a RON file into any serde type and turns every
//! failure into a [`ConfigError`] that names the file, line, column and key; [`Validator`]
//! collects semantic errors (ranges, ordering, feasibility) after parsing and locates their
//! key in the source text; [`units`] holds the explicit-unit angle types used in files
//! (`Deg(90)`, `Rad(1.5708)`); [`duration`] checks durations from users against their range
//! ([`SecondsRange`], for files and flags alike); [`robot`] holds robot descriptions (arms as
//! modified-DH chains with joint limits, [`load_robot`]). Everything downstream of loading is SI (radians, metres).
//! Paths inside a config file are relative to that file ([`resolve_path`]). [`overrides`]
//! changes one value of a file's text (`--set`) as [`FileSet`] reads it, located by
//! [`ron_tree`], a structural view of RON text with byte spans.

pub mod duration;
pub mod load;
pub mod overrides;
pub mod robot;
pub mod ron_tree;
pub mod scenario;
pub mod units;

pub use duration::SecondsRange;
pub use load::{
    ConfigError, FileSet, LoadedFile, Validator, load, load_str, normalize_path, resolve_path,
};
pub use robot::{Arm, JointLimits, Link, ObstacleExclusion, Robot, RobotDescription, load_robot};
pub use scenario::{Scenario, ScenarioFile, TaskAxes};
pub use units::{Angle, Angles};
