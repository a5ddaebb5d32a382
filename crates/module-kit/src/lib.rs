//! The dualarm module runtime: contract, lifecycle, poll loop, config loading, status, signals
