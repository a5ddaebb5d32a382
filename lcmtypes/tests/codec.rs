//! The typed API of the generated structs: known bytes, defaults, length checks, constants.

mod common;

use lcmgen_fixtures::fx;
use lcmtypes::dualarm::{ArmStatus, EeArmState, EeState, EeVelocityCommand, ModuleStatus};
use lcmtypes::{DecodeError, EncodeError, Message};

fn hex(s: &str) -> Vec<u8> {
    common::dynamic::from_hex(&s.replace(' ', ""))
}

#[test]
fn point_encodes_as_in_lcm_md() {
    let p = fx::Point {
        x: 1.0,
        y: -2.5,
        z: 0.001,
    };
    let bytes = p.encode().unwrap();
    assert_eq!(
        bytes,
        hex("ae7e5fba5eeca11e 3ff0000000000000 c004000000000000 3f50624dd2f1a9fc")
    );
    assert_eq!(fx::Point::decode(&bytes).unwrap(), p);
    assert_eq!(fx::Empty::FINGERPRINT, 0x0000_0000_2468_acf0);
    assert_eq!(fx::Empty {}.encode().unwrap(), hex("000000002468acf0"));
}

#[test]
fn defaults_encode_to_the_minimum_size_and_decode_back() {
    for e in common::registry::all() {
        assert_eq!((e.default_body_size)(), e.min_body_size, "{}", e.type_name);
        let bytes = (e.default_encoded)();
        assert_eq!(bytes.len(), 8 + e.min_body_size, "{}", e.type_name);
        let (again, _) = (e.roundtrip)(&bytes).unwrap();
        assert_eq!(again, bytes, "{}", e.type_name);
    }
    // String "" is 5 bytes: 3 strings and 8 integers.
    assert_eq!(
        lcmgen_fixtures::fx::Keywords::MIN_BODY_SIZE,
        4 + 8 + 5 + 1 + 1 + 2 + 2
    );
}

fn arm(name: &str, joints: usize, k: f64) -> EeArmState {
    EeArmState {
        arm_name: name.to_owned(),
        arm_seq: 41,
        arm_utime: 1_000_000,
        arm_instance: 9,
        arm_flags: ArmStatus::FLAG_VELOCITY_LIMITED,
        position: [0.1 * k, 0.2, 0.3],
        orientation: [1.0, 0.0, 0.0, 0.0],
        num_joints: joints as i32,
        joint_position: (0..joints).map(|j| j as f64 * k).collect(),
        jacobian: std::array::from_fn(|r| (0..joints).map(|j| (r * 10 + j) as f64 * k).collect()),
    }
}

#[test]
fn ee_state_round_trips_and_sizes_agree() {
    let s = EeState {
        utime: 123,
        stack_id: -5,
        instance: 6,
        seq: 7,
        host_utime: 456,
        num_arms: 2,
        arms: vec![arm("left_arm", 7, 1.0), arm("right_arm", 7, -1.0)],
    };
    let bytes = s.encode().unwrap();
    assert_eq!(bytes.len(), s.encoded_size());
    // 44 fixed bytes, then per arm: 93 minimum + name + 7 joints + 6 x 7 Jacobian entries.
    assert_eq!(
        bytes.len(),
        8 + 44 + 2 * (93 + 8 * 7 + 8 * 42) + "left_arm".len() + "right_arm".len()
    );
    assert_eq!(EeState::decode(&bytes).unwrap(), s);
    let mut buf = vec![0xaa; 3];
    s.encode_into(&mut buf).unwrap();
    assert_eq!(buf, bytes);
}

#[test]
fn length_fields_are_checked_not_derived() {
    let mismatch = |r: Result<Vec<u8>, EncodeError>| match r {
        Err(EncodeError::LengthMismatch {
            field,
            length_field,
            declared,
            actual,
        }) => (field, length_field, declared, actual),
        other => panic!("expected a length mismatch, got {other:?}"),
    };
    // Vec vs its length field.
    let mut a = arm("a", 3, 1.0);
    a.num_joints = 4;
    assert_eq!(mismatch(a.encode()), ("joint_position", "num_joints", 4, 3));
    // An inner Vec of jacobian[6][num_joints].
    let mut a = arm("a", 3, 1.0);
    a.jacobian[5].pop();
    assert_eq!(mismatch(a.encode()), ("jacobian", "num_joints", 3, 2));
    // Nested: the error comes from inside arms[].
    let s = EeState {
        num_arms: 1,
        arms: vec![a],
        ..Default::default()
    };
    assert_eq!(mismatch(s.encode()), ("jacobian", "num_joints", 3, 2));
    // velocity[num_arms][3]: the outer Vec.
    let v = EeVelocityCommand {
        num_arms: 2,
        velocity: vec![[0.0; 3]],
        ..Default::default()
    };
    assert_eq!(mismatch(v.encode()), ("velocity", "num_arms", 2, 1));
    // mat[n][m]: inner Vecs against m.
    let mut arrays = fx::Arrays {
        n: 1,
        m: 2,
        ..Default::default()
    };
    arrays.rows = vec![[0.0; 2]];
    arrays.cols = std::array::from_fn(|_| vec![0.0]);
    arrays.mat = vec![vec![1, 2, 3]];
    assert_eq!(mismatch(arrays.encode()), ("mat", "m", 2, 3));
    // A negative length is never right, not even for an empty Vec.
    let m = ModuleStatus {
        num_counters: -1,
        ..Default::default()
    };
    assert_eq!(
        mismatch(m.encode()),
        ("counter_name", "num_counters", -1, 0)
    );
    // A failed encode leaves the buffer empty.
    let mut buf = vec![1, 2, 3];
    assert!(m.encode_into(&mut buf).is_err());
    assert!(buf.is_empty());
}

