//! The robot descriptions under `config/robots/` reproduce the thesis's numbers
//! (docs/kinematics.md), and their Jacobians agree with finite differences of FK.

use std::f64::consts::PI;
use std::path::PathBuf;

use dualarm_config::{Robot, load_robot};
use dualarm_math::dispatch_chain;
use dualarm_math::kinematics::{DhChain, finite_difference_jacobian};
use nalgebra::{SVector, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn robot_file(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../config/robots/{name}.ron"))
}

fn load(name: &str) -> Robot {
    match load_robot(robot_file(name)) {
        Ok((robot, _)) => robot,
        Err(e) => panic!("{e}"),
    }
}

/// Tool position of `arm` at joint angles in degrees.
fn tool(robot: &Robot, arm: &str, q_deg: [f64; 7]) -> Vector3<f64> {
    let arm = robot.arm(arm).expect("arm exists");
    let q = q_deg.map(f64::to_radians);
    arm.chain().fk(&q).expect("7 joints").translation.vector
}

fn assert_close(got: Vector3<f64>, expected: [f64; 3]) {
    let e = Vector3::from(expected);
    assert!((got - e).norm() <= 1e-4, "got {got:?}, expected {e:?}");
}

#[test]
fn thesis_sim_file_reproduces_section_4_3() {
    let robot = load("thesis-sim");
    assert_eq!(robot.name(), "thesis-sim");
    assert_eq!(robot.arm_names(), ["left_arm", "right_arm"]);
    let l0 = tool(&robot, "left_arm", [90.0, 90.0, -90.0, 20.0, 0.0, 0.0, 0.0]);
    let r0 = tool(
        &robot,
        "right_arm",
        [-90.0, 90.0, -90.0, -20.0, 0.0, 0.0, 0.0],
    );
    let ld = tool(&robot, "left_arm", [20.0, 90.0, -90.0, 20.0, 0.0, 0.0, 0.0]);
    let rd = tool(
        &robot,
        "right_arm",
        [-20.0, 90.0, -90.0, -20.0, 0.0, 0.0, 0.0],
    );
    assert_close(l0, [0.094569, 0.572825, 0.0]);
    assert_close(r0, [0.094569, -0.572825, 0.0]);
    assert_close(ld, [0.570624, 0.107052, 0.0]);
    assert_close(rd, [0.570624, -0.107052, 0.0]);
    let c12 = ld - rd;
    let e0 = (l0 - r0) - c12;
    assert_close(c12, [0.0, 0.2141, 0.0]);
    assert_close(e0, [0.0, 0.9315, 0.0]);
}

#[test]
fn dumbo_file_reproduces_the_experiment_start_positions() {
    let robot = load("dumbo");
    assert_eq!(robot.name(), "dumbo");
    assert_eq!(robot.arm_names(), ["left_arm", "right_arm"]);
    let left = tool(
        &robot,
        "left_arm",
        [90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0],
    );
    let right = tool(
        &robot,
        "right_arm",
        [-90.0, 10.0, -90.0, 10.0, 0.0, 5.0, 0.0],
    );
    assert_close(left, [-1.2133, 0.3230, 0.0]);
    assert_close(right, [1.2133, 0.3230, 0.0]);
}

#[test]
fn limits_are_in_si_units() {
    let dumbo = load("dumbo");
    for arm in dumbo.arms() {
        assert_eq!(arm.joint_count(), 7);
        let l = arm.limits();
        for j in [1, 3] {
            assert!((l.position_max()[j] - 120f64.to_radians()).abs() < 1e-15);
            assert!((l.position_min()[j] + 120f64.to_radians()).abs() < 1e-15);
        }
        assert!(
            l.velocity_max()
                .iter()
                .all(|&v| (v - 20f64.to_radians()).abs() < 1e-15)
        );
    }
    let sim = load("thesis-sim");
    for arm in sim.arms() {
        let l = arm.limits();
        assert!(
            l.position_max()
                .iter()
                .all(|&v| (v - 2.0 * PI).abs() < 1e-12)
        );
        assert!(
            l.position_min()
                .iter()
                .all(|&v| (v + 2.0 * PI).abs() < 1e-12)
        );
        assert!(l.velocity_max().iter().all(|&v| v == 100.0));
    }
    assert_eq!(dumbo.arms()[0].status_channel(), "LEFT_ARM_STATUS");
    assert_eq!(dumbo.arms()[1].command_channel(), "RIGHT_ARM_COMMAND");
    assert_eq!(dumbo.arm_index("right_arm"), Some(1));
    assert!(dumbo.arm("RIGHT_ARM").is_none());
}

fn worst_fd_error<const N: usize>(chain: &DhChain<N>, rng: &mut StdRng) -> f64 {
    let mut worst: f64 = 0.0;
    for _ in 0..100 {
        let q = SVector::<f64, N>::from_fn(|_, _| rng.random_range(-PI..PI));
        let (_, jac) = chain.fk_jacobian(&q);
        let fd = finite_difference_jacobian(chain, &q, 1e-6);
        let err = (jac - fd).norm() / jac.norm();
        let ang =
            (jac.fixed_rows::<3>(3) - fd.fixed_rows::<3>(3)).norm() / jac.fixed_rows::<3>(3).norm();
        assert!(
            err <= 1e-6 && ang <= 1e-6,
            "q {q}: {err:e}, angular {ang:e}"
        );
        worst = worst.max(err).max(ang);
    }
    worst
}

#[test]
fn jacobians_of_every_arm_match_finite_differences() {
    let mut rng = StdRng::seed_from_u64(42);
    for name in ["thesis-sim", "dumbo"] {
        let robot = load(name);
        for arm in robot.arms() {
            let worst = dispatch_chain!(arm.chain(), c => worst_fd_error(c, &mut rng));
            eprintln!("{name} {}: worst relative FD error {worst:.2e}", arm.name());
        }
    }
}

#[test]
fn transform_frames_match_the_rows_they_replace() {
    // dumbo's left base rows are Tx(-0.274) Rz(-90°) then Rx(90°): R = Rz(-90°) Rx(90°), which
    // is rpy (90°, 0, -90°); the tool row is Tz(0.42).
    let text = std::fs::read_to_string(robot_file("dumbo")).expect("readable");
    let base_rows = "Rows([
                (alpha: Deg(0), a: -0.274, theta: Deg(-90), d: 0),
                (alpha: Deg(90), a: 0, theta: Deg(0), d: 0),
            ])";
    let tool_rows = "Rows([
                (alpha: Deg(0), a: 0, theta: Deg(0), d: 0.42),
            ])";
    assert!(text.contains(base_rows) && text.contains(tool_rows));
    let text = text
        .replacen(
            base_rows,
            "Transform(translation: (-0.274, 0, 0), rpy: (Deg(90), Deg(0), Deg(-90)))",
            1,
        )
        .replacen(
            tool_rows,
            "Transform(translation: (0, 0, 0.42), rpy: (Rad(0), Rad(0), Rad(0)))",
            1,
        );
    let dir = tempfile::tempdir().expect("temp dir");
    let path = dir.path().join("dumbo-transforms.ron");
    std::fs::write(&path, text).expect("temp file");
    let (robot, _) = load_robot(&path).unwrap_or_else(|e| panic!("{e}"));
    let rows = load("dumbo");
    let q = [90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0];
    assert_close(tool(&robot, "left_arm", q), [-1.2133, 0.3230, 0.0]);
    let (a, b) = (tool(&robot, "left_arm", q), tool(&rows, "left_arm", q));
    assert!((a - b).norm() < 1e-12, "{a} {b}");
}

