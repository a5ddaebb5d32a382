//! Messages of any stack type, decoded by fingerprint into named scalar fields: the schema is
//! built at run time from the `.lcm` sources embedded at build time, so `dualarm export` and
//! `dualarm replay`'s field-by-field comparison follow the `.lcm` files without a line of
//! per-type code.
//!
//! Field names flatten the structure: an array element appends `_<index>` per dimension and a
//! nested struct appends `_<member>`: `velocity_0_2` (`velocity[0][2]`), `arms_1_position_0`
//! (`arms[1].position[0]`), `arms_0_jacobian_5_6`. Each field also carries an ordering key
//! (member positions and indices), so fields of messages with different array lengths merge
//! into one column order: the declaration order, then the index order.

use std::collections::HashMap;
use std::sync::OnceLock;

use lcmgen::{Dimension, MemberType, Primitive, Schema, Struct};

mod sources {
    include!(concat!(env!("OUT_DIR"), "/lcm_sources.rs"));
}

pub use sources::LCM_SOURCES;

/// One leaf value.
#[derive(Debug, Clone, PartialEq)]
pub enum Scalar {
    Int(i64),
    F32(f32),
    F64(f64),
    Bool(bool),
    Str(String),
}

impl Scalar {
    /// The value as a number (booleans 0/1); `None` for strings.
    pub fn as_f64(&self) -> Option<f64> {
        match *self {
            Scalar::Int(v) => Some(v as f64),
            Scalar::F32(v) => Some(v.into()),
            Scalar::F64(v) => Some(v),
            Scalar::Bool(v) => Some(if v { 1.0 } else { 0.0 }),
            Scalar::Str(_) => None,
        }
    }
}

impl std::fmt::Display for Scalar {
    /// Numbers at full precision: `{:?}` of a float is the shortest text that parses back to
    /// the same value (with an exponent for very large or small magnitudes); booleans 0/1.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Scalar::Int(v) => write!(f, "{v}"),
            Scalar::F32(v) => write!(f, "{v:?}"),
            Scalar::F64(v) => write!(f, "{v:?}"),
            Scalar::Bool(v) => f.write_str(if *v { "1" } else { "0" }),
            Scalar::Str(s) => f.write_str(s),
        }
    }
}

/// A leaf of a decoded message: its flattened name, its ordering key, its value.
#[derive(Debug, Clone, PartialEq)]
pub struct Field {
    pub name: String,
    /// Member positions and array indices from the outermost struct in: sorting by it gives
    /// declaration order, then index order.
    pub key: Vec<u32>,
    pub value: Scalar,
}

/// Why bytes did not decode.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    #[error("shorter than a fingerprint ({0} bytes)")]
    NoFingerprint(usize),
    #[error("fingerprint {0:#018x} is no stack type")]
    UnknownType(u64),
    /// A type of the previous message set (`lcmtypes::legacy`): known, but not decoded.
    #[error("{0}: {note}", note = lcmtypes::legacy::NOTE)]
    OlderFormat(&'static str),
    #[error("{type_name}: truncated at byte {at} reading {field}")]
    Truncated {
        type_name: String,
        field: String,
        at: usize,
    },
    #[error("{type_name}: {field}: length {len} is negative or larger than the message")]
    BadLength {
        type_name: String,
        field: String,
        len: i64,
    },
    #[error("{type_name}: {extra} bytes left after the last field")]
    TrailingBytes { type_name: String, extra: usize },
}

/// The stack's message types, indexed by fingerprint.
pub struct Types {
    schema: Schema,
    by_fingerprint: HashMap<u64, usize>,
}

/// A decoded message: its type and fields in wire order.
#[derive(Debug, Clone)]
pub struct Decoded {
    pub type_index: usize,
    pub fields: Vec<Field>,
}

