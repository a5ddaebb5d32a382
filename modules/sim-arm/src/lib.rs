//! dualarm sim-arm module
