//! dualarm arm-io module
