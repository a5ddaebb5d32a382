//! Encode and decode of a realistic EE_STATE: 2 arms, 7 joints, a 6 x 7 Jacobian each.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use lcmtypes::Message;
use lcmtypes::dualarm::{ArmStatus, EeArmState, EeState};

fn arm(name: &str, sign: f64) -> EeArmState {
    const JOINTS: usize = 7;
    EeArmState {
        arm_name: name.to_owned(),
        arm_seq: 120_000,
        arm_utime: 24_000_000,
        arm_instance: 0x1234_5678_9abc,
        arm_flags: ArmStatus::FLAG_VELOCITY_LIMITED,
        position: [0.45 * sign, 0.12, 0.80],
        orientation: [0.92, 0.0, 0.38 * sign, 0.0],
        num_joints: JOINTS as i32,
        joint_position: (0..JOINTS).map(|j| 0.1 * j as f64 * sign).collect(),
        jacobian: std::array::from_fn(|r| {
            (0..JOINTS)
                .map(|j| ((r * JOINTS + j) as f64).sin() * sign)
                .collect()
        }),
    }
}

fn ee_state() -> EeState {
    EeState {
        utime: 24_000_000,
        stack_id: 0x0fed_cba9_8765,
        instance: 0x2345_6789_abcd,
        seq: 120_000,
        host_utime: 1_765_000_000_000_000,
        num_arms: 2,
        arms: vec![arm("left_arm", 1.0), arm("right_arm", -1.0)],
    }
}

fn bench(c: &mut Criterion) {
    let msg = ee_state();
    let bytes = msg.encode().expect("consistent lengths");
    let mut group = c.benchmark_group("ee_state");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    let mut buf = Vec::with_capacity(bytes.len());
    group.bench_function("encode_into", |b| {
        b.iter(|| black_box(&msg).encode_into(&mut buf).expect("encodes"))
    });
    group.bench_function("encode", |b| {
        b.iter(|| black_box(&msg).encode().expect("encodes"))
    });
    group.bench_function("decode", |b| {
        b.iter(|| EeState::decode(black_box(&bytes)).expect("decodes"))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
