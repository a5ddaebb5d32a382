//! Hostile input for every generated decoder (lcmtypes and fixtures): random bytes, bit
//! flips, truncations, extensions and huge length fields. No input may panic, and no
//! allocation may exceed a constant factor of the input's size (the `array_len` guard).

mod common;

use common::dynamic::{self, Rng};
use common::registry::{self, Entry};
use common::{harness, messages, schema_index};
use dualarm_test_support::alloc::{CountingAllocator, measure};

// Records, per thread, the largest single allocation.
#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

/// Decoded memory may exceed the wire size by the in-memory size of an element whose
/// encoding is tiny: `[Vec<i16>; 3]` is 72 bytes, and an element of zero wire bytes is
/// counted as one.
fn allocation_bound(input: usize) -> usize {
    128 * input + 1024
}

/// Decodes `bytes`, checks the allocation bound, and checks that a successful decode
/// re-encodes to a message that decodes to the same value.
fn check(e: &Entry, bytes: &[u8]) -> bool {
    let (result, allocated) = measure(|| (e.decode)(bytes));
    let largest = allocated.largest;
    assert!(
        largest <= allocation_bound(bytes.len()),
        "{}: allocated {largest} bytes for an input of {}: {}",
        e.type_name,
        bytes.len(),
        dynamic::to_hex(bytes)
    );
    if !result {
        return false;
    }
    let (again, debug) = (e.roundtrip)(bytes).expect("decoded once");
    if !again.is_empty() {
        // Non-canonical booleans (any non-zero byte) re-encode as 1, so compare values.
        assert_eq!(again.len(), bytes.len(), "{}", e.type_name);
        let (again2, debug2) = (e.roundtrip)(&again).expect("a re-encoding decodes");
        assert_eq!(
            (again2, debug2),
            (again, debug),
            "{}: re-encoding is not stable",
            e.type_name
        );
    }
    true
}

fn seeded(e: &Entry, salt: u64) -> Rng {
    Rng(e.fingerprint ^ salt)
}

/// Every position below `len` for small messages, 192 random ones for large messages (some
/// fixtures nest to tens of kilobytes: all positions would take minutes in a debug build).
fn positions(rng: &mut Rng, start: usize, len: usize) -> Vec<usize> {
    if len - start <= 256 {
        (start..len).collect()
    } else {
        (0..192)
            .map(|_| start + rng.below((len - start) as u64) as usize)
            .collect()
    }
}

#[test]
fn truncated_and_extended_messages_are_errors() {
    let schema = harness::schema();
    for e in registry::all() {
        for v in messages(schema, schema_index(schema, e.type_name), 4) {
            let bytes = dynamic::encode(schema, &v);
            assert!(
                check(&e, &bytes),
                "{}: a valid message did not decode",
                e.type_name
            );
            let mut rng = seeded(&e, bytes.len() as u64);
            for k in positions(&mut rng, 0, bytes.len()) {
                assert!(
                    !check(&e, &bytes[..k]),
                    "{}: a {k}-byte prefix decoded",
                    e.type_name
                );
            }
            for extra in 1..8 {
                let mut longer = bytes.clone();
                longer.extend((0..extra).map(|_| rng.next() as u8));
                assert_eq!(
                    (e.decode_error)(&longer),
                    Some(lcmtypes::DecodeError::TrailingBytes { count: extra }),
                    "{}",
                    e.type_name
                );
            }
        }
    }
}

#[test]
fn hostile_length_fields_are_rejected_without_huge_allocations() {
    let schema = harness::schema();
    const HOSTILE32: [u32; 6] = [
        0x7fff_ffff,
        0xffff_ffff,
        0x8000_0000,
        0x0001_0000,
        0x0000_0100,
        0x0000_0041,
    ];
    let mut rejected = 0usize;
    for e in registry::all() {
        let mut rng = seeded(&e, 0x4057);
        for v in messages(schema, schema_index(schema, e.type_name), 4) {
            let bytes = dynamic::encode(schema, &v);
            // Every position of the body of small messages, so that every length field (of
            // any width) is hit.
            for offset in positions(&mut rng, 8, bytes.len()) {
                for value in HOSTILE32 {
                    let mut m = bytes.clone();
                    let end = (offset + 4).min(m.len());
                    m[offset..end].copy_from_slice(&value.to_be_bytes()[..end - offset]);
                    rejected += usize::from(!check(&e, &m));
                }
                let mut m = bytes.clone();
                let end = (offset + 8).min(m.len());
                m[offset..end]
                    .copy_from_slice(&0x7fff_ffff_ffff_ffffu64.to_be_bytes()[..end - offset]);
                rejected += usize::from(!check(&e, &m));
            }
        }
    }
    assert!(
        rejected > 1000,
        "the hostile values should mostly be rejected ({rejected})"
    );
}

#[test]
fn bit_flips_and_random_bytes_never_panic() {
    let schema = harness::schema();
    let (mut accepted, mut rejected) = (0usize, 0usize);
    for e in registry::all() {
        let mut rng = seeded(&e, 0x5eed);
        for v in messages(schema, schema_index(schema, e.type_name), 6) {
            let bytes = dynamic::encode(schema, &v);
            for _ in 0..64 {
                let mut m = bytes.clone();
                for _ in 0..1 + rng.below(3) {
                    let bit = rng.below(m.len() as u64 * 8) as usize;
                    m[bit / 8] ^= 1 << (bit % 8);
                }
                if check(&e, &m) {
                    accepted += 1
                } else {
                    rejected += 1
                }
            }
        }
        for _ in 0..200 {
            let mut m = e.fingerprint.to_be_bytes().to_vec();
            let len = rng.below(160) as usize;
            m.extend((0..len).map(|_| rng.next() as u8));
            if check(&e, &m) {
                accepted += 1
            } else {
                rejected += 1
            }
        }
    }
    // Both outcomes occur: flips of plain values still decode, flips of lengths do not.
    assert!(
        accepted > 100 && rejected > 100,
        "accepted {accepted}, rejected {rejected}"
    );
}

#[test]
fn wrong_fingerprint_is_rejected() {
    for e in registry::all() {
        let mut bytes = (e.default_encoded)();
        bytes[7] ^= 1;
        assert!(
            matches!(
                (e.decode_error)(&bytes),
                Some(lcmtypes::DecodeError::BadFingerprint { .. })
            ),
            "{}",
            e.type_name
        );
    }
}
