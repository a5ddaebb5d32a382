//! Byte compatibility with the real lcm-gen 1.3.1: fingerprints and messages both ways
//! through its C code, its Java classes found by fingerprint with lcm-spy's
//! `LCMTypeDatabase`, and its Python classes. The tools are required: a missing one fails.

mod common;

use std::collections::{BTreeSet, HashMap};

use common::dynamic::{self, Value};
use common::harness::{self, JAVA_UNSUPPORTED};
use common::registry::{self, Entry};
use common::{messages, schema_index};

const SEEDS: u64 = 12;

fn entries() -> Vec<Entry> {
    registry::all()
}

#[test]
fn registry_covers_every_type_and_fingerprints_are_distinct() {
    let schema = harness::schema();
    let in_schema: BTreeSet<String> = schema
        .structs()
        .iter()
        .map(|s| s.name.to_string())
        .collect();
    let in_registry: BTreeSet<String> = entries().iter().map(|e| e.type_name.to_owned()).collect();
    assert_eq!(
        in_schema, in_registry,
        "every .lcm type must be in tests/common/registry.rs"
    );
    let mut seen = HashMap::new();
    for e in entries() {
        assert_eq!(
            e.fingerprint,
            schema.fingerprint(schema_index(schema, e.type_name)),
            "{}",
            e.type_name
        );
        // lcm-spy looks classes up by fingerprint: they must be unique for the Java check.
        if let Some(other) = seen.insert(e.fingerprint, e.type_name) {
            panic!(
                "{} and {other} share fingerprint {:#x}",
                e.type_name, e.fingerprint
            );
        }
    }
}

/// Rust-encoded messages of every type, with the model value they were made from.
fn rust_messages() -> Vec<(&'static str, Value, Vec<u8>)> {
    let schema = harness::schema();
    let mut out = Vec::new();
    for e in entries() {
        let i = schema_index(schema, e.type_name);
        for v in messages(schema, i, SEEDS) {
            let model_bytes = dynamic::encode(schema, &v);
            let (rust_bytes, debug) = (e.roundtrip)(&model_bytes).unwrap_or_else(|err| {
                panic!(
                    "{}: Rust cannot decode {}: {err}",
                    e.type_name,
                    dynamic::to_hex(&model_bytes)
                )
            });
            assert_eq!(
                rust_bytes, model_bytes,
                "{}: Rust re-encoding differs",
                e.type_name
            );
            assert_eq!(
                debug,
                dynamic::rust_debug(schema, &v),
                "{}: Rust decoded other values",
                e.type_name
            );
            out.push((e.type_name, v, rust_bytes));
        }
    }
    out
}

#[test]
fn rust_matches_the_model_for_every_type() {
    let msgs = rust_messages();
    assert_eq!(msgs.len() as u64, entries().len() as u64 * SEEDS);
    // The seeds reach both empty and non-empty variable arrays.
    let sizes: BTreeSet<usize> = msgs
        .iter()
        .filter(|m| m.0 == "dualarm.ee_state_t")
        .map(|m| m.2.len())
        .collect();
    assert!(sizes.len() > 3 && sizes.contains(&(8 + 44)), "{sizes:?}");
}

#[test]
fn fingerprints_match_lcm_gen_c() {
    let out = harness::pipe(
        &mut std::process::Command::new(harness::c_harness()),
        "FP\n",
    );
    let c: HashMap<&str, u64> = out
        .lines()
        .take_while(|l| *l != "END")
        .map(|l| {
            let (name, fp) = l.split_once(' ').expect("name fingerprint");
            (name, u64::from_str_radix(fp, 16).expect("hex"))
        })
        .collect();
    for e in entries() {
        assert_eq!(c.get(e.type_name), Some(&e.fingerprint), "{}", e.type_name);
    }
}

#[test]
fn fingerprints_match_lcm_gen_python() {
    let out = harness::python_run("FP\n");
    let py: HashMap<&str, &str> = out
        .lines()
        .take_while(|l| *l != "END")
        .filter_map(|l| l.split_once(' '))
        .collect();
    for e in entries() {
        assert_eq!(
            py.get(e.type_name).copied(),
            Some(format!("{:016x}", e.fingerprint).as_str()),
            "{}",
            e.type_name
        );
    }
}

#[test]
fn constants_match_lcm_gen_python() {
    let schema = harness::schema();
    let out = harness::python_run("CONST\n");
    let mut count = 0;
    for line in out.lines().take_while(|l| *l != "END") {
        let mut w = line.split(' ');
        let (ty, name, value) = (w.next().unwrap(), w.next().unwrap(), w.next().unwrap());
        let c = schema
            .get(ty)
            .unwrap()
            .constants
            .iter()
            .find(|c| c.name == name)
            .unwrap();
        let expected = match c.value {
            lcmgen::ConstValue::Int(v) => format!("i{v}"),
            lcmgen::ConstValue::Float(v) => format!("f{:016x}", v.to_bits()),
        };
        assert_eq!(value, expected, "{ty}.{name}");
        count += 1;
    }
    assert_eq!(
        count,
        schema
            .structs()
            .iter()
            .map(|s| s.constants.len())
            .sum::<usize>()
    );
}

