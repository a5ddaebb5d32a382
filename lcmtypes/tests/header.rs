//! The stack's message header and the previous message set: every top-level type starts with
//! `utime, stack_id` (and the seq-carrying ones go on with `instance, seq`), so that
//! `lcmtypes::header` reads them at fixed offsets; and a message of an older set (before stack
//! ids, `lcmtypes/legacy/`; before link clearance, `lcmtypes/legacy/before-clearance/`; before hosts,
//! `lcmtypes/legacy/before-hosts/`) is named
//! by `lcmtypes::legacy`, never decoded as a current type.

mod common;

use std::collections::BTreeSet;
use std::path::Path;

use common::{dynamic, registry, schema_index};
use lcmgen::{MemberType, Primitive, Schema};
use lcmtypes::Message;
use lcmtypes::dualarm::*;
use lcmtypes::{header, legacy};

fn dualarm_schema(dir: &Path) -> Schema {
    Schema::from_files(&lcmgen::lcm_files_in(dir).unwrap()).unwrap()
}

/// The types of a schema no other type nests: the ones published on a channel.
fn top_level(schema: &Schema) -> BTreeSet<String> {
    let nested: BTreeSet<String> = schema
        .structs()
        .iter()
        .flat_map(|s| &s.members)
        .filter_map(|m| match &m.ty {
            MemberType::Struct(t) => Some(t.to_string()),
            MemberType::Primitive(_) => None,
        })
        .collect();
    schema
        .structs()
        .iter()
        .map(|s| s.name.to_string())
        .filter(|n| !nested.contains(n))
        .collect()
}

fn member_names(schema: &Schema, name: &str) -> Vec<(String, MemberType)> {
    let s = &schema.structs()[schema_index(schema, name)];
    s.members
        .iter()
        .map(|m| (m.name.clone(), m.ty.clone()))
        .collect()
}

#[test]
fn every_top_level_type_starts_with_utime_and_stack_id() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let schema = dualarm_schema(dir);
    let int64 = MemberType::Primitive(Primitive::Int64);
    let tops = top_level(&schema);
    assert_eq!(tops.len(), header::STACK_TYPES.len(), "{tops:?}");
    for name in &tops {
        let i = schema_index(&schema, name);
        let fingerprint = schema.fingerprint(i);
        assert!(
            header::STACK_TYPES.contains(&fingerprint),
            "{name} is not in STACK_TYPES"
        );
        let members = member_names(&schema, name);
        assert_eq!(members[0], ("utime".into(), int64.clone()), "{name}");
        assert_eq!(members[1], ("stack_id".into(), int64.clone()), "{name}");
        let has_seq = members.iter().any(|(m, _)| m == "seq");
        assert_eq!(header::SEQ_TYPES.contains(&fingerprint), has_seq, "{name}");
        if has_seq {
            assert_eq!(members[2], ("instance".into(), int64.clone()), "{name}");
            assert_eq!(members[3], ("seq".into(), int64.clone()), "{name}");
        }
    }
}

#[test]
fn the_header_is_read_from_raw_bytes() {
    let seq_messages: Vec<Vec<u8>> = vec![
        ArmStatus {
            stack_id: -11,
            instance: 12,
            seq: 13,
            ..Default::default()
        }
        .encode()
        .unwrap(),
        ArmCommand {
            stack_id: -11,
            instance: 12,
            seq: 13,
            ..Default::default()
        }
        .encode()
        .unwrap(),
        EeState {
            stack_id: -11,
            instance: 12,
            seq: 13,
            ..Default::default()
        }
        .encode()
        .unwrap(),
        EeVelocityCommand {
            stack_id: -11,
            instance: 12,
            seq: 13,
            ..Default::default()
        }
        .encode()
        .unwrap(),
        PlannerStatus {
            stack_id: -11,
            instance: 12,
            seq: 13,
            ..Default::default()
        }
        .encode()
        .unwrap(),
        ResolutionStatus {
            stack_id: -11,
            instance: 12,
            seq: 13,
            ..Default::default()
        }
        .encode()
        .unwrap(),
    ];
    for bytes in &seq_messages {
        assert_eq!(header::stack_id(bytes), Some(-11));
        assert_eq!(header::instance(bytes), Some(12));
        assert_eq!(header::seq(bytes), Some(13));
    }
    let status = ModuleStatus {
        stack_id: 21,
        instance: 22,
        ..Default::default()
    }
    .encode()
    .unwrap();
    assert_eq!(header::stack_id(&status), Some(21));
    assert_eq!(header::seq(&status), None, "no seq in a module status");
    assert_eq!(
        header::instance(&status),
        None,
        "its instance is not at 24..32"
    );
    assert_eq!(header::stack_id(&status[..23]), None);
    // Writing the stack id in place: a stack type only.
    let mut bytes = seq_messages[0].clone();
    assert!(header::set_stack_id(&mut bytes, 99));
    assert_eq!(ArmStatus::decode(&bytes).unwrap().stack_id, 99);
    let mut other = vec![7u8; 40];
    assert!(!header::set_stack_id(&mut other, 99));
    assert_eq!(other, vec![7u8; 40]);
}

#[test]
fn messages_of_the_previous_set_are_named_and_never_decoded() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"));
    let current = dualarm_schema(dir);
    let current_fingerprints: BTreeSet<u64> = (0..current.structs().len())
        .map(|i| current.fingerprint(i))
        .collect();
    // Every type of each old set that was published (and changed) is named.
    for old in [
        dualarm_schema(&dir.join("legacy")),
        dualarm_schema(&dir.join("legacy").join("before-clearance")),
        dualarm_schema(&dir.join("legacy").join("before-hosts")),
    ] {
        for name in top_level(&old) {
            let i = schema_index(&old, &name);
            let fingerprint = old.fingerprint(i);
            assert!(
                !current_fingerprints.contains(&fingerprint),
                "{name}: every published type changed"
            );
            assert_eq!(legacy::older_type(fingerprint), Some(name.as_str()));
            // Real old encodings (the schema-driven model encodes the old layout).
            for v in common::messages(&old, i, 6) {
                let bytes = dynamic::encode(&old, &v);
                assert_eq!(legacy::older_format(&bytes), Some(name.as_str()));
                for e in registry::all() {
                    assert!(
                        !(e.decode)(&bytes),
                        "{name} (old) decoded as {}",
                        e.type_name
                    );
                }
            }
        }
    }
    // Today's messages are not taken for old ones.
    for e in registry::all() {
        assert_eq!(
            legacy::older_format(&(e.default_encoded)()),
            None,
            "{}",
            e.type_name
        );
    }
    assert_eq!(legacy::older_format(b"short"), None);
}
