//! Support for the launch-level integration tests in `tests/`: separate processes over LCM.
//!
//! Layout: [`run`] starts `dualarm launch` as a child with a hard deadline (its whole process
//! tree is killed if the test fails or times out) on a per-test udpm port, from a repository
//! launch file rewritten for the test ([`run::DerivedLaunch`]), and sends operator commands; [`log`] reads a
//! recorded LCM log into decoded messages by channel and recovers the run's configuration
//! from LAUNCH_CONFIG; [`compare`] compares two runs' messages seq by seq (the fields that
//! differ between launches cleared); [`checks`] verifies the thesis's properties from the recorded
//! messages themselves (formation error inside the prescribed bounds at every step, goals
//! reached, clearances, joint limits), independently of what the planner reported;
//! [`listen`] is the test's own listener on a run's URL, waiting on events it hears; [`netns`]
//! makes two "hosts" of network namespaces for the launches across hosts.

pub mod checks;
pub mod compare;
pub mod listen;
pub mod log;
pub mod netns;
pub mod run;
