//! dualarm joint-resolution module
