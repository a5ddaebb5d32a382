//! Support shared by the integration tests: a schema-driven model of LCM values, the registry
//! of generated Rust types and drivers for lcm-gen's C, Java and Python output.

// Each test binary uses a different part of this module.
#![allow(dead_code)]

pub mod dynamic;
pub mod harness;
pub mod registry;

use lcmgen::Schema;

/// Index of a registry entry's type in the schema.
pub fn schema_index(schema: &Schema, type_name: &str) -> usize {
    schema
        .index_of(&lcmgen::TypeName::parse(type_name))
        .unwrap_or_else(|| panic!("{type_name} is not in the .lcm files"))
}

/// Deterministic random messages of type `i`: seed 0 with every variable array empty,
/// then random lengths 0..=5.
pub fn messages(schema: &Schema, i: usize, count: u64) -> Vec<dynamic::Value> {
    (0..count)
        .map(|seed| {
            let lengths = if seed == 0 {
                dynamic::Lengths::Zero
            } else {
                dynamic::Lengths::Random
            };
            let mut rng = dynamic::Rng(seed.wrapping_mul(0x1000_0000_01b3) ^ i as u64);
            dynamic::random_struct(schema, i, &mut rng, lengths)
        })
        .collect()
}
