//! Joint resolution kept clear (`dualarm_math::clearance`), over random joint states and
//! requests of dumbo's two arms among two obstacles (link–link and link–obstacle pairs alike):
//! bit-identical to `resolve_group` when no pair is within the
//! influence distance; with constraints active, every pair's one-step-predicted distance stays at
//! or above d_s while the speed limits, the position limits, the braked joints and the common
//! scale across the arms still hold.

mod links_common;

use dualarm_math::clearance::{
    ClearanceParams, ClearanceSolver, Constraint, ConstraintSource, pair_constraints,
    pair_constraints_by_kind,
};
use dualarm_math::distance::{Distances, LinkGeometry, WorldCapsule};
use dualarm_math::resolution::*;
use links_common::*;
use nalgebra::{SMatrix, SVector, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

type V = SVector<f64, 7>;

const DT: f64 = 0.01;
const SAFETY: f64 = 0.02;
const INFLUENCE: f64 = 0.1;
const GAIN: f64 = 0.5;

fn clearance() -> ClearanceParams {
    ClearanceParams::new(SAFETY, INFLUENCE, GAIN, DT).expect("valid")
}

/// dumbo's links and two obstacles within the arms' reach: a planar scenario's obstacle (a
/// vertical capsule over a disc in front of the robot, spanning every height a link reaches)
/// and a sphere beside the right arm.
fn dumbo_with_obstacles() -> LinkGeometry<7> {
    let column = Vector3::new(0.0, 0.6, 0.0);
    let sphere = Vector3::new(0.5, 0.3, 0.2);
    dumbo_geometry(&[
        WorldCapsule {
            a: column - Vector3::z() * 1.4645,
            b: column + Vector3::z() * 1.4645,
            radius: 0.05,
        },
        WorldCapsule {
            a: sphere,
            b: sphere,
            radius: 0.08,
        },
    ])
}

/// One random case: the arms' resolvers, inputs and the constraints of the pairs within d_i.
struct Case {
    arms: Vec<ArmResolver<7>>,
    inputs: Vec<ArmInput<7>>,
    distances: Distances<7>,
    constraints: Vec<Constraint<7>>,
}

fn random_case(rng: &mut impl Rng, geometry: &LinkGeometry<7>, speed: f64, near: bool) -> Case {
    let (task, actuated) = match rng.random_range(0..4) {
        // As in the experiments: joints 2 and 4, planar.
        0 => (TaskRows::PlanarXy, 0b000_1010),
        1 => (TaskRows::PlanarXy, 0b111_1111),
        2 => (TaskRows::Xyz, 0b111_1111),
        _ => loop {
            let mask = rng.random_range(1..128u32);
            if mask.count_ones() >= 3 {
                break (TaskRows::Xyz, mask);
            }
        },
    };
    let p = dumbo_arm_params(task, actuated, DT);
    // Mostly just beyond d_s, where the damper allows the least approach speed.
    let target = SAFETY + (INFLUENCE - SAFETY) * rng.random_range(0.0f64..1.0).powi(3);
    let mut state = || -> Vec<V> {
        (0..geometry.arms().len())
            .map(|_| V::from_fn(|j, _| rng.random_range(p.q_min[j]..p.q_max[j])))
            .collect()
    };
    let q = if near {
        near_state(geometry, SAFETY, INFLUENCE, target, &mut state)
    } else {
        state()
    };
    let mut arms = Vec::new();
    let mut inputs = Vec::new();
    for (arm, qa) in geometry.arms().iter().zip(&q) {
        let qa = *qa;
        let (_, jacobian) = arm.chain.fk_jacobian(&qa);
        let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)) * speed;
        inputs.push(ArmInput::new(jacobian, qa, v));
        arms.push(ArmResolver::new(p.clone()).expect("valid parameters"));
    }
    let mut distances = Distances::new(geometry);
    distances.update(geometry, &q, INFLUENCE).expect("finite");
    let mut constraints = Vec::new();
    pair_constraints(&distances, &clearance(), &mut constraints);
    Case {
        arms,
        inputs,
        distances,
        constraints,
    }
}

fn rate(c: &Constraint<7>, out: &[ArmResult<7>]) -> f64 {
    c.arms
        .iter()
        .zip(&c.rows)
        .filter_map(|(arm, row)| arm.map(|a| row.dot(&out[a].qdot)))
        .sum()
}

fn task_velocity(input: &ArmInput<7>, task: TaskRows, qdot: &V) -> SVector<f64, 6> {
    let mut v = input.jacobian * qdot;
    for r in task.count()..6 {
        v[r] = 0.0;
    }
    v
}