impl Types {
    /// The types of `lcmtypes/*.lcm` as embedded in this binary.
    pub fn stack() -> Result<&'static Types, String> {
        static TYPES: OnceLock<Result<Types, String>> = OnceLock::new();
        TYPES
            .get_or_init(|| Types::from_sources(LCM_SOURCES).map_err(|e| e.to_string()))
            .as_ref()
            .map_err(|e| format!("the embedded .lcm sources: {e}"))
    }

    pub fn from_sources(sources: &[(&str, &str)]) -> Result<Types, lcmgen::Error> {
        let schema = Schema::from_sources(sources)?;
        let by_fingerprint = (0..schema.structs().len())
            .map(|i| (schema.fingerprint(i), i))
            .collect();
        Ok(Types {
            schema,
            by_fingerprint,
        })
    }

    pub fn schema(&self) -> &Schema {
        &self.schema
    }

    /// `dualarm.ee_state_t` for a type index.
    pub fn type_name(&self, index: usize) -> String {
        self.schema.structs()[index].name.to_string()
    }

    /// The type of a message, from its first 8 bytes.
    pub fn type_of(&self, data: &[u8]) -> Result<usize, DecodeError> {
        let fingerprint =
            lcm_codec::peek_fingerprint(data).ok_or(DecodeError::NoFingerprint(data.len()))?;
        match self.by_fingerprint.get(&fingerprint) {
            Some(&i) => Ok(i),
            None => Err(lcmtypes::legacy::older_format(data).map_or(
                DecodeError::UnknownType(fingerprint),
                DecodeError::OlderFormat,
            )),
        }
    }

    /// Decodes a whole message into its leaves. Every count is checked against the bytes left
    /// before anything is allocated, and trailing bytes are an error.
    pub fn decode(&self, data: &[u8]) -> Result<Decoded, DecodeError> {
        let type_index = self.type_of(data)?;
        let s = &self.schema.structs()[type_index];
        let mut reader = Reader {
            data,
            at: 8,
            type_name: s.name.to_string(),
        };
        let mut fields = Vec::new();
        let mut key = Vec::new();
        self.decode_struct(s, "", &mut key, &mut reader, &mut fields)?;
        if reader.at != data.len() {
            return Err(DecodeError::TrailingBytes {
                type_name: reader.type_name,
                extra: data.len() - reader.at,
            });
        }
        Ok(Decoded { type_index, fields })
    }

    fn decode_struct(
        &self,
        s: &Struct,
        prefix: &str,
        key: &mut Vec<u32>,
        r: &mut Reader<'_>,
        out: &mut Vec<Field>,
    ) -> Result<(), DecodeError> {
        // Integer members decoded so far: the sizes of later variable dimensions.
        let mut lengths: Vec<(&str, i64)> = Vec::new();
        for (m_index, m) in s.members.iter().enumerate() {
            let name = format!("{prefix}{}", m.name);
            key.push(m_index as u32);
            let mut sizes = Vec::with_capacity(m.dims.len());
            for d in &m.dims {
                sizes.push(match d {
                    Dimension::Fixed { size, .. } => *size,
                    Dimension::Variable { member } => {
                        let len = lengths
                            .iter()
                            .find(|(n, _)| n == member)
                            .map_or(-1, |(_, v)| *v);
                        // Every element takes at least one byte.
                        if len < 0 || len as usize > r.remaining() {
                            return Err(DecodeError::BadLength {
                                type_name: r.type_name.clone(),
                                field: name,
                                len,
                            });
                        }
                        len as usize
                    }
                });
            }
            let before = out.len();
            self.decode_array(&m.ty, &sizes, &name, key, r, out)?;
            if m.dims.is_empty()
                && let Some(Field {
                    value: Scalar::Int(v),
                    ..
                }) = out.get(before)
            {
                lengths.push((m.name.as_str(), *v));
            }
            key.pop();
        }
        Ok(())
    }

    fn decode_array(
        &self,
        ty: &MemberType,
        sizes: &[usize],
        name: &str,
        key: &mut Vec<u32>,
        r: &mut Reader<'_>,
        out: &mut Vec<Field>,
    ) -> Result<(), DecodeError> {
        let Some((&n, rest)) = sizes.split_first() else {
            return self.decode_one(ty, name, key, r, out);
        };
        for i in 0..n {
            key.push(i as u32);
            self.decode_array(ty, rest, &format!("{name}_{i}"), key, r, out)?;
            key.pop();
        }
        Ok(())
    }

    fn decode_one(
        &self,
        ty: &MemberType,
        name: &str,
        key: &mut Vec<u32>,
        r: &mut Reader<'_>,
        out: &mut Vec<Field>,
    ) -> Result<(), DecodeError> {
        let p = match ty {
            MemberType::Struct(t) => {
                let Some(i) = self.schema.index_of(t) else {
                    // Schema::new rejects unknown member types.
                    return Err(DecodeError::UnknownType(0));
                };
                let s = &self.schema.structs()[i];
                return self.decode_struct(s, &format!("{name}_"), key, r, out);
            }
            MemberType::Primitive(p) => *p,
        };
        let value = match p {
            Primitive::Int8 => Scalar::Int(i8::from_be_bytes(r.take::<1>(name)?).into()),
            Primitive::Byte => Scalar::Int(u8::from_be_bytes(r.take::<1>(name)?).into()),
            Primitive::Boolean => Scalar::Bool(r.take::<1>(name)?[0] != 0),
            Primitive::Int16 => Scalar::Int(i16::from_be_bytes(r.take::<2>(name)?).into()),
            Primitive::Int32 => Scalar::Int(i32::from_be_bytes(r.take::<4>(name)?).into()),
            Primitive::Int64 => Scalar::Int(i64::from_be_bytes(r.take::<8>(name)?)),
            Primitive::Float => Scalar::F32(f32::from_be_bytes(r.take::<4>(name)?)),
            Primitive::Double => Scalar::F64(f64::from_be_bytes(r.take::<8>(name)?)),
            Primitive::String => {
                let len = i32::from_be_bytes(r.take::<4>(name)?);
                if len < 1 || len as usize > r.remaining() {
                    return Err(DecodeError::BadLength {
                        type_name: r.type_name.clone(),
                        field: name.to_string(),
                        len: len.into(),
                    });
                }
                let bytes = r.bytes(len as usize, name)?;
                // The length counts the terminating NUL. LCM strings are bytes; Java reads
                // them as Latin-1, so any byte maps to one character.
                let text = &bytes[..bytes.len() - 1];
                Scalar::Str(match std::str::from_utf8(text) {
                    Ok(s) => s.to_string(),
                    Err(_) => text.iter().map(|&b| b as char).collect(),
                })
            }
        };
        out.push(Field {
            name: name.to_string(),
            key: key.clone(),
            value,
        });
        Ok(())
    }
}

