//! Property tests of the joint resolution on random arm states and commands: random Jacobians of
//! controlled conditioning (braked columns and unused rows filled with noise), random limits,
//! positions near, at and past the limits, random groups of two arms.

mod resolution_common;

use dualarm_math::resolution::*;
use nalgebra::{SMatrix, SVector, Vector3};
use proptest::prelude::*;
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use resolution_common::*;

const N: usize = 7;
type V = SVector<f64, N>;

fn random_task(rng: &mut StdRng) -> TaskRows {
    match rng.random_range(0..3) {
        0 => TaskRows::PlanarXy,
        1 => TaskRows::Xyz,
        _ => TaskRows::Full,
    }
}

/// Random parameters; `qd_max`, limits and posture drawn over wide ranges.
fn random_params(rng: &mut StdRng, task: TaskRows) -> ArmParams<N> {
    let actuated = random_mask(rng, N, task.count());
    let q_min = V::from_fn(|_, _| rng.random_range(-3.0..-0.5));
    let q_max = V::from_fn(|_, _| rng.random_range(0.5..3.0));
    let posture = rng.random_bool(0.3).then(|| Posture {
        gain: rng.random_range(0.0..2.0),
        target: V::from_fn(|j, _| rng.random_range(q_min[j]..q_max[j])),
    });
    ArmParams {
        task,
        actuated,
        q_min,
        q_max,
        qd_max: V::from_fn(|_, _| rng.random_range(0.05..3.0)),
        position_margin: if rng.random_bool(0.2) {
            0.0
        } else {
            rng.random_range(0.001..0.3)
        },
        dt: [0.01, 0.001, 0.0002][rng.random_range(0..3)],
        sigma_threshold: rng.random_range(0.005..0.1),
        lambda_max: rng.random_range(0.005..0.1),
        posture,
    }
}

/// Joint positions: anywhere in range, in a margin, exactly at, or past a limit.
fn random_q(rng: &mut StdRng, p: &ArmParams<N>) -> V {
    V::from_fn(|j, _| {
        let (lo, hi) = (p.q_min[j], p.q_max[j]);
        let m = p.position_margin.max(1e-3);
        match rng.random_range(0..8) {
            0 => hi,
            1 => lo,
            2 => hi - rng.random_range(0.0..m),
            3 => lo + rng.random_range(0.0..m),
            4 => hi + rng.random_range(0.0..0.1),
            5 => lo - rng.random_range(0.0..0.1),
            _ => rng.random_range(lo..hi),
        }
    })
}

/// Singular values for the task Jacobian: well conditioned, near singular, or exactly singular.
fn random_sigmas(rng: &mut StdRng, m: usize) -> Vec<f64> {
    let kind = rng.random_range(0..4);
    (0..m)
        .map(|i| match (kind, i) {
            (1, 0) => rng.random_range(0.0..0.1),
            (2, 0) => 0.0,
            _ => rng.random_range(0.05..2.0),
        })
        .collect()
}

fn random_arm(rng: &mut StdRng, task: TaskRows) -> (ArmResolver<N>, ArmInput<N>) {
    let params = random_params(rng, task);
    let q = random_q(rng, &params);
    let m = task.count();
    let sigmas = random_sigmas(rng, m);
    let jac = jacobian_with_singular_values::<N>(rng, m, params.actuated, &sigmas);
    let mut input = ArmInput::new(jac, q, random_request(rng, 0.0..3.0));
    if task == TaskRows::Full && rng.random_bool(0.5) {
        for i in 3..6 {
            input.velocity[i] = rng.random_range(-1.0..1.0);
        }
    }
    (
        ArmResolver::new(params).expect("random parameters are valid"),
        input,
    )
}

/// Parameters whose position limits and speed limits cannot act for the inputs used.
fn free_params(rng: &mut StdRng, task: TaskRows, actuated: u32) -> ArmParams<N> {
    ArmParams {
        task,
        actuated,
        q_min: V::repeat(-100.0),
        q_max: V::repeat(100.0),
        qd_max: V::repeat(f64::INFINITY),
        position_margin: 0.01,
        dt: 0.001,
        sigma_threshold: rng.random_range(0.005..0.05),
        lambda_max: rng.random_range(0.005..0.1),
        posture: None,
    }
}