#[test]
fn without_a_pair_within_the_influence_distance_the_result_is_bit_identical() {
    let mut rng = StdRng::seed_from_u64(11);
    let geometry = dumbo_with_obstacles();
    let mut solver = ClearanceSolver::<7>::new(2, 64);
    let (mut free, mut satisfied) = (0, 0);
    for k in 0..20_000 {
        let case = random_case(&mut rng, &geometry, 0.3, k % 2 == 0);
        let mut want = vec![ArmResult::default(); 2];
        let group = resolve_group(&case.arms, &case.inputs, &mut want).expect("sizes match");
        let mut got = vec![ArmResult::default(); 2];
        let constraints = if case.distances.within().is_empty() {
            free += 1;
            &case.constraints[..]
        } else if case.constraints.iter().all(|c| rate(c, &want) >= c.bound) {
            // Pairs within d_i that today's result already keeps: also unchanged.
            satisfied += 1;
            &case.constraints[..]
        } else {
            continue;
        };
        let report = solver
            .resolve(&case.arms, &case.inputs, constraints, &mut got)
            .expect("sizes match");
        assert_eq!(got, want);
        assert_eq!(report.group, group);
        assert_eq!((report.constraint_scale, report.solved), (1.0, false));
        assert!(solver.active_constraints().is_empty());
    }
    println!("{free} cases without a pair within d_i, {satisfied} with pairs already kept");
    assert!(free > 1000 && satisfied > 100, "{free} {satisfied}");
}

#[test]
fn active_constraints_keep_the_predicted_distance_and_every_limit() {
    let mut rng = StdRng::seed_from_u64(12);
    let geometry = dumbo_with_obstacles();
    let mut solver = ClearanceSolver::<7>::new(2, 64);
    let (mut solved, mut slowed, mut redundant, mut violated) = (0, 0, 0, 0);
    // Constraints of link–obstacle pairs in the constrained solves, and of those binding.
    let (mut obstacle_constraints, mut obstacle_active) = (0, 0);
    let mut worst_prediction = f64::INFINITY;
    let mut worst_actual = f64::INFINITY;
    let mut probe = Distances::new(&geometry);
    let mut clean = 0;
    for case_index in 0..20_000 {
        let speed = rng.random_range(0.05..1.0);
        let case = random_case(&mut rng, &geometry, speed, case_index % 4 != 0);
        if case.constraints.is_empty() {
            continue;
        }
        // Every pair at or beyond d_s: q̇ = 0 is feasible, so the damper must always be met.
        let all_outside_safety = case.distances.pairs().iter().all(|p| p.distance >= SAFETY);
        let mut unconstrained = vec![ArmResult::default(); 2];
        resolve_group(&case.arms, &case.inputs, &mut unconstrained).expect("sizes match");
        let mut out = vec![ArmResult::default(); 2];
        let report = solver
            .resolve(&case.arms, &case.inputs, &case.constraints, &mut out)
            .expect("sizes match");
        if !report.solved {
            continue;
        }
        solved += 1;
        let sigma = report.constraint_scale;
        assert!((0.0..=1.0).contains(&sigma));
        slowed += usize::from(sigma < 1.0);
        let any_violated = out.iter().any(|o| o.flags & FLAG_CLEARANCE_VIOLATED != 0);
        violated += usize::from(any_violated);
        if all_outside_safety {
            clean += 1;
            assert!(
                !any_violated,
                "case {case_index}: flagged with every pair beyond d_s"
            );
        }
        for (a, ((arm, input), o)) in case.arms.iter().zip(&case.inputs).zip(&out).enumerate() {
            let p = arm.params();
            for j in 0..7 {
                let qd = o.qdot[j];
                if p.actuated & (1 << j) == 0 {
                    assert_eq!(qd, 0.0, "case {case_index}: braked joint {j} of arm {a}");
                    continue;
                }
                assert!(
                    qd.abs() <= p.qd_max[j] * (1.0 + 1e-12),
                    "case {case_index}: arm {a} joint {j} at {qd} rad/s"
                );
                let next = input.q[j] + qd * DT;
                assert!(
                    next >= p.q_min[j] - 1e-12 && next <= p.q_max[j] + 1e-12,
                    "case {case_index}: arm {a} joint {j} steps to {next}"
                );
            }
            // One factor for every arm: each tool point keeps its direction and scales by σ.
            let want = task_velocity(input, p.task, &unconstrained[a].qdot) * sigma;
            let got = task_velocity(input, p.task, &o.qdot);
            assert!(
                (got - want).norm() <= 1e-9 * (1.0 + want.norm()),
                "case {case_index}: arm {a} task velocity {got} vs σ·{want}"
            );
            let null_motion = o.qdot - unconstrained[a].qdot * sigma;
            redundant += usize::from(null_motion.norm() > 1e-9);
        }
        for (k, c) in case.constraints.iter().enumerate() {
            let ConstraintSource::Pair(i) = c.source else {
                unreachable!("pair constraints only")
            };
            if c.arms[1].is_none() {
                obstacle_constraints += 1;
                obstacle_active += usize::from(solver.active_constraints().contains(&k));
            }
            let d = case.distances.pairs()[i].distance;
            let r = rate(c, &out);
            if any_violated {
                // A pair that could not be separated at the damper's rate is kept from closing.
                assert!(
                    r >= c.bound.min(0.0) - 1e-9,
                    "case {case_index}: pair {i} closes at {r}"
                );
            } else {
                assert!(
                    r >= c.bound - 1e-9,
                    "case {case_index}: pair {i}: {r} < {}",
                    c.bound
                );
            }
            if d >= SAFETY {
                let predicted = d + r * DT;
                worst_prediction = worst_prediction.min(predicted - SAFETY);
                assert!(
                    predicted >= SAFETY - 1e-9,
                    "case {case_index}: pair {i} from {d} predicted at {predicted}"
                );
            }
        }
        // The distances after the step, for the record: the linear prediction's error is second
        // order in the step.
        let next: Vec<V> = case
            .inputs
            .iter()
            .zip(&out)
            .map(|(i, o)| i.q + o.qdot * DT)
            .collect();
        probe.update(&geometry, &next, INFLUENCE).expect("finite");
        for c in &case.constraints {
            let ConstraintSource::Pair(i) = c.source else {
                unreachable!()
            };
            if case.distances.pairs()[i].distance >= SAFETY {
                worst_actual = worst_actual.min(probe.pairs()[i].distance - SAFETY);
            }
        }
    }
    println!(
        "{solved} constrained solves ({clean} with every pair beyond d_s, {slowed} slowed, \
         {redundant} arm results using the null space, {violated} with a pair inside d_s that \
         could not be separated; {obstacle_constraints} link-obstacle constraints, \
         {obstacle_active} binding); worst predicted distance - d_s = {worst_prediction:.2e} m, \
         worst distance after the step - d_s = {worst_actual:.2e} m"
    );
    assert!(
        solved > 2000 && clean > 1000 && slowed > 1000 && redundant > 1000,
        "too few active cases"
    );
    assert!(
        obstacle_constraints > 1000 && obstacle_active > 300,
        "too few link-obstacle constraints: {obstacle_constraints} ({obstacle_active} binding)"
    );
}