struct Reader<'a> {
    data: &'a [u8],
    at: usize,
    type_name: String,
}

impl Reader<'_> {
    fn remaining(&self) -> usize {
        self.data.len() - self.at
    }

    fn bytes(&mut self, n: usize, field: &str) -> Result<&[u8], DecodeError> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.data.len());
        let Some(end) = end else {
            return Err(DecodeError::Truncated {
                type_name: self.type_name.clone(),
                field: field.to_string(),
                at: self.at,
            });
        };
        let out = &self.data[self.at..end];
        self.at = end;
        Ok(out)
    }

    fn take<const N: usize>(&mut self, field: &str) -> Result<[u8; N], DecodeError> {
        let b = self.bytes(N, field)?;
        let mut out = [0u8; N];
        out.copy_from_slice(b);
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lcmtypes::Message;
    use lcmtypes::dualarm::{EeArmState, EeState, EeVelocityCommand, ModuleStatus};

    fn value<'a>(fields: &'a [Field], name: &str) -> &'a Scalar {
        &fields
            .iter()
            .find(|f| f.name == name)
            .unwrap_or_else(|| panic!("no field {name}"))
            .value
    }

    #[test]
    fn every_embedded_type_has_the_generated_fingerprint() {
        let types = Types::stack().unwrap();
        for (name, fp) in [
            ("dualarm.ee_state_t", EeState::FINGERPRINT),
            (
                "dualarm.ee_velocity_command_t",
                EeVelocityCommand::FINGERPRINT,
            ),
            ("dualarm.module_status_t", ModuleStatus::FINGERPRINT),
        ] {
            let i = types
                .schema()
                .index_of(&lcmgen::TypeName::parse(name))
                .unwrap();
            assert_eq!(types.schema().fingerprint(i), fp, "{name}");
        }
        assert_eq!(types.schema().structs().len(), LCM_SOURCES.len());
    }

    #[test]
    fn nested_and_two_dimensional_arrays_flatten_with_their_indices() {
        let arm = |k: f64| EeArmState {
            arm_name: format!("arm{k}"),
            arm_seq: 7,
            position: [k, k + 0.5, -k],
            orientation: [1.0, 0.0, 0.0, 0.0],
            num_joints: 2,
            joint_position: vec![0.1 * k, 0.2 * k],
            jacobian: std::array::from_fn(|r| vec![r as f64 + k, -(r as f64) - k]),
            ..Default::default()
        };
        let msg = EeState {
            utime: 123,
            stack_id: 5,
            instance: 6,
            seq: -4,
            host_utime: 9,
            num_arms: 2,
            arms: vec![arm(1.0), arm(2.0)],
        };
        let d = Types::stack()
            .unwrap()
            .decode(&msg.encode().unwrap())
            .unwrap();
        assert_eq!(value(&d.fields, "seq"), &Scalar::Int(-4));
        assert_eq!(
            value(&d.fields, "arms_1_arm_name"),
            &Scalar::Str("arm2".into())
        );
        assert_eq!(value(&d.fields, "arms_1_position_1"), &Scalar::F64(2.5));
        assert_eq!(value(&d.fields, "arms_0_jacobian_5_1"), &Scalar::F64(-6.0));
        // 6 top-level scalars; per arm 5 + 3 + 4 + 1 + 2 + 12.
        assert_eq!(d.fields.len(), 6 + 2 * 27);
        let mut keys: Vec<&Vec<u32>> = d.fields.iter().map(|f| &f.key).collect();
        let wire_order = keys.clone();
        keys.sort();
        assert_eq!(keys, wire_order, "keys sort in wire order");
    }

    #[test]
    fn truncated_or_padded_bytes_are_errors_not_panics() {
        let types = Types::stack().unwrap();
        let cmd = EeVelocityCommand {
            num_arms: 1,
            velocity: vec![[1.0, 2.0, 3.0]],
            ..Default::default()
        };
        let bytes = cmd.encode().unwrap();
        for n in 0..bytes.len() {
            assert!(types.decode(&bytes[..n]).is_err(), "{n} bytes");
        }
        let mut padded = bytes.clone();
        padded.push(0);
        assert!(matches!(
            types.decode(&padded),
            Err(DecodeError::TrailingBytes { extra: 1, .. })
        ));
        // A count far beyond the message.
        let mut huge = bytes;
        // num_arms, after the fingerprint and five int64 (utime, stack_id, instance, seq,
        // host_utime).
        huge[48..52].copy_from_slice(&i32::MAX.to_be_bytes());
        assert!(matches!(
            types.decode(&huge),
            Err(DecodeError::BadLength { .. })
        ));
    }

    #[test]
    fn floats_print_at_full_precision() {
        for x in [0.1, 1.0 / 3.0, -2.5e-300, 1.7976931348623157e308, 5e-324] {
            let text = Scalar::F64(x).to_string();
            assert_eq!(
                text.parse::<f64>().unwrap().to_bits(),
                x.to_bits(),
                "{text}"
            );
        }
        assert_eq!(Scalar::F32(0.1).to_string().parse::<f32>().unwrap(), 0.1f32);
    }
}