/// Every capsule of `robot`'s arm `arm` at `q` in the world frame, by link name.
fn world_capsules(
    robot: &Robot,
    arm: usize,
    q: &[f64; 7],
) -> Vec<(String, Vector3<f64>, Vector3<f64>, f64)> {
    use dualarm_math::distance::LinkFrame;
    use dualarm_math::kinematics::Frame;
    let a = &robot.arms()[arm];
    let chain: DhChain<7> = a.chain().to_fixed().expect("7 joints");
    let mut frames = [Frame::default(); 7];
    chain.joint_frames(&SVector::from(*q), &mut frames);
    a.links()
        .iter()
        .map(|l| {
            let f = match l.capsule.frame {
                LinkFrame::Base => chain.base_frame(),
                LinkFrame::Joint(k) => frames[k - 1],
                LinkFrame::Tool => chain.tool_frame(&frames[6]),
            };
            (
                l.name.clone(),
                f.point(&l.capsule.a),
                f.point(&l.capsule.b),
                l.capsule.radius,
            )
        })
        .collect()
}

/// The capsules run along the chain at every joint state: shoulder to elbow to wrist to tool
/// point, dumbo's shoulder from the shoulder towards the torso along joint 1's axis.
#[test]
fn link_capsules_follow_the_chain() {
    let mut rng = StdRng::seed_from_u64(19);
    for name in ["dumbo", "thesis-sim"] {
        let robot = load(name);
        for arm in 0..2 {
            let chain: DhChain<7> = robot.arms()[arm].chain().to_fixed().expect("7 joints");
            for _ in 0..200 {
                let q: [f64; 7] = std::array::from_fn(|_| rng.random_range(-PI..PI));
                let mut frames = [dualarm_math::kinematics::Frame::default(); 7];
                chain.joint_frames(&SVector::from(q), &mut frames);
                let shoulder = frames[1].p;
                let elbow = frames[3].p;
                let wrist = frames[5].p;
                let tool = chain.fk(&SVector::from(q)).translation.vector;
                let close = |a: Vector3<f64>, b: Vector3<f64>| (a - b).norm() < 1e-12;
                for (link, from, to, radius) in world_capsules(&robot, arm, &q) {
                    let ok = match link.as_str() {
                        "shoulder" => {
                            let axis = frames[0].z;
                            close(to, shoulder)
                                && close(from, shoulder - axis * 0.16)
                                // towards the torso: the robot's centre is further along.
                                && (shoulder - axis * 0.274).norm() < 1e-12
                                && radius == 0.051
                        }
                        "upper_arm" => close(from, shoulder) && close(to, elbow) && radius == 0.051,
                        "forearm" => close(from, elbow) && close(to, wrist) && radius == 0.045,
                        "hand" => close(from, wrist) && close(to, tool) && radius == 0.045,
                        other => panic!("{name}: unexpected link {other}"),
                    };
                    assert!(ok, "{name} arm {arm} {link}: {from} {to} at {q:?}");
                }
            }
        }
    }
}

