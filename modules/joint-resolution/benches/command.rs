//! Per-command cost of the module.
//!
//! - `answer/<scenario>`: `Engine::answer` alone (find the state, resolve both arms together,
//!   write the two arm commands and the status), the state kept already.
//! - `module/<scenario>`: the whole in-process path on memq: encode an EE_VELOCITY_COMMAND,
//!   the runtime's dispatch and decode, the answer, encoding and publishing the two arm
//!   commands and RESOLUTION_STATUS (no subscriber). Excludes only the network.
//!
//! Each iteration answers the same seq (a retry), which costs what a new seq costs.

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::{Duration, Instant};

use common::*;
use criterion::{Criterion, criterion_group, criterion_main};
use dualarm_joint_resolution::{Engine, JointResolution};
use module_kit::{NoArgs, RunMode, load_setup};

/// (scenario, request per arm): dumbo's is scaled down to 20°/s, thesis-sim's is not.
const CASES: [(&str, [[f64; 3]; 2]); 2] = [
    ("dumbo-exp1", [[0.5, 0.1, 0.0], [-0.2, 0.4, 0.0]]),
    ("thesis-sim", [[0.5, 0.1, 0.0], [-0.2, 0.4, 0.0]]),
];

fn answer(c: &mut Criterion) {
    let mut group = c.benchmark_group("answer");
    for (name, velocity) in CASES {
        let s = scenario(name);
        let (setup, _) =
            load_setup::<JointResolution>(&config_path(name), &NoArgs {}).expect("config");
        let mut engine = Engine::new(setup, false);
        let state = ee_state(&s, 0, &s.initial_q);
        let cmd = command(&state, &velocity);
        let t0 = Instant::now();
        engine.store_state(state, t0).expect("stored");
        group.bench_function(name, |b| {
            b.iter(|| {
                let a = engine.answer(black_box(&cmd), t0, false).expect("answered");
                black_box(engine.commands());
                a
            })
        });
    }
    group.finish();
}

fn module(c: &mut Criterion) {
    let mut group = c.benchmark_group("module");
    for (name, velocity) in CASES {
        let s = scenario(name);
        let mut h = harness(name, RunMode::Lockstep);
        let state = ee_state(&s, 0, &s.initial_q);
        let cmd = command(&state, &velocity);
        h.publish("EE_STATE", &state);
        h.step();
        group.bench_function(name, |b| {
            b.iter(|| {
                h.publish("EE_VELOCITY_COMMAND", black_box(&cmd));
                h.step()
            })
        });
        assert_eq!(h.context().counters().bad_inputs, 0);
    }
    group.finish();
}

criterion_group! {
    name = benches;
    config = Criterion::default()
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    targets = answer, module
}
criterion_main!(benches);