#[test]
fn a_pair_inside_the_safety_distance_is_kept_from_closing_and_flagged() {
    // Two arms of one joint each in the plane, links facing along x, 1 cm apart (< d_s): the
    // damper asks them to separate at 0.5 · (0.02 − 0.01)/0.08 m/s, but the task rows use up
    // the only joint, so only slowing is possible: they stop, flagged.
    let p = ArmParams {
        task: TaskRows::PlanarXy,
        actuated: 0b11,
        q_min: SVector::<f64, 2>::repeat(-3.0),
        q_max: SVector::<f64, 2>::repeat(3.0),
        qd_max: SVector::<f64, 2>::repeat(1.0),
        position_margin: 0.01,
        dt: DT,
        sigma_threshold: 0.02,
        lambda_max: 0.02,
        posture: None,
    };
    let arms = vec![
        ArmResolver::new(p.clone()).unwrap(),
        ArmResolver::new(p).unwrap(),
    ];
    let mut jacobian = SMatrix::<f64, 6, 2>::zeros();
    jacobian[(0, 0)] = 0.5;
    jacobian[(1, 1)] = 0.5;
    let q = SVector::<f64, 2>::zeros();
    // Arm 0 is asked towards +x, arm 1 towards −x: towards each other.
    let inputs = vec![
        ArmInput::new(jacobian, q, Vector3::new(0.05, 0.0, 0.0)),
        ArmInput::new(jacobian, q, Vector3::new(-0.05, 0.0, 0.0)),
    ];
    let params = clearance();
    let mut row = SVector::<f64, 2>::zeros();
    row[0] = -0.5; // arm 0 moving +x closes the gap
    let constraint = Constraint {
        arms: [Some(0), Some(1)],
        rows: [row, -row],
        bound: params.damper(0.01),
        source: ConstraintSource::Pair(0),
    };
    assert!(constraint.bound > 0.0);
    let mut solver = ClearanceSolver::<2>::new(2, 4);
    let mut out = vec![ArmResult::default(); 2];
    let report = solver
        .resolve(&arms, &inputs, &[constraint], &mut out)
        .unwrap();
    assert!(report.solved);
    assert_eq!(report.constraint_scale, 0.0);
    for o in &out {
        assert!(o.qdot.norm() < 1e-12, "{}", o.qdot);
        assert_ne!(o.flags & FLAG_CLEARANCE_VIOLATED, 0);
        assert_ne!(o.flags & FLAG_CLEARANCE_SCALED, 0);
    }
    assert_eq!(solver.active_constraints(), &[0]);
    // Asked apart instead, the same pair is left alone (its damper is already met).
    let apart = vec![
        ArmInput::new(jacobian, q, Vector3::new(-0.05, 0.0, 0.0)),
        ArmInput::new(jacobian, q, Vector3::new(0.05, 0.0, 0.0)),
    ];
    let report = solver
        .resolve(&arms, &apart, &[constraint], &mut out)
        .unwrap();
    assert!(!report.solved);
    assert!(out.iter().all(|o| o.flags & FLAG_CLEARANCE_VIOLATED == 0));
}

