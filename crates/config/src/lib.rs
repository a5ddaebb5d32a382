//! Typed RON configuration of the dualarm stack: robot descriptions, scenarios, loading with precise errors