#[test]
fn link_pairs_are_every_pair_but_the_exclusions() {
    let dumbo = load("dumbo");
    let names: Vec<String> = dumbo
        .link_pairs()
        .iter()
        .map(|&(a, b)| format!("{} {}", dumbo.link_name(a), dumbo.link_name(b)))
        .collect();
    // 8 links: 28 pairs, less 3 joints per arm and the two fixed shoulders.
    assert_eq!(names.len(), 21, "{names:?}");
    for kept in [
        "left_arm.shoulder left_arm.forearm",
        "left_arm.upper_arm left_arm.hand",
        "left_arm.hand right_arm.hand",
        "left_arm.forearm right_arm.shoulder",
    ] {
        assert!(names.iter().any(|n| n == kept), "{kept} in {names:?}");
    }
    for excluded in [
        "left_arm.shoulder right_arm.shoulder",
        "left_arm.upper_arm left_arm.forearm",
        "right_arm.forearm right_arm.hand",
    ] {
        assert!(
            !names.iter().any(|n| n == excluded),
            "{excluded} in {names:?}"
        );
    }
    let sim = load("thesis-sim");
    let names: Vec<String> = sim
        .link_pairs()
        .iter()
        .map(|&(a, b)| format!("{} {}", sim.link_name(a), sim.link_name(b)))
        .collect();
    assert_eq!(
        names,
        [
            "left_arm.upper_arm right_arm.forearm",
            "left_arm.forearm right_arm.upper_arm",
            "left_arm.forearm right_arm.forearm",
        ]
    );
    // The geometry for distances: the pairs, then every link against every obstacle.
    let obstacle = dualarm_math::distance::WorldCapsule {
        a: Vector3::new(0.5, 0.65, 0.0),
        b: Vector3::new(0.5, 0.65, 0.0),
        radius: 0.05,
    };
    let geometry = dumbo
        .link_geometry::<7>(&[obstacle])
        .expect("dumbo has 7 joints");
    assert_eq!(geometry.pairs().len(), 21 + 8);
    assert_eq!(
        dumbo.pair_name(&geometry.pairs()[21]),
        "left_arm.shoulder–obstacle[0]"
    );
    assert!(dumbo.link_geometry::<6>(&[]).is_err());
}

#[path = "../../math/tests/links_common/mod.rs"]
mod links_common;

