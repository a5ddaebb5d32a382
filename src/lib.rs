//! Support code for the launch-level integration tests in `tests/` (separate processes over LCM).
