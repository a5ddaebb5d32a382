//! Parameter validation, flag values and the damping law of the joint resolution.

use dualarm_math::resolution::*;
use nalgebra::{SMatrix, SVector, Vector3};

type V = SVector<f64, 7>;

fn valid() -> ArmParams<7> {
    ArmParams {
        task: TaskRows::PlanarXy,
        actuated: 0b1010,
        q_min: V::repeat(-2.0),
        q_max: V::repeat(2.0),
        qd_max: V::repeat(0.35),
        position_margin: 0.035,
        dt: 0.01,
        sigma_threshold: 0.02,
        lambda_max: 0.02,
        posture: None,
    }
}

fn rejected(params: ArmParams<7>) -> String {
    match ArmResolver::new(params) {
        Err(e @ Error::InvalidParameter { .. }) => {
            let Error::InvalidParameter { parameter, .. } = &e else {
                unreachable!()
            };
            assert!(e.to_string().contains(parameter.as_str()), "{e}");
            parameter.clone()
        }
        other => panic!("expected InvalidParameter, got {other:?}"),
    }
}

#[test]
fn valid_parameters_are_accepted_and_kept() {
    let r = ArmResolver::new(valid()).expect("valid");
    assert_eq!(r.params(), &valid());
}

#[test]
fn each_invalid_parameter_is_named() {
    let v = valid;
    let with = |f: &dyn Fn(&mut ArmParams<7>)| {
        let mut p = v();
        f(&mut p);
        rejected(p)
    };
    assert_eq!(with(&|p| p.actuated = 1 << 7), "actuated");
    assert_eq!(with(&|p| p.actuated = 0b1000), "actuated");
    assert_eq!(with(&|p| { p.task = TaskRows::Xyz }), "actuated");
    assert_eq!(
        with(&|p| {
            p.task = TaskRows::Full;
            p.actuated = 0b1_1111
        }),
        "actuated"
    );
    assert_eq!(with(&|p| p.dt = 0.0), "dt");
    assert_eq!(with(&|p| p.dt = f64::NAN), "dt");
    assert_eq!(with(&|p| p.dt = f64::INFINITY), "dt");
    assert_eq!(with(&|p| p.sigma_threshold = 0.0), "sigma_threshold");
    assert_eq!(with(&|p| p.lambda_max = -0.1), "lambda_max");
    assert_eq!(with(&|p| p.position_margin = -0.01), "position_margin");
    assert_eq!(with(&|p| p.position_margin = f64::NAN), "position_margin");
    assert_eq!(with(&|p| p.position_margin = 2.0), "position_margin");
    assert_eq!(with(&|p| p.q_min[2] = f64::NAN), "q_min[2]");
    assert_eq!(with(&|p| p.q_max[4] = -3.0), "q_max[4]");
    assert_eq!(with(&|p| p.q_max[4] = f64::NAN), "q_max[4]");
    assert_eq!(with(&|p| p.qd_max[6] = 0.0), "qd_max[6]");
    assert_eq!(with(&|p| p.qd_max[0] = f64::NAN), "qd_max[0]");
    let posture = |gain: f64, target: V| Some(Posture { gain, target });
    assert_eq!(
        with(&|p| p.posture = posture(-1.0, V::zeros())),
        "posture.gain"
    );
    assert_eq!(
        with(&|p| p.posture = posture(f64::NAN, V::zeros())),
        "posture.gain"
    );
    let mut outside = V::zeros();
    outside[3] = 2.5;
    assert_eq!(
        with(&|p| p.posture = posture(1.0, outside)),
        "posture.target[3]"
    );
    // A braked joint's margin and posture target are not checked against its range.
    let mut p = v();
    p.q_min[0] = -0.01;
    p.q_max[0] = 0.01;
    outside = V::zeros();
    outside[0] = 5.0;
    p.posture = posture(1.0, outside);
    assert!(ArmResolver::new(p).is_ok());
}

#[test]
fn continuous_joints_and_unlimited_speeds_are_allowed() {
    let p = ArmParams {
        q_min: V::repeat(f64::NEG_INFINITY),
        q_max: V::repeat(f64::INFINITY),
        qd_max: V::repeat(f64::INFINITY),
        ..valid()
    };
    let arm = ArmResolver::new(p).expect("valid");
    let mut jac = SMatrix::<f64, 6, 7>::zeros();
    jac[(0, 1)] = 0.5;
    jac[(1, 3)] = 0.25;
    let r = arm.resolve(&ArmInput::new(
        jac,
        V::repeat(1e3),
        Vector3::new(1.0, 1.0, 0.0),
    ));
    assert_eq!(r.flags, 0);
    assert_eq!(r.qdot[1], 2.0);
    assert_eq!(r.qdot[3], 4.0);
}

#[test]
fn flag_values_match_the_lcm_definition() {
    let lcm = include_str!("../../../lcmtypes/resolution_status_t.lcm");
    for (name, value) in [
        ("FLAG_SCALED", FLAG_SCALED),
        ("FLAG_POSITION_LIMITED", FLAG_POSITION_LIMITED),
        ("FLAG_DAMPED", FLAG_DAMPED),
        ("FLAG_NON_FINITE", FLAG_NON_FINITE),
    ] {
        let line = format!("const int32_t {name} = {value};");
        assert!(
            lcm.contains(&line),
            "resolution_status_t.lcm lacks `{line}`"
        );
    }
}

#[test]
fn damping_law_is_continuous_monotone_and_bounded() {
    let (eps, lmax) = (0.02, 0.05);
    assert_eq!(damping_squared(0.0, eps, lmax), lmax * lmax);
    assert_eq!(damping_squared(eps, eps, lmax), 0.0);
    assert_eq!(damping_squared(1.0, eps, lmax), 0.0);
    let mut previous = f64::INFINITY;
    for i in 0..=1000 {
        let s = eps * i as f64 / 1000.0;
        let l2 = damping_squared(s, eps, lmax);
        assert!(l2 <= previous && (0.0..=lmax * lmax).contains(&l2));
        // Lipschitz: no jump anywhere, including at the threshold.
        assert!(previous == f64::INFINITY || previous - l2 <= 2.0 * lmax * lmax / 1000.0 + 1e-18);
        previous = l2;
    }
}

#[test]
fn task_rows_count() {
    assert_eq!(TaskRows::PlanarXy.count(), 2);
    assert_eq!(TaskRows::Xyz.count(), 3);
    assert_eq!(TaskRows::Full.count(), 6);
}
