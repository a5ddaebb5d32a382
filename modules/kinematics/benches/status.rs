//! The kinematics module's per-status work on the dumbo arms (7 joints each): decode an
//! `<ARM>_STATUS`, check it, FK + Jacobian into the EE_STATE entry, and encode the EE_STATE of
//! both arms; then the same through the whole module on the memq harness (dispatch, lockstep
//! set, publish).

use std::hint::black_box;
use std::path::PathBuf;

use criterion::{Criterion, criterion_group, criterion_main};
use dualarm_kinematics::{ArmModel, Kinematics};
use lcmtypes::Message;
use lcmtypes::dualarm::{ArmStatus, EeState};
use module_kit::{Harness, NoArgs};

fn config() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/kinematics/dumbo-exp1.ron")
}

fn status(arm: &str, seq: i64, q: &[f64]) -> ArmStatus {
    let n = q.len();
    ArmStatus {
        seq,
        utime: seq * 10_000,
        arm_name: arm.to_string(),
        num_joints: n as i32,
        position: q.to_vec(),
        velocity: vec![0.0; n],
        commanded_velocity: vec![0.0; n],
        ..Default::default()
    }
}

fn bench(c: &mut Criterion) {
    let (setup, _) = module_kit::load_setup::<Kinematics>(&config(), &NoArgs {}).expect("config");
    let arms = setup.scenario.robot.arms();
    let mut models: Vec<ArmModel> = arms
        .iter()
        .map(|a| ArmModel::new(a.name(), a.chain().clone()))
        .collect();
    let mut out = EeState {
        num_arms: 2,
        arms: models.iter().map(ArmModel::empty_entry).collect(),
        ..Default::default()
    };
    let encoded: Vec<Vec<u8>> = arms
        .iter()
        .zip(&setup.scenario.initial_q)
        .map(|(a, q)| status(a.name(), 1, q).encode().expect("encodes"))
        .collect();
    let mut buf = Vec::with_capacity(4096);

    let decoded = ArmStatus::decode(&encoded[0]).expect("decodes");
    c.bench_function(
        "one arm status: check + FK + Jacobian into the entry",
        |b| b.iter(|| models[0].update(black_box(&decoded), &mut out.arms[0])),
    );
    c.bench_function("one arm status: decode only", |b| {
        b.iter(|| ArmStatus::decode(black_box(&encoded[0])))
    });
    c.bench_function("one arm status: decode + check + FK + Jacobian", |b| {
        b.iter(|| {
            let s = ArmStatus::decode(black_box(&encoded[0])).expect("decodes");
            models[0].update(&s, &mut out.arms[0]).expect("valid");
        })
    });
    c.bench_function(
        "EE_STATE of two arms: 2 × (decode + FK + Jacobian) + encode",
        |b| {
            b.iter(|| {
                for (i, bytes) in encoded.iter().enumerate() {
                    let s = ArmStatus::decode(black_box(bytes)).expect("decodes");
                    models[i].update(&s, &mut out.arms[i]).expect("valid");
                }
                out.encode_into(&mut buf).expect("encodes");
                black_box(buf.len())
            })
        },
    );

    // The whole module: two statuses published on memq, dispatched, a set completed and
    // EE_STATE published (nobody subscribes it, so memq only copies it out).
    let mut h = Harness::<Kinematics>::new(setup.clone()).expect("module starts");
    let statuses: Vec<ArmStatus> = arms
        .iter()
        .zip(&setup.scenario.initial_q)
        .map(|(a, q)| status(a.name(), 0, q))
        .collect();
    let channels: Vec<String> = arms.iter().map(|a| a.status_channel()).collect();
    let mut seq = 0;
    c.bench_function("module on memq: two statuses in, one EE_STATE out", |b| {
        b.iter(|| {
            seq += 1;
            for (s, ch) in statuses.iter().zip(&channels) {
                let mut s = s.clone();
                s.seq = seq;
                h.publish(ch, &s);
            }
            h.step();
        })
    });
    assert_eq!(
        h.context().counters().messages_out,
        seq,
        "one EE_STATE per set, no bad input"
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
