//! The dualarm command: launch, stop, status, plot, replay, spy, export, bench