fn resolve2(
    arms: &[ArmResolver<N>; 2],
    inputs: &[ArmInput<N>; 2],
) -> (GroupReport, [ArmResult<N>; 2]) {
    let mut out = [ArmResult::default(), ArmResult::default()];
    let report = resolve_group(arms, inputs, &mut out).expect("lengths match");
    (report, out)
}

/// 1000 cases per property unless PROPTEST_CASES says otherwise.
fn config() -> ProptestConfig {
    if std::env::var_os("PROPTEST_CASES").is_some() {
        ProptestConfig::default()
    } else {
        ProptestConfig::with_cases(1000)
    }
}

proptest! {
    #![proptest_config(config())]

    /// Velocity limits, position limits, braked joints and the report hold for any state.
    #[test]
    fn limits_hold_and_report_is_consistent(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = random_task(&mut rng);
        let (a0, i0) = random_arm(&mut rng, task);
        let (a1, i1) = random_arm(&mut rng, task);
        let arms = [a0, a1];
        let inputs = [i0, i1];
        let (report, out) = resolve2(&arms, &inputs);
        check_invariants(&arms, &inputs, &report, &out)?;
        // One arm alone is the group of one.
        let alone = arms[0].resolve(&inputs[0]);
        let mut one = [ArmResult::default()];
        let r1 = resolve_group(&arms[..1], &inputs[..1], &mut one).expect("lengths match");
        prop_assert_eq!(&alone, &one[0]);
        prop_assert_eq!(alone.flags, r1.flags);
    }

    /// With no limit active and σ_min above the threshold, the task is achieved exactly, without
    /// damping, and σ_min is reported correctly.
    #[test]
    fn unconstrained_task_is_achieved_without_damping(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = random_task(&mut rng);
        let actuated = random_mask(&mut rng, N, task.count());
        let mut params = free_params(&mut rng, task, actuated);
        let m = task.count();
        let sigmas: Vec<f64> = (0..m)
            .map(|_| rng.random_range(params.sigma_threshold * 1.01..2.0))
            .collect();
        if rng.random_bool(0.5) {
            params.posture = Some(Posture {
                gain: rng.random_range(0.0..5.0),
                target: V::from_fn(|_, _| rng.random_range(-3.0..3.0)),
            });
        }
        let jac = jacobian_with_singular_values::<N>(&mut rng, m, actuated, &sigmas);
        let q = V::from_fn(|_, _| rng.random_range(-3.0..3.0));
        let input = ArmInput::new(jac, q, random_request(&mut rng, 0.0..3.0));
        let r = ArmResolver::new(params).expect("valid").resolve(&input);
        let s_ref = sigma_min(&jac, m, actuated);
        prop_assert!((r.sigma_min - s_ref).abs() <= 1e-9 * (1.0 + s_ref), "{} vs {s_ref}", r.sigma_min);
        prop_assert_eq!(r.damping, 0.0);
        prop_assert_eq!(r.flags, 0);
        prop_assert_eq!(r.saturated_joints, 0);
        let scale = input.velocity.norm() / s_ref + 1.0;
        prop_assert!(r.task_error <= 1e-10 * scale, "task error {}", r.task_error);
    }

    /// When only the velocity scaling acts, every arm achieves its request times one common
    /// factor: the smallest of the arms' own factors.
    #[test]
    fn velocity_scaling_is_common_to_the_group(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = random_task(&mut rng);
        let m = task.count();
        let mut arms = Vec::new();
        let mut unlimited = Vec::new();
        let mut inputs = Vec::new();
        for _ in 0..2 {
            let actuated = random_mask(&mut rng, N, m);
            let params = free_params(&mut rng, task, actuated);
            let sigmas: Vec<f64> = (0..m)
                .map(|_| rng.random_range(params.sigma_threshold * 1.01..2.0))
                .collect();
            let jac = jacobian_with_singular_values::<N>(&mut rng, m, actuated, &sigmas);
            let q = V::from_fn(|_, _| rng.random_range(-1.0..1.0));
            inputs.push(ArmInput::new(jac, q, random_request(&mut rng, 0.01..3.0)));
            unlimited.push(ArmResolver::new(params.clone()).expect("valid"));
            // Limits ≥ 0.2 rad away: more than margin + q̇_max dt = 0.15, so once scaled no
            // joint reaches a position box, however fast the unscaled solution is (≫ 20 rad/s).
            let limited = ArmParams {
                qd_max: V::from_fn(|_, _| rng.random_range(0.05..5.0)),
                q_min: V::repeat(-1.2),
                q_max: V::repeat(1.2),
                position_margin: 0.1,
                dt: 0.01,
                ..params
            };
            arms.push(ArmResolver::new(limited).expect("valid"));
        }
        let arms: [ArmResolver<N>; 2] = [arms[0].clone(), arms[1].clone()];
        let inputs: [ArmInput<N>; 2] = [inputs[0].clone(), inputs[1].clone()];
        let (report, out) = resolve2(&arms, &inputs);
        // Expected common factor from the unlimited solutions.
        let mut expected = 1.0f64;
        for k in 0..2 {
            let free = unlimited[k].resolve(&inputs[k]);
            for j in 0..N {
                let vmax = arms[k].params().qd_max[j];
                if free.qdot[j].abs() > vmax {
                    expected = expected.min(vmax / free.qdot[j].abs());
                }
            }
        }
        prop_assert!((report.scale - expected).abs() <= 1e-9 * expected, "{} vs {expected}", report.scale);
        prop_assert_eq!(report.flags & !FLAG_SCALED, 0);
        let mut any_saturated = false;
        for k in 0..2 {
            let got = achieved(&inputs[k], &out[k].qdot, m);
            let want = requested(&inputs[k], m) * report.scale;
            prop_assert!((got - want).norm() <= 1e-9 * (1.0 + want.norm()), "arm {k}: {got} vs {want}");
            any_saturated |= out[k].saturated_joints != 0;
            let want_error = requested(&inputs[k], m).norm() * (1.0 - report.scale);
            prop_assert!((out[k].task_error - want_error).abs() <= 1e-9 * (1.0 + want_error));
        }
        prop_assert_eq!(any_saturated, report.scale < 1.0);
    }

    /// At an exact singularity (rank-deficient task Jacobian) the damping is at its maximum and
    /// the joint speed is bounded by ‖u‖ σ_threshold / min(λ_max, σ_threshold)².
    #[test]
    fn exact_singularity_gives_bounded_output(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = random_task(&mut rng);
        let m = task.count();
        let actuated = random_mask(&mut rng, N, m);
        let params = free_params(&mut rng, task, actuated);
        let zeros = rng.random_range(1..=m);
        let sigmas: Vec<f64> = (0..m)
            .map(|i| if i < zeros { 0.0 } else { rng.random_range(0.0..2.0) })
            .collect();
        let jac = jacobian_with_singular_values::<N>(&mut rng, m, actuated, &sigmas);
        let input = ArmInput::new(jac, V::zeros(), random_request(&mut rng, 0.0..3.0));
        let r = ArmResolver::new(params.clone()).expect("valid").resolve(&input);
        prop_assert!(r.qdot.iter().all(|x| x.is_finite()));
        prop_assert!(r.sigma_min < 1e-6, "sigma_min {}", r.sigma_min);
        prop_assert!(r.damping >= params.lambda_max * (1.0 - 1e-6));
        prop_assert!(r.flags & FLAG_DAMPED != 0);
        let (eps, lambda) = (params.sigma_threshold, params.lambda_max);
        let bound = input.velocity.norm() * eps / lambda.min(eps).powi(2);
        prop_assert!(r.qdot.norm() <= bound * (1.0 + 1e-9) + 1e-12, "{} > {bound}", r.qdot.norm());
    }

    /// Damping is zero above the threshold, matches λ_max² (1 − (σ/ε)²) below it.
    #[test]
    fn damping_follows_sigma_min(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = random_task(&mut rng);
        let m = task.count();
        let actuated = random_mask(&mut rng, N, m);
        let params = free_params(&mut rng, task, actuated);
        let eps = params.sigma_threshold;
        let mut sigmas: Vec<f64> = (0..m).map(|_| rng.random_range(eps..2.0)).collect();
        sigmas[0] = eps * rng.random_range(0.0..2.0);
        let jac = jacobian_with_singular_values::<N>(&mut rng, m, actuated, &sigmas);
        let input = ArmInput::new(jac, V::zeros(), random_vector3(&mut rng, 0.1));
        let r = ArmResolver::new(params.clone()).expect("valid").resolve(&input);
        let s_ref = sigma_min(&jac, m, actuated);
        // σ_min² comes from J Jᵀ: accurate to a few ulps of ‖J Jᵀ‖ ≤ 4.
        prop_assert!((r.sigma_min.powi(2) - s_ref.powi(2)).abs() <= 1e-13, "{} vs {s_ref}", r.sigma_min);
        if s_ref >= eps * (1.0 + 1e-6) {
            prop_assert_eq!(r.damping, 0.0);
            prop_assert_eq!(r.flags & FLAG_DAMPED, 0);
        } else if s_ref <= eps * (1.0 - 1e-6) {
            let want = damping_squared(s_ref, eps, params.lambda_max);
            prop_assert!((r.damping.powi(2) - want).abs() <= 1e-8 * params.lambda_max.powi(2));
            prop_assert!(r.flags & FLAG_DAMPED != 0);
        }
    }

    /// Any non-finite input zeroes the whole group and flags the offending arm.
    #[test]
    fn non_finite_input_gives_zero_and_flag(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = random_task(&mut rng);
        let (a0, i0) = random_arm(&mut rng, task);
        let (a1, i1) = random_arm(&mut rng, task);
        let arms = [a0, a1];
        let mut inputs = [i0, i1];
        let bad_arm = rng.random_range(0..2);
        let value = [f64::NAN, f64::INFINITY, f64::NEG_INFINITY][rng.random_range(0..3)];
        let input = &mut inputs[bad_arm];
        match rng.random_range(0..3) {
            0 => input.jacobian[(rng.random_range(0..6), rng.random_range(0..N))] = value,
            1 => input.q[rng.random_range(0..N)] = value,
            _ => input.velocity[rng.random_range(0..6)] = value,
        }
        let (report, out) = resolve2(&arms, &inputs);
        prop_assert_eq!(report.flags, FLAG_NON_FINITE);
        prop_assert_eq!(report.scale, 1.0);
        for (k, r) in out.iter().enumerate() {
            prop_assert!(r.qdot.iter().all(|x| x.to_bits() == 0));
            prop_assert_eq!(r.flags, if k == bad_arm { FLAG_NON_FINITE } else { 0 });
            prop_assert!(r.task_error == 0.0 && r.sigma_min == 0.0 && r.damping == 0.0);
        }
    }

    /// A joint at its limit that the task pushes outward is stopped, and the task is re-solved
    /// over the other joints of a redundant arm: still achieved when they suffice.
    #[test]
    fn clamped_joint_is_compensated_by_the_others(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = if rng.random_bool(0.5) { TaskRows::Xyz } else { TaskRows::PlanarXy };
        let m = task.count();
        let clamped = rng.random_range(0..N);
        let others = ((1u32 << N) - 1) & !(1 << clamped);
        let params = ArmParams { q_min: V::repeat(-3.0), q_max: V::repeat(3.0), ..free_params(&mut rng, task, (1 << N) - 1) };
        let sigmas: Vec<f64> = (0..m).map(|_| rng.random_range(0.2..2.0)).collect();
        let jac = jacobian_with_singular_values::<N>(&mut rng, m, others, &sigmas);
        let mut q = V::from_fn(|_, _| rng.random_range(-1.0..1.0));
        q[clamped] = if rng.random_bool(0.5) { 3.0 } else { -3.0 };
        let input = ArmInput::new(jac, q, random_request(&mut rng, 0.01..1.0));
        let resolver = ArmResolver::new(params.clone()).expect("valid");
        let r = resolver.resolve(&input);
        let unlimited = ArmResolver::new(ArmParams { q_min: V::repeat(-100.0), q_max: V::repeat(100.0), ..params })
            .expect("valid")
            .resolve(&input);
        let outward = unlimited.qdot[clamped] * q[clamped] > 0.0;
        if outward {
            prop_assert_eq!(r.qdot[clamped], 0.0);
            prop_assert_eq!(r.position_limited_joints, 1 << clamped);
            prop_assert!(r.flags & FLAG_POSITION_LIMITED != 0);
        } else {
            prop_assert_eq!(r.position_limited_joints, 0);
            prop_assert_eq!(&r.qdot, &unlimited.qdot);
        }
        prop_assert!(r.task_error <= 1e-9 * (1.0 + input.velocity.norm()), "task error {}", r.task_error);
    }

    /// The posture term moves in the null space only: same task velocity as without it, and with
    /// no task request it moves toward the target (a projection of k (target − q)).
    #[test]
    fn posture_term_stays_in_the_null_space(seed in any::<u64>()) {
        let mut rng = StdRng::seed_from_u64(seed);
        let task = if rng.random_bool(0.5) { TaskRows::Xyz } else { TaskRows::PlanarXy };
        let m = task.count();
        let actuated = random_mask(&mut rng, N, m + 1);
        let plain = free_params(&mut rng, task, actuated);
        let target = V::from_fn(|_, _| rng.random_range(-2.0..2.0));
        let with_posture = ArmParams { posture: Some(Posture { gain: rng.random_range(0.1..3.0), target }), ..plain.clone() };
        let sigmas: Vec<f64> = (0..m).map(|_| rng.random_range(plain.sigma_threshold * 1.01..2.0)).collect();
        let jac = jacobian_with_singular_values::<N>(&mut rng, m, actuated, &sigmas);
        let q = V::from_fn(|_, _| rng.random_range(-2.0..2.0));
        let u = if rng.random_bool(0.5) { Vector3::zeros() } else { random_vector3(&mut rng, 1.0) };
        let input = ArmInput::new(jac, q, u);
        let a = ArmResolver::new(plain).expect("valid").resolve(&input);
        let b = ArmResolver::new(with_posture.clone()).expect("valid").resolve(&input);
        let d = achieved(&input, &(b.qdot - a.qdot), m);
        prop_assert!(d.norm() <= 1e-9, "posture disturbs the task by {}", d.norm());
        prop_assert!(b.task_error <= 1e-9 * (1.0 + u.norm()));
        if u == Vector3::zeros() {
            let mut q0 = (target - q) * with_posture.posture.as_ref().map_or(0.0, |p| p.gain);
            for j in 0..N { if actuated & (1 << j) == 0 { q0[j] = 0.0; } }
            prop_assert!(b.qdot.dot(&q0) >= -1e-12);
            prop_assert!(b.qdot.norm() <= q0.norm() * (1.0 + 1e-9));
            // A projection: the remainder is orthogonal to the motion.
            prop_assert!((q0 - b.qdot).dot(&b.qdot).abs() <= 1e-9 * (1.0 + q0.norm_squared()));
        }
    }
}