#[test]
fn rust_encoded_messages_decode_and_reencode_in_c() {
    let schema = harness::schema();
    let msgs = rust_messages();
    let input: String = msgs
        .iter()
        .map(|(t, _, b)| format!("RT {t} {}\n", dynamic::to_hex(b)))
        .collect();
    let out = harness::pipe(
        &mut std::process::Command::new(harness::c_harness()),
        &input,
    );
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), msgs.len());
    for ((t, v, bytes), line) in msgs.iter().zip(lines) {
        let mut w = line.split(' ');
        assert_eq!(w.next(), Some("OK"), "{t}: C: {line}");
        assert_eq!(
            w.next(),
            Some(dynamic::to_hex(bytes).as_str()),
            "{t}: C re-encoded other bytes"
        );
        assert_eq!(
            w.next(),
            Some(dynamic::dump(schema, v).as_str()),
            "{t}: C decoded other values"
        );
    }
}

#[test]
fn c_encoded_messages_decode_in_rust_to_equal_values() {
    let schema = harness::schema();
    let entries = entries();
    let input: String = entries
        .iter()
        .flat_map(|e| (0..SEEDS).map(move |seed| format!("FILL {} {seed}\n", e.type_name)))
        .collect();
    let out = harness::pipe(
        &mut std::process::Command::new(harness::c_harness()),
        &input,
    );
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), entries.len() * SEEDS as usize);
    let mut nonempty = 0;
    for (k, line) in lines.iter().enumerate() {
        let e = &entries[k / SEEDS as usize];
        let mut w = line.split(' ');
        assert_eq!(w.next(), Some("OK"), "{}: C: {line}", e.type_name);
        let bytes = dynamic::from_hex(w.next().expect("hex"));
        let c_dump = w.next().expect("dump");
        let (again, debug) = (e.roundtrip)(&bytes)
            .unwrap_or_else(|err| panic!("{}: Rust cannot decode C's {line}: {err}", e.type_name));
        assert_eq!(
            again, bytes,
            "{}: Rust re-encoded C's message differently",
            e.type_name
        );
        let model = dynamic::decode(schema, schema_index(schema, e.type_name), &bytes)
            .expect("the model decodes C's bytes");
        assert_eq!(
            dynamic::dump(schema, &model),
            c_dump,
            "{}: the bytes do not hold C's values",
            e.type_name
        );
        assert_eq!(
            debug,
            dynamic::rust_debug(schema, &model),
            "{}: Rust decoded other values than C's",
            e.type_name
        );
        nonempty += usize::from(bytes.len() > 8 + e.min_body_size);
    }
    assert!(
        nonempty > lines.len() / 3,
        "C filled too few variable arrays"
    );
}

#[test]
fn java_finds_every_class_by_fingerprint_and_decodes_rust_messages() {
    let schema = harness::schema();
    let msgs: Vec<_> = rust_messages()
        .into_iter()
        .filter(|m| !JAVA_UNSUPPORTED.contains(&m.0))
        .collect();
    let input: Vec<String> = msgs.iter().map(|m| dynamic::to_hex(&m.2)).collect();
    let out = harness::java_run(&input);
    assert_eq!(out.len(), msgs.len(), "{out:?}");
    for ((t, v, bytes), line) in msgs.iter().zip(&out) {
        let mut w = line.split(' ');
        assert_eq!(w.next(), Some("OK"), "{t}: Java: {line}");
        let ty = lcmgen::TypeName::parse(t);
        let class = format!(
            "{}.{}",
            ty.package.as_deref().unwrap_or("lcmtypes"),
            ty.name
        );
        assert_eq!(
            w.next(),
            Some(class.as_str()),
            "{t}: LCMTypeDatabase found another class"
        );
        assert_eq!(
            w.next(),
            Some(dynamic::to_hex(bytes).as_str()),
            "{t}: Java re-encoded other bytes"
        );
        assert_eq!(
            w.next(),
            Some(dynamic::dump(schema, v).as_str()),
            "{t}: Java decoded other values"
        );
    }
}

#[test]
fn python_decodes_rust_messages_and_reencodes_them() {
    let schema = harness::schema();
    let msgs = rust_messages();
    let input: String = msgs
        .iter()
        .map(|m| format!("RT {}\n", dynamic::to_hex(&m.2)))
        .collect();
    let out = harness::python_run(&input);
    let lines: Vec<&str> = out
        .lines()
        .filter_map(|l| l.strip_prefix("RESULT "))
        .collect();
    assert_eq!(lines.len(), msgs.len());
    for ((t, v, bytes), line) in msgs.iter().zip(lines) {
        let mut w = line.split(' ');
        assert_eq!(w.next(), Some("OK"), "{t}: Python: {line}");
        assert_eq!(w.next(), Some(*t), "{t}: Python found another class");
        assert_eq!(
            w.next(),
            Some(dynamic::to_hex(bytes).as_str()),
            "{t}: Python re-encoded other bytes"
        );
        assert_eq!(
            w.next(),
            Some(dynamic::dump(schema, v).as_str()),
            "{t}: Python decoded other values"
        );
    }
}