/// The math crate's tests and benchmark build dumbo's and thesis-sim's link geometry by hand:
/// it must be what the files load to.
#[test]
fn the_math_crates_link_geometry_is_the_files() {
    let obstacle = dualarm_math::distance::WorldCapsule {
        a: Vector3::new(0.5, 0.65, 0.0),
        b: Vector3::new(0.5, 0.65, 0.1),
        radius: 0.05,
    };
    assert_eq!(
        load("dumbo").link_geometry::<7>(&[obstacle]).unwrap(),
        links_common::dumbo_geometry(&[obstacle])
    );
    assert_eq!(
        load("thesis-sim").link_geometry::<7>(&[obstacle]).unwrap(),
        links_common::thesis_sim_geometry(&[obstacle])
    );
}

/// A planar scenario's obstacle is a vertical capsule over its disc spanning every height a
/// link can reach (dumbo: the base z ± 0.5795 m of joint rows + 0.42 m of tool + 0.465 m of the
/// hand's far end and radius); every link point sampled over random joint states lies inside
/// that span. Exclusions drop a link's pairs with every obstacle or with one.
#[test]
fn obstacles_are_vertical_capsules_over_their_disc_and_exclusions_drop_pairs() {
    let mut files = dualarm_config::FileSet::new();
    let exp1 = dualarm_config::Scenario::load(
        &mut files,
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../config/scenarios/dumbo-exp1.ron"),
    )
    .expect("exp1 loads");
    let dumbo = &exp1.robot;
    let (low, high) = dumbo.z_span();
    assert!(
        (high - 1.4645).abs() < 1e-12 && (low + 1.4645).abs() < 1e-12,
        "{low} {high}"
    );
    let bodies = exp1.obstacle_capsules();
    assert_eq!(bodies.len(), 1);
    assert_eq!(bodies[0].a, Vector3::new(0.5, 0.65, low));
    assert_eq!(bodies[0].b, Vector3::new(0.5, 0.65, high));
    assert_eq!(bodies[0].radius, 0.05);
    let geometry = dumbo.link_geometry::<7>(&bodies).expect("7 joints");
    let mut rng = StdRng::seed_from_u64(5);
    let mut highest = 0.0f64;
    for _ in 0..2000 {
        let q: Vec<SVector<f64, 7>> = (0..2)
            .map(|_| SVector::from_fn(|_, _| rng.random_range(-PI..PI)))
            .collect();
        for (arm, qa) in geometry.arms().iter().zip(&q) {
            let mut frames = [dualarm_math::kinematics::Frame::default(); 7];
            arm.chain.joint_frames(qa, &mut frames);
            for c in &arm.links {
                let f = match c.frame {
                    dualarm_math::distance::LinkFrame::Base => arm.chain.base_frame(),
                    dualarm_math::distance::LinkFrame::Joint(k) => frames[k - 1],
                    dualarm_math::distance::LinkFrame::Tool => arm.chain.tool_frame(&frames[6]),
                };
                for p in [f.point(&c.a), f.point(&c.b)] {
                    highest = highest.max(p.z.abs() + c.radius);
                }
            }
        }
    }
    assert!(
        highest < high && highest > 1.0,
        "links reach {highest} m of {high} m"
    );
    let shoulder = dumbo.find_link("left_arm.shoulder").expect("a link");
    let hand = dumbo.find_link("right_arm.hand").expect("a link");
    assert!(dumbo.find_link("left_arm.elbow").is_none() && dumbo.find_link("hand").is_none());
    let two = [bodies[0], bodies[0]];
    let pairs = dumbo.pairs_excluding(2, &[(shoulder, None), (hand, Some(1))]);
    let names: Vec<String> = pairs[21..].iter().map(|p| dumbo.pair_name(p)).collect();
    assert_eq!(names.len(), 16 - 2 - 1);
    assert!(!names.iter().any(|n| n.starts_with("left_arm.shoulder")));
    assert!(names.contains(&"right_arm.hand–obstacle[0]".to_string()));
    assert!(!names.contains(&"right_arm.hand–obstacle[1]".to_string()));
    let excluded = dumbo
        .link_geometry_excluding::<7>(&two, &[(shoulder, None), (hand, Some(1))])
        .expect("valid");
    assert_eq!(excluded.pairs(), pairs.as_slice());
}