#[test]
fn bad_constraints_are_errors_or_stop_the_group() {
    let mut rng = StdRng::seed_from_u64(13);
    let geometry = dumbo_geometry(&[]);
    let case = loop {
        let case = random_case(&mut rng, &geometry, 0.3, true);
        if !case.constraints.is_empty() {
            break case;
        }
    };
    let mut out = vec![ArmResult::default(); 2];
    let mut small = ClearanceSolver::<7>::new(2, 0);
    assert!(matches!(
        small.resolve(&case.arms, &case.inputs, &case.constraints, &mut out),
        Err(Error::ConstraintCapacity { capacity: 0, .. })
    ));
    assert!(out.iter().all(|o| o.qdot == V::zeros()));
    let mut solver = ClearanceSolver::<7>::new(2, 64);
    let mut foreign = case.constraints[0];
    foreign.arms[0] = Some(2);
    assert!(matches!(
        solver.resolve(&case.arms, &case.inputs, &[foreign], &mut out),
        Err(Error::ConstraintArm {
            arm: 2,
            arms: 2,
            ..
        })
    ));
    let mut nan = case.constraints[0];
    nan.bound = f64::NAN;
    let report = solver
        .resolve(&case.arms, &case.inputs, &[nan], &mut out)
        .expect("a non-finite constraint stops the group");
    assert_eq!(report.group.flags, FLAG_NON_FINITE);
    assert!(
        out.iter()
            .all(|o| o.qdot == V::zeros() && o.flags == FLAG_NON_FINITE)
    );
}

