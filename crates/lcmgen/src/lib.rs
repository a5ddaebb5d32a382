//! Parser for the LCM type language and a Rust code generator byte-compatible with lcm-gen
