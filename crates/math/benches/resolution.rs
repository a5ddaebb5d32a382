//! Cost of one joint-resolution call (goal: ≤ 300 ns for one arm, 7 joints, 3 task rows), and
//! of keeping dumbo's links apart per tick (`links/…`, two 7-joint arms: its 21 link pairs, and
//! again with exp1's obstacle as a vertical capsule (6 more link–obstacle pairs) and both arms'
//! tool boxes): the distances and their Jacobians (goal ≤ 5 µs), building the constraints, the
//! constrained solve with constraints active (goal ≤ 20 µs) and the whole tick; with no pair
//! within d_i the solve is `resolve_group` (nothing beyond the distances).
//!
//! Every case runs twice: `wall/…` is criterion's usual wall-clock time; `cpu/…` measures the
//! thread's CPU time instead, which leaves out the time the thread was preempted, so that the
//! numbers stay meaningful on a shared, busy machine.

#[path = "../tests/links_common/mod.rs"]
mod links_common;
#[path = "../tests/resolution_common/mod.rs"]
mod resolution_common;

use criterion::measurement::{Measurement, ValueFormatter, WallTime};
use criterion::{Criterion, criterion_group, criterion_main};
use dualarm_math::clearance::{
    ClearanceParams, ClearanceSolver, Constraint, ToolBox, pair_constraints, tool_box_constraints,
};
use dualarm_math::distance::{Body, Distances, LinkGeometry, Pair, WorldCapsule};
use dualarm_math::resolution::*;
use nalgebra::{Matrix3, SVector, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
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

/// CPU time of the calling thread (CLOCK_THREAD_CPUTIME_ID), in ns.
struct ThreadCpuTime;

static WALL: WallTime = WallTime;

fn thread_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes only into the timespec it is given.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID) failed");
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Measurement for ThreadCpuTime {
    type Intermediate = u64;
    type Value = u64;
    fn start(&self) -> u64 {
        thread_cpu_ns()
    }
    fn end(&self, start: u64) -> u64 {
        thread_cpu_ns() - start
    }
    fn add(&self, a: &u64, b: &u64) -> u64 {
        a + b
    }
    fn zero(&self) -> u64 {
        0
    }
    fn to_f64(&self, value: &u64) -> f64 {
        *value as f64
    }
    fn formatter(&self) -> &dyn ValueFormatter {
        // Values are nanoseconds, as for wall time.
        WALL.formatter()
    }
}