#[test]
fn the_tool_point_slows_to_a_stop_at_a_box_face() {
    use dualarm_math::clearance::{ToolBox, tool_box_constraints};
    let mut rng = StdRng::seed_from_u64(14);
    let geometry = dumbo_geometry(&[]);
    let damper = clearance();
    let mut solver = ClearanceSolver::<7>::new(2, 64);
    let (mut solved, mut slowed) = (0, 0);
    let mut worst = f64::INFINITY;
    for case_index in 0..5000 {
        let task = [TaskRows::PlanarXy, TaskRows::Xyz][case_index % 2];
        let actuated = [0b000_1010, 0b111_1111][case_index % 2];
        let p = dumbo_arm_params(task, actuated, DT);
        let arms = vec![
            ArmResolver::new(p.clone()).unwrap(),
            ArmResolver::new(p.clone()).unwrap(),
        ];
        let q: Vec<V> = (0..2)
            .map(|_| V::from_fn(|j, _| rng.random_range(p.q_min[j]..p.q_max[j])))
            .collect();
        let mut inputs = Vec::new();
        let mut tools = Vec::new();
        for (arm, qa) in geometry.arms().iter().zip(&q) {
            let (pose, jacobian) = arm.chain.fk_jacobian(qa);
            tools.push(pose.translation.vector);
            let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)) * 0.3;
            inputs.push(ArmInput::new(jacobian, *qa, v));
        }
        // Arm 0's box: one face (an axis the task moves) between d_s and d_i from the tool point
        // and the request towards it; the others 1 m away.
        let axis = rng.random_range(0..task.count());
        let upper = rng.random_bool(0.5);
        let gap = rng.random_range(SAFETY..INFLUENCE);
        let tool = tools[0];
        let mut tool_box = ToolBox {
            min: tool - Vector3::repeat(1.0),
            max: tool + Vector3::repeat(1.0),
        };
        let toward = if upper { 1.0 } else { -1.0 };
        if upper {
            tool_box.max[axis] = tool[axis] + gap;
        } else {
            tool_box.min[axis] = tool[axis] - gap;
        }
        inputs[0].velocity[axis] = toward * rng.random_range(0.05..0.3);
        let mut constraints = Vec::new();
        tool_box_constraints(
            0,
            &tool_box,
            &tool,
            &inputs[0].jacobian,
            &damper,
            &mut constraints,
        );
        assert_eq!(constraints.len(), 1, "only the near face");
        assert_eq!(
            constraints[0].source,
            ConstraintSource::ToolBox {
                arm: 0,
                axis,
                upper
            }
        );
        let mut unconstrained = vec![ArmResult::default(); 2];
        resolve_group(&arms, &inputs, &mut unconstrained).unwrap();
        let mut out = vec![ArmResult::default(); 2];
        let report = solver
            .resolve(&arms, &inputs, &constraints, &mut out)
            .unwrap();
        if !report.solved {
            continue;
        }
        solved += 1;
        slowed += usize::from(report.constraint_scale < 1.0);
        // The face distance's rate is the tool velocity along the axis, away from the face.
        let tool_rate = (inputs[0].jacobian * out[0].qdot)[axis] * -toward;
        let predicted = gap + tool_rate * DT;
        worst = worst.min(predicted - SAFETY);
        assert!(
            predicted >= SAFETY - 1e-9,
            "case {case_index}: face at {gap}, predicted {predicted}"
        );
        assert!(out.iter().all(|o| o.flags & FLAG_CLEARANCE_VIOLATED == 0));
        for o in &out {
            for j in 0..7 {
                if actuated & (1 << j) == 0 {
                    assert_eq!(o.qdot[j], 0.0);
                }
            }
        }
        // Arm 1 has no face near: it still moves as σ times its own result.
        let want =
            task_velocity(&inputs[1], task, &unconstrained[1].qdot) * report.constraint_scale;
        let got = task_velocity(&inputs[1], task, &out[1].qdot);
        assert!((got - want).norm() <= 1e-9 * (1.0 + want.norm()));
    }
    println!(
        "{solved} tool-box solves ({slowed} slowed); worst predicted face distance - d_s = {worst:.2e} m"
    );
    assert!(solved > 500 && slowed > 100, "{solved} {slowed}");
    // Outside the box the face asks to come back in (a positive bound).
    let mut constraints = Vec::new();
    let tool_box = ToolBox {
        min: Vector3::new(0.4, -1.0, -1.0),
        max: Vector3::new(1.0, 1.0, 1.0),
    };
    tool_box_constraints(
        1,
        &tool_box,
        &Vector3::new(0.35, 0.0, 0.0),
        &SMatrix::<f64, 6, 7>::zeros(),
        &damper,
        &mut constraints,
    );
    assert_eq!(constraints.len(), 1);
    assert!(constraints[0].bound > 0.0);
    assert_eq!(constraints[0].arms, [Some(1), None]);
}

/// Each kind of pair is constrained within its own influence distance by its own damper: the
/// link–link pairs by `links`, the link–obstacle pairs by `obstacles`.
#[test]
fn link_and_obstacle_pairs_get_their_own_damper() {
    let mut rng = StdRng::seed_from_u64(16);
    let geometry = dumbo_with_obstacles();
    let links = clearance();
    let obstacles = ClearanceParams::new(0.005, 0.04, 0.2, DT).expect("valid");
    let mut distances = Distances::new(&geometry);
    let mut constraints = Vec::new();
    let mut seen = [0usize; 2];
    let p = dumbo_arm_params(TaskRows::Xyz, 0b111_1111, DT);
    for _ in 0..3000 {
        let q: Vec<V> = (0..2)
            .map(|_| V::from_fn(|j, _| rng.random_range(p.q_min[j]..p.q_max[j])))
            .collect();
        distances
            .update(&geometry, &q, links.influence.max(obstacles.influence))
            .expect("finite");
        constraints.clear();
        pair_constraints_by_kind(&distances, &links, &obstacles, &mut constraints);
        let mut want = Vec::new();
        for (i, d) in distances.pairs().iter().enumerate() {
            let kind = if d.arms[1].is_none() {
                &obstacles
            } else {
                &links
            };
            if d.distance < kind.influence {
                want.push((i, kind.damper(d.distance)));
            }
        }
        let got: Vec<(usize, f64)> = constraints
            .iter()
            .map(|c| match c.source {
                ConstraintSource::Pair(i) => (i, c.bound),
                other => panic!("{other:?}"),
            })
            .collect();
        assert_eq!(got, want);
        for &(i, _) in &want {
            seen[usize::from(distances.pairs()[i].arms[1].is_none())] += 1;
        }
    }
    assert!(seen[0] > 100 && seen[1] > 100, "{seen:?}");
}

