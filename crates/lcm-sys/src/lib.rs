//! Raw bindgen bindings to liblcm (lcm.h, eventlog.h)