fn bench_one<M: Measurement + 'static>(
    c: &mut Criterion<M>,
    prefix: &str,
    name: &str,
    params: ArmParams<7>,
    input: ArmInput<7>,
) {
    let arm = ArmResolver::new(params).expect("valid parameters");
    let mut out = [ArmResult::default()];
    c.bench_function(&format!("{prefix}/{name}"), |b| {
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

fn resolution<M: Measurement + 'static>(c: &mut Criterion<M>, prefix: &str) {
    // thesis-sim left arm at its start, asked for the run's initial ~3 m/s in the plane.
    let q_sim = degrees([90.0, 90.0, -90.0, 20.0, 0.0, 0.0, 0.0]);
    let (_, jac_sim) = thesis_sim().fk_jacobian(&q_sim);
    let u_sim = Vector3::new(2.0, -2.0, 0.0);
    let sim = ArmInput::new(jac_sim, q_sim, u_sim);
    // Reference point for this machine: bare DLS with constant damping, no limits, no report
    // (what Pinocchio's DLS computes), with nalgebra's Cholesky.
    let j3 = jac_sim.fixed_rows::<3>(0).into_owned();
    c.bench_function(&format!("{prefix}/baseline/plain_dls_7j_3rows"), |b| {
        b.iter(|| {
            let j = black_box(&j3);
            let a = j * j.transpose() + Matrix3::identity() * 1e-4;
            let y = a.cholesky().map(|c| c.solve(black_box(&u_sim)));
            black_box(y.map(|y| j.transpose() * y));
        })
    });
    bench_one(
        c,
        prefix,
        "resolve/1arm_7j_3rows",
        thesis_sim_params(TaskRows::Xyz),
        sim.clone(),
    );
    bench_one(
        c,
        prefix,
        "resolve/1arm_7j_2rows",
        thesis_sim_params(TaskRows::PlanarXy),
        sim.clone(),
    );
    bench_one(
        c,
        prefix,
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
    bench_one(
        c,
        prefix,
        "resolve/1arm_7j_3rows_posture",
        posture,
        sim.clone(),
    );
    // Elbow (joint 4) straight: the stretched arm is singular, so the damping is at λ_max.
    let q_sing = degrees([90.0, 90.0, -90.0, 0.0, 0.0, 0.0, 0.0]);
    let (_, jac_sing) = thesis_sim().fk_jacobian(&q_sing);
    let sing = ArmInput::new(jac_sing, q_sing, u_sim);
    let check = ArmResolver::new(thesis_sim_params(TaskRows::Xyz))
        .expect("valid")
        .resolve(&sing);
    assert!(
        check.flags & FLAG_DAMPED != 0,
        "the singular case must be damped"
    );
    bench_one(
        c,
        prefix,
        "resolve/1arm_7j_3rows_singular",
        thesis_sim_params(TaskRows::Xyz),
        sing,
    );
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
    bench_one(
        c,
        prefix,
        "resolve/1arm_7j_3rows_clamped",
        clamped,
        sim_clamp,
    );

    // dumbo experiment: left arm at its start, joints 2 and 4, planar rows.
    let q_l = degrees([90.0, 10.0, -90.0, -10.0, 0.0, -5.0, 0.0]);
    let q_r = degrees([-90.0, 10.0, -90.0, 10.0, 0.0, 5.0, 0.0]);
    let (_, jac_l) = dumbo(false).fk_jacobian(&q_l);
    let (_, jac_r) = dumbo(true).fk_jacobian(&q_r);
    let left = ArmInput::new(jac_l, q_l, Vector3::new(0.01, 0.02, 0.0));
    let right = ArmInput::new(jac_r, q_r, Vector3::new(-0.01, 0.02, 0.0));
    bench_one(
        c,
        prefix,
        "resolve/1arm_2j_2rows",
        dumbo_params(),
        left.clone(),
    );

    let arms = [
        ArmResolver::new(dumbo_params()).expect("valid"),
        ArmResolver::new(dumbo_params()).expect("valid"),
    ];
    let inputs = [left, right];
    let mut out = [ArmResult::default(), ArmResult::default()];
    c.bench_function(&format!("{prefix}/resolve_group/2arms_2j_2rows"), |b| {
        b.iter(|| {
            let report = resolve_group(&arms, black_box(&inputs), &mut out);
            black_box((&report, &out));
        })
    });
}

/// A tick of dumbo's link clearance: the joint states, the arms' resolver inputs.
struct LinkTick {
    q: Vec<V>,
    inputs: Vec<ArmInput<7>>,
}

/// d_s = 0.02 m, d_i = 0.1 m, ξ = 0.5 m/s at 100 Hz.
fn link_clearance() -> ClearanceParams {
    ClearanceParams::new(0.02, 0.1, 0.5, 0.01).expect("valid")
}

fn all_joint_params() -> ArmParams<7> {
    ArmParams {
        task: TaskRows::Xyz,
        actuated: 0b111_1111,
        ..dumbo_params()
    }
}

/// A seeded state of dumbo with `want_within` pairs or more within d_i (0: none) whose request
/// (0.3 m/s per tool point) the constraints change (`slowed`: and slow down), for arms with
/// every joint actuated; `want_obstacle`: a link–obstacle pair among them.
fn link_tick(
    geometry: &LinkGeometry<7>,
    want_within: usize,
    slowed: bool,
    want_obstacle: bool,
) -> LinkTick {
    let mut rng = StdRng::seed_from_u64(19);
    let params = link_clearance();
    let arms = [
        ArmResolver::new(all_joint_params()).expect("valid"),
        ArmResolver::new(all_joint_params()).expect("valid"),
    ];
    let mut distances = Distances::new(geometry);
    let mut solver = ClearanceSolver::new(2, 64);
    let mut constraints = Vec::new();
    let mut out = [ArmResult::default(), ArmResult::default()];
    loop {
        let target = rng.random_range(0.02..0.04);
        let mut state = || -> Vec<V> {
            (0..2)
                .map(|_| {
                    V::from_fn(|j, _| {
                        rng.random_range(-2.0..2.0) * if j % 2 == 1 { 1.0 } else { 1.5 }
                    })
                })
                .collect()
        };
        let q = if want_within == 0 {
            state()
        } else {
            links_common::near_state(
                geometry,
                params.safety,
                params.influence,
                target,
                &mut state,
            )
        };
        let inputs = links_common::resolver_inputs(geometry, &q, || {
            Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0)).normalize() * 0.3
        });
        distances
            .update(geometry, &q, params.influence)
            .expect("finite");
        constraints.clear();
        pair_constraints(&distances, &params, &mut constraints);
        let within = distances.within().len();
        if want_within == 0 {
            if within == 0 {
                return LinkTick { q, inputs };
            }
            continue;
        }
        let report = solver
            .resolve(&arms, &inputs, &constraints, &mut out)
            .expect("sizes match");
        let obstacle_within = distances
            .within()
            .iter()
            .any(|&i| distances.pairs()[i].arms[1].is_none());
        if within >= want_within
            && report.solved
            && (!slowed || report.constraint_scale < 1.0)
            && (!want_obstacle || obstacle_within)
        {
            eprintln!(
                "links: {within} pairs within d_i, {} active at the solution, σ = {:.3}, {} QP \
                 iterations",
                solver.active_constraints().len(),
                report.constraint_scale,
                report.iterations
            );
            return LinkTick { q, inputs };
        }
    }
}

/// dumbo's links and exp1's obstacle as a planar scenario makes it (a vertical capsule over its
/// disc, `Scenario::obstacle_capsules`), the fixed shoulders excluded: 21 + 6 pairs.
fn dumbo_with_obstacle() -> LinkGeometry<7> {
    let all = links_common::dumbo_geometry(&[WorldCapsule {
        a: Vector3::new(0.5, 0.65, -1.4645),
        b: Vector3::new(0.5, 0.65, 1.4645),
        radius: 0.05,
    }]);
    let pairs: Vec<Pair> = all
        .pairs()
        .iter()
        .copied()
        .filter(|p| !(matches!(p.b, Body::Obstacle(_)) && p.a.link == 0))
        .collect();
    LinkGeometry::new(all.arms().to_vec(), all.obstacles().to_vec(), pairs).expect("valid")
}

/// Each arm's tool box for a tick: every face 1 m from its tool point, except (`near`) the
/// +x face 0.04 m from it (between d_s and d_i).
fn tool_boxes(geometry: &LinkGeometry<7>, q: &[V], near: bool) -> Vec<(Vector3<f64>, ToolBox)> {
    geometry
        .arms()
        .iter()
        .zip(q)
        .map(|(arm, qa)| {
            let tool = arm.chain.fk_jacobian(qa).0.translation.vector;
            let mut b = ToolBox {
                min: tool - Vector3::repeat(1.0),
                max: tool + Vector3::repeat(1.0),
            };
            if near {
                b.max.x = tool.x + 0.04;
            }
            (tool, b)
        })
        .collect()
}

fn links<M: Measurement + 'static>(c: &mut Criterion<M>, prefix: &str) {
    let params = link_clearance();
    let arms = [
        ArmResolver::new(all_joint_params()).expect("valid"),
        ArmResolver::new(all_joint_params()).expect("valid"),
    ];
    let mut solver = ClearanceSolver::new(2, 64);
    let mut constraints: Vec<Constraint<7>> = Vec::with_capacity(64);
    let mut out = [ArmResult::default(), ArmResult::default()];
    // dumbo's 21 link pairs; then with exp1's obstacle (6 link–obstacle pairs) and both arms'
    // tool boxes (6 faces each, one within d_i in the active cases).
    for (geometry, label, with_boxes) in [
        (links_common::dumbo_geometry(&[]), "dumbo_21_pairs", false),
        (dumbo_with_obstacle(), "dumbo_27_pairs_obstacle_boxes", true),
    ] {
        let mut distances = Distances::new(&geometry);
        for (name, want_within, slowed) in [
            ("none_within", 0, false),
            ("active", 2, false),
            ("active_slowed", 3, true),
        ] {
            let tick = link_tick(
                &geometry,
                want_within,
                slowed,
                with_boxes && want_within > 0,
            );
            let boxes = if with_boxes {
                tool_boxes(&geometry, &tick.q, want_within > 0)
            } else {
                Vec::new()
            };
            distances
                .update(&geometry, &tick.q, params.influence)
                .expect("finite");
            let obstacle_within = distances
                .within()
                .iter()
                .filter(|&&i| distances.pairs()[i].arms[1].is_none())
                .count();
            eprintln!(
                "{label}/{name}: {} pairs within d_i ({obstacle_within} link-obstacle)",
                distances.within().len()
            );
            c.bench_function(
                &format!("{prefix}/links/distances_jacobians/{label}_{name}"),
                |b| {
                    b.iter(|| {
                        let r = distances.update(&geometry, black_box(&tick.q), params.influence);
                        black_box((&r, distances.pairs()));
                    })
                },
            );
            let build = |distances: &Distances<7>, constraints: &mut Vec<Constraint<7>>| {
                constraints.clear();
                pair_constraints(distances, &params, constraints);
                for (arm, ((tool, b), input)) in boxes.iter().zip(&tick.inputs).enumerate() {
                    tool_box_constraints(arm, b, tool, &input.jacobian, &params, constraints);
                }
            };
            c.bench_function(&format!("{prefix}/links/constraints/{label}_{name}"), |b| {
                b.iter(|| {
                    build(&distances, &mut constraints);
                    black_box(&constraints);
                })
            });
            build(&distances, &mut constraints);
            c.bench_function(
                &format!(
                    "{prefix}/links/constrained_solve/{label}_{name}_{}_constraints",
                    constraints.len()
                ),
                |b| {
                    b.iter(|| {
                        let r =
                            solver.resolve(&arms, black_box(&tick.inputs), &constraints, &mut out);
                        black_box((&r, &out));
                    })
                },
            );
            let report = solver
                .resolve(&arms, &tick.inputs, &constraints, &mut out)
                .expect("sizes match");
            eprintln!(
                "{label}/{name}: {} constraints, {} active at the solution, solved {}, σ = {:.3}",
                constraints.len(),
                solver.active_constraints().len(),
                report.solved,
                report.constraint_scale
            );
            c.bench_function(&format!("{prefix}/links/tick/{label}_{name}"), |b| {
                b.iter(|| {
                    let r = distances.update(&geometry, black_box(&tick.q), params.influence);
                    build(&distances, &mut constraints);
                    let s = solver.resolve(&arms, black_box(&tick.inputs), &constraints, &mut out);
                    black_box((&r, &s, &out));
                })
            });
        }
    }
}

fn wall(c: &mut Criterion) {
    resolution(c, "wall");
    links(c, "wall");
}

fn cpu(c: &mut Criterion<ThreadCpuTime>) {
    resolution(c, "cpu");
    links(c, "cpu");
}

criterion_group!(wall_time, wall);
criterion_group! {
    name = cpu_time;
    config = Criterion::default().with_measurement(ThreadCpuTime);
    targets = cpu
}
criterion_main!(wall_time, cpu_time);