#[test]
fn zero_task_jacobian_gives_zero_motion() {
    let mut rng = StdRng::seed_from_u64(7);
    let params = free_params(&mut rng, TaskRows::Xyz, 0b111_1111);
    let input = ArmInput::new(SMatrix::zeros(), V::zeros(), Vector3::new(1.0, 2.0, 3.0));
    let r = ArmResolver::new(params.clone())
        .expect("valid")
        .resolve(&input);
    assert_eq!(r.qdot, V::zeros());
    assert_eq!(r.sigma_min, 0.0);
    assert_eq!(r.damping, params.lambda_max);
    assert_eq!(r.flags, FLAG_DAMPED);
    assert!((r.task_error - 14f64.sqrt()).abs() < 1e-12);
}

#[test]
fn mismatched_lengths_are_an_error_and_zero_the_outputs() {
    let mut rng = StdRng::seed_from_u64(3);
    let (arm, input) = random_arm(&mut rng, TaskRows::Xyz);
    let mut out = [
        ArmResult {
            qdot: V::repeat(1.0),
            ..ArmResult::default()
        },
        ArmResult::default(),
    ];
    let err = resolve_group(&[arm.clone(), arm], &[input], &mut out).unwrap_err();
    assert_eq!(
        err,
        Error::LengthMismatch {
            arms: 2,
            inputs: 1,
            outputs: 2
        }
    );
    assert!(out.iter().all(|r| r.qdot == V::zeros()));
}

#[test]
fn empty_group_is_a_no_op() {
    let mut out: [ArmResult<N>; 0] = [];
    let report = resolve_group::<N>(&[], &[], &mut out).expect("empty");
    assert_eq!(
        report,
        GroupReport {
            scale: 1.0,
            flags: 0
        }
    );
}
