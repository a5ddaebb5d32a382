//! Cost of one joint-resolution call (goal: ≤ 300 ns for one arm, 7 joints, 3 task rows).

#[path = "../tests/resolution_common/mod.rs"]
mod resolution_common;

use criterion::{Criterion, criterion_group, criterion_main};
use dualarm_math::resolution::*;
use nalgebra::{SVector, Vector3};
use resolution_common::*;
use std::hint::black_box;

type V = SVector<f64, 7>;

fn thesis_sim_params(task: TaskRows) -> ArmParams<7> {
    ArmParams {
        task,
        actuated: 0b111_1111,
        q_min: V::repeat(-2.0 * std::f64::consts::PI),
        q_max: V::repeat(2.0 * std::f64::consts::PI),
        qd_max: V::repeat(100.0),
        position_margin: 0.05,
        dt: 0.0002,
        sigma_threshold: 0.02,
        lambda_max: 0.02,
        posture: None,
    }
}

fn dumbo_params() -> ArmParams<7> {
    ArmParams {
        task: TaskRows::PlanarXy,
        actuated: (1 << 1) | (1 << 3),
        q_min: V::repeat(-120.0 * DEG),
        q_max: V::repeat(120.0 * DEG),
        qd_max: V::repeat(20.0 * DEG),
        position_margin: 2.0 * DEG,
        dt: 0.01,
        sigma_threshold: 0.02,
        lambda_max: 0.02,
        posture: None,
    }
}

fn bench_one(c: &mut Criterion, name: &str, params: ArmParams<7>, input: ArmInput<7>) {
    let arm = ArmResolver::new(params).expect("valid parameters");
    let mut out = [ArmResult::default()];
    c.bench_function(name, |b| {
        b.iter(|| {
            let report = resolve_group(
                std::slice::from_ref(&arm),
                std::slice::from_ref(black_box(&input)),
                &mut out,
            );
            black_box((&report, &out));
        })
    });
}

fn resolution(c: &mut Criterion) {
    // thesis-sim left arm at its start, asked for the run's initial ~3 m/s in the plane.
    let q_sim = degrees([90.0, 90.0, -90.0, 20.0, 0.0, 0.0, 0.0]);
    let (_, jac_sim) = thesis_sim().fk_jacobian(&q_sim);
    let u_sim = Vector3::new(2.0, -2.0, 0.0);
    let sim = ArmInput::new(jac_sim, q_sim, u_sim);
    bench_one(
        c,
        "resolve/1arm_7j_3rows",
        thesis_sim_params(TaskRows::Xyz),
        sim.clone(),
    );
    bench_one(
        c,
        "resolve/1arm_7j_2rows",
        thesis_sim_params(TaskRows::PlanarXy),
        sim.clone(),
    );
    bench_one(
        c,
        "resolve/1arm_7j_6rows",
        thesis_sim_params(TaskRows::Full),
        sim.clone(),
    );
    let posture = ArmParams {
        posture: Some(Posture {
            gain: 0.5,
            target: V::zeros(),
        }),
        ..thesis_sim_params(TaskRows::Xyz)
    };
    bench_one(c, "resolve/1arm_7j_3rows_posture", posture, sim.clone());
    // Joint 4 at its upper limit and pushed outward: one clamp and a re-solve.
    let mut clamped = thesis_sim_params(TaskRows::Xyz);
    clamped.q_max[3] = q_sim[3];
    let probe = ArmResolver::new(thesis_sim_params(TaskRows::Xyz))
        .expect("valid")
        .resolve(&sim);
    let u_clamp = if probe.qdot[3] > 0.0 { u_sim } else { -u_sim };
    let sim_clamp = ArmInput::new(jac_sim, q_sim, u_clamp);
    let check = ArmResolver::new(clamped.clone())
        .expect("valid")
        .resolve(&sim_clamp);
    assert!(
        check.position_limited_joints != 0,
        "the clamp case must clamp"
    );
    bench_one(c, "resolve/1arm_7j_3rows_clamped", clamped, sim_clamp);

    // dumbo experiment: left arm at its start, joints 2 and 4, planar rows.
    let q_l = degrees([90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0]);
    let q_r = degrees([-90.0, 10.0, -90.0, 10.0, 0.0, 5.0, 0.0]);
    let (_, jac_l) = dumbo(false).fk_jacobian(&q_l);
    let (_, jac_r) = dumbo(true).fk_jacobian(&q_r);
    let left = ArmInput::new(jac_l, q_l, Vector3::new(0.01, 0.02, 0.0));
    let right = ArmInput::new(jac_r, q_r, Vector3::new(-0.01, 0.02, 0.0));
    bench_one(c, "resolve/1arm_2j_2rows", dumbo_params(), left.clone());

    let arms = [
        ArmResolver::new(dumbo_params()).expect("valid"),
        ArmResolver::new(dumbo_params()).expect("valid"),
    ];
    let inputs = [left, right];
    let mut out = [ArmResult::default(), ArmResult::default()];
    c.bench_function("resolve_group/2arms_2j_2rows", |b| {
        b.iter(|| {
            let report = resolve_group(&arms, black_box(&inputs), &mut out);
            black_box((&report, &out));
        })
    });
}

criterion_group!(benches, resolution);
criterion_main!(benches);