#[test]
fn strings_with_nul_cannot_be_encoded() {
    let s = ArmStatus {
        arm_name: "a\0b".into(),
        ..Default::default()
    };
    assert_eq!(
        s.encode(),
        Err(EncodeError::NulInString { field: "arm_name" })
    );
}

#[test]
fn constants_are_associated_consts_with_lcm_types() {
    let watchdog: i32 = ArmStatus::FLAG_WATCHDOG;
    assert_eq!(watchdog, 2);
    let mode: i8 = ArmStatus::MODE_HARDWARE;
    assert_eq!(mode, 2);
    assert_eq!(
        (
            fx::Constants::I8_MIN,
            fx::Constants::I8_MAX,
            fx::Constants::I8_HEX
        ),
        (-128i8, 127i8, 127i8)
    );
    assert_eq!(
        (fx::Constants::I16_MIN, fx::Constants::I16_HEX),
        (i16::MIN, i16::MAX)
    );
    assert_eq!(
        (
            fx::Constants::I32_NEG,
            fx::Constants::I32_HEX,
            fx::Constants::I32_NEG_HEX
        ),
        (-1i32, 16, -16)
    );
    assert_eq!(
        (
            fx::Constants::I64_MAX,
            fx::Constants::I64_MIN,
            fx::Constants::I64_HEX
        ),
        (i64::MAX, -i64::MAX, i64::MAX)
    );
    let floats: [f32; 3] = [
        fx::Constants::F_ONE,
        fx::Constants::F_SMALL,
        fx::Constants::F_BIG,
    ];
    assert_eq!(floats, [1.0, 1e-5, 3.4e38]);
    let doubles: [f64; 5] = [
        fx::Constants::D_NEG,
        fx::Constants::D_HALF,
        fx::Constants::D_FIVE,
        fx::Constants::D_EXP,
        fx::Constants::D_PI,
    ];
    assert_eq!(doubles, [-2.5e-3, -0.5, 5.0, -1e-3, std::f64::consts::PI]);
    assert_eq!(fx::Commented::LIMIT - fx::Commented::LOWER, 20);
    assert_eq!(fx::Keywords::r#where, 3);
}

#[test]
fn keyword_fields_are_raw_identifiers() {
    let k = fx::Keywords {
        r#type: 1,
        r#fn: "f".into(),
        r#mod: 1,
        r#move: vec![2.0],
        ..Default::default()
    };
    assert_eq!(fx::Keywords::decode(&k.encode().unwrap()).unwrap(), k);
    assert!(format!("{k:?}").starts_with("Keywords { type: 1, match: 0.0, fn: \"f\""));
}

#[test]
fn paths_across_packages() {
    let frame = fx::sub::Frame {
        name: "base".into(),
        origin: fx::Point {
            x: 1.0,
            y: 2.0,
            z: 3.0,
        },
        axes: [
            fx::sub::Vec3 { v: [1.0, 0.0, 0.0] },
            fx::sub::Vec3 { v: [0.0, 1.0, 0.0] },
            fx::sub::Vec3 { v: [0.0, 0.0, 1.0] },
        ],
    };
    let loose = lcmgen_fixtures::Loose {
        len: 1,
        outers: vec![fx::Outer {
            frame: frame.clone(),
            ..Default::default()
        }],
        ..Default::default()
    };
    let back = lcmgen_fixtures::Loose::decode(&loose.encode().unwrap()).unwrap();
    assert_eq!(back.outers[0].frame, frame);
    assert_eq!(<lcmgen_fixtures::Loose as Message>::TYPE_NAME, "loose_t");
    assert_eq!(<fx::sub::Frame as Message>::TYPE_NAME, "fx.sub.frame_t");
}

#[test]
fn zero_size_elements_are_limited_by_the_bytes_left() {
    // lcm_codec's array_len counts an element of zero bytes as one byte, so that a hostile
    // count cannot make the decoder loop or allocate beyond the input. A valid message with
    // more empty elements than bytes after them is therefore refused (lcm-gen's C accepts it).
    let ok = fx::HoldsEmpty {
        n: 5,
        many: vec![fx::Empty {}; 5],
        ..Default::default()
    };
    assert_eq!(fx::HoldsEmpty::decode(&ok.encode().unwrap()).unwrap(), ok);
    let too_many = fx::HoldsEmpty {
        n: 6,
        many: vec![fx::Empty {}; 6],
        ..Default::default()
    };
    assert_eq!(
        fx::HoldsEmpty::decode(&too_many.encode().unwrap()),
        Err(DecodeError::InvalidLength {
            field: "many",
            value: 6
        })
    );
}

#[test]
fn decode_errors_name_the_field() {
    let mut bytes = ModuleStatus {
        num_counters: 1,
        counter_name: vec!["x".into()],
        counter_value: vec![1],
        ..Default::default()
    }
    .encode()
    .unwrap();
    // num_counters sits after utime(8) stack_id(8) name(5) host(5) pid(4) instance(8)
    // state(1) held(1) uptime(8) 6 counters(48).
    let at = 8 + 8 + 8 + 5 + 5 + 4 + 8 + 1 + 1 + 8 + 48;
    bytes[at..at + 4].copy_from_slice(&0x7fff_ffffi32.to_be_bytes());
    assert_eq!(
        ModuleStatus::decode(&bytes),
        Err(DecodeError::InvalidLength {
            field: "counter_name",
            value: 0x7fff_ffff
        })
    );
}
