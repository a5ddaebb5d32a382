//! Safe Rust API over liblcm: typed publish/subscribe, poll loop support, event logs