/// A tool point driven at 0.1 m/s straight at a face of dumbo's left tool box (the earlier
/// driver's box, config/robots/dumbo.ron) slows to a stop at it: step after step the one-step
/// prediction and the true face distance stay at or beyond d_s, the speed and position limits
/// hold, and after 10 s the tool point rests within 2 mm of d_s from the face.
#[test]
fn a_tool_point_driven_into_a_box_face_stops_at_it() {
    use dualarm_math::clearance::{ToolBox, tool_box_constraints};
    let geometry = dumbo_geometry(&[]);
    let tool_box = ToolBox {
        min: Vector3::new(-0.6, 0.4, -0.5),
        max: Vector3::new(0.0, 0.9995, 0.5),
    };
    let damper = clearance();
    let p = dumbo_arm_params(TaskRows::Xyz, 0b111_1111, DT);
    let arms = vec![ArmResolver::new(p.clone()).unwrap()];
    let chain = &geometry.arms()[0].chain;
    let mut rng = StdRng::seed_from_u64(17);
    let mut solver = ClearanceSolver::<7>::new(1, 6);
    let mut worst = f64::INFINITY;
    let mut runs = 0;
    while runs < 6 {
        // A start well inside the box, away from every face but the one driven at.
        let mut q = V::from_fn(|j, _| rng.random_range(p.q_min[j]..p.q_max[j]) * 0.8);
        let start = chain.fk_jacobian(&q).0.translation.vector;
        let inside = (0..3).all(|k| {
            start[k] - tool_box.min[k] > 2.0 * INFLUENCE
                && tool_box.max[k] - start[k] > 2.0 * INFLUENCE
        });
        if !inside {
            continue;
        }
        runs += 1;
        let axis = runs % 3;
        let upper = runs % 2 == 0;
        let toward = if upper { 1.0 } else { -1.0 };
        let face = |x: &Vector3<f64>| {
            if upper {
                tool_box.max[axis] - x[axis]
            } else {
                x[axis] - tool_box.min[axis]
            }
        };
        let mut request = Vector3::zeros();
        request[axis] = 0.1 * toward;
        let mut out = vec![ArmResult::default()];
        let mut constraints = Vec::new();
        let mut tool = start;
        for step in 0..1000 {
            let (pose, jacobian) = chain.fk_jacobian(&q);
            tool = pose.translation.vector;
            let inputs = vec![ArmInput::new(jacobian, q, request)];
            constraints.clear();
            tool_box_constraints(0, &tool_box, &tool, &jacobian, &damper, &mut constraints);
            solver
                .resolve(&arms, &inputs, &constraints, &mut out)
                .expect("sizes match");
            let rate = (jacobian * out[0].qdot)[axis] * -toward;
            let predicted = face(&tool) + rate * DT;
            worst = worst.min(face(&tool) - SAFETY);
            assert!(
                predicted >= SAFETY - 1e-9 && face(&tool) >= SAFETY - 1e-4,
                "run {runs} step {step}: face at {}, predicted {predicted}",
                face(&tool)
            );
            for j in 0..7 {
                assert!(out[0].qdot[j].abs() <= p.qd_max[j] * (1.0 + 1e-12));
                let next = q[j] + out[0].qdot[j] * DT;
                assert!(next >= p.q_min[j] - 1e-12 && next <= p.q_max[j] + 1e-12);
            }
            q += out[0].qdot * DT;
        }
        let rest = face(&tool);
        assert!(
            (SAFETY - 1e-4..SAFETY + 2e-3).contains(&rest),
            "run {runs}: the tool point rests {rest} m from the face"
        );
    }
    println!("box face runs: worst face distance - d_s over every step = {worst:.2e} m");
}
