//! The link geometry of `config/robots/dumbo.ron` and `thesis-sim.ron` built directly (the math
//! crate cannot read robot files); `crates/config/tests/link_distances.rs` checks that these are
//! equal to what the files load to. Shared by the distance and clearance tests and the bench.
#![allow(dead_code)]

use dualarm_math::distance::{
    ArmLinks, Body, Capsule, Distances, LinkFrame, LinkGeometry, LinkRef, Pair, WorldCapsule,
};
use dualarm_math::kinematics::{DhChain, DhJoint, DhRow, rows_transform};
use dualarm_math::resolution::{ArmInput, ArmParams, TaskRows};
use nalgebra::{SVector, Vector3};
use rand::Rng;

fn row(alpha_deg: f64, a: f64, theta_deg: f64, d: f64) -> DhRow {
    DhRow {
        alpha: alpha_deg.to_radians(),
        a,
        theta: theta_deg.to_radians(),
        d,
    }
}

fn joint(alpha_deg: f64, offset_deg: f64, d: f64) -> DhJoint {
    DhJoint::new(alpha_deg.to_radians(), 0.0, offset_deg.to_radians(), d)
}

fn lwa3_joints(third_offset_deg: f64, first_offset_deg: f64) -> [DhJoint; 7] {
    [
        joint(0.0, first_offset_deg, 0.0),
        joint(-90.0, 180.0, 0.0),
        joint(-90.0, third_offset_deg, 0.313),
        joint(-90.0, 180.0, 0.0),
        joint(-90.0, 180.0, 0.2665),
        joint(-90.0, 180.0, 0.0),
        joint(-90.0, 180.0, 0.0),
    ]
}

fn capsule(frame: LinkFrame, from: [f64; 3], to: [f64; 3], radius: f64) -> Capsule {
    Capsule {
        frame,
        a: Vector3::from(from),
        b: Vector3::from(to),
        radius,
    }
}

/// Every pair of links (of one arm and of both, arm-major) except `excluded` (by index into
/// the arm-major list of links).
fn pairs_except(links_per_arm: &[usize], excluded: &[(usize, usize)]) -> Vec<Pair> {
    let all: Vec<LinkRef> = links_per_arm
        .iter()
        .enumerate()
        .flat_map(|(arm, &n)| (0..n).map(move |link| LinkRef { arm, link }))
        .collect();
    let mut pairs = Vec::new();
    for i in 0..all.len() {
        for j in i + 1..all.len() {
            if !excluded.contains(&(i, j)) {
                pairs.push(Pair {
                    a: all[i],
                    b: Body::Link(all[j]),
                });
            }
        }
    }
    pairs
}

/// Every link against every obstacle, link-major (as `Robot::link_geometry` appends them).
fn obstacle_pairs(links_per_arm: &[usize], obstacles: usize) -> Vec<Pair> {
    let mut pairs = Vec::new();
    for (arm, &n) in links_per_arm.iter().enumerate() {
        for link in 0..n {
            for o in 0..obstacles {
                pairs.push(Pair {
                    a: LinkRef { arm, link },
                    b: Body::Obstacle(o),
                });
            }
        }
    }
    pairs
}

/// dumbo: shoulder, upper_arm, forearm, hand per arm (21 link pairs), plus `obstacles`.
pub fn dumbo_geometry(obstacles: &[WorldCapsule]) -> LinkGeometry<7> {
    let tool = rows_transform(&[row(0.0, 0.0, 0.0, 0.42)]);
    let links = || {
        vec![
            capsule(LinkFrame::Base, [0.0, 0.0, -0.16], [0.0; 3], 0.051),
            capsule(LinkFrame::Joint(3), [0.0, 0.0, -0.313], [0.0; 3], 0.051),
            capsule(LinkFrame::Joint(5), [0.0, 0.0, -0.2665], [0.0; 3], 0.045),
            capsule(LinkFrame::Tool, [0.0, 0.0, -0.42], [0.0; 3], 0.045),
        ]
    };
    let arms = vec![
        ArmLinks {
            chain: DhChain::new(
                rows_transform(&[row(0.0, -0.274, -90.0, 0.0), row(90.0, 0.0, 0.0, 0.0)]),
                lwa3_joints(90.0, 90.0),
                tool,
            ),
            links: links(),
        },
        ArmLinks {
            chain: DhChain::new(
                rows_transform(&[row(0.0, 0.274, 90.0, 0.0), row(90.0, 0.0, 0.0, 0.0)]),
                lwa3_joints(270.0, 90.0),
                tool,
            ),
            links: links(),
        },
    ];
    // Links 0..4 left, 4..8 right: the joints within each arm and the two shoulders.
    let excluded = [(0, 1), (1, 2), (2, 3), (4, 5), (5, 6), (6, 7), (0, 4)];
    let mut pairs = pairs_except(&[4, 4], &excluded);
    pairs.extend(obstacle_pairs(&[4, 4], obstacles.len()));
    LinkGeometry::new(arms, obstacles.to_vec(), pairs).expect("dumbo's geometry is valid")
}

/// thesis-sim: upper_arm, forearm per arm, both arms at the origin (3 link pairs).
pub fn thesis_sim_geometry(obstacles: &[WorldCapsule]) -> LinkGeometry<7> {
    let base = rows_transform(&[row(0.0, 0.0, 0.0, 0.0), row(0.0, 0.0, 0.0, 0.0)]);
    let tool = rows_transform(&[row(0.0, 0.0, 0.0, 0.01)]);
    let arm = || ArmLinks {
        chain: DhChain::new(base, lwa3_joints(180.0, 0.0), tool),
        links: vec![
            capsule(LinkFrame::Joint(3), [0.0, 0.0, -0.313], [0.0; 3], 0.051),
            capsule(LinkFrame::Joint(5), [0.0, 0.0, -0.2665], [0.0; 3], 0.045),
        ],
    };
    let mut pairs = pairs_except(&[2, 2], &[(0, 1), (2, 3), (0, 2)]);
    pairs.extend(obstacle_pairs(&[2, 2], obstacles.len()));
    LinkGeometry::new(vec![arm(), arm()], obstacles.to_vec(), pairs)
        .expect("thesis-sim's geometry is valid")
}

/// A joint state with every joint uniform in ±π.
pub fn random_q(rng: &mut impl Rng) -> SVector<f64, 7> {
    SVector::from_fn(|_, _| rng.random_range(-std::f64::consts::PI..std::f64::consts::PI))
}

/// The closest distance between a point and a segment, by projection (independent of the
/// segment–segment closed form under test).
pub fn point_segment_distance(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let d = b - a;
    let len2 = d.norm_squared();
    let t = if len2 > 0.0 {
        ((p - a).dot(&d) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (a + d * t - p).norm()
}

/// Brute-force segment–segment distance: the point–segment distance sampled at 2001 points
/// along the first segment, then a golden-section search of the bracket around the best sample
/// (the point–segment distance is convex along a segment), to ~1e-13 m.
pub fn brute_force_segment_distance(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> f64 {
    const SAMPLES: usize = 2001;
    let at = |s: f64| point_segment_distance(&(p1 + (q1 - p1) * s), p2, q2);
    let mut best = (f64::INFINITY, 0);
    for k in 0..SAMPLES {
        let d = at(k as f64 / (SAMPLES - 1) as f64);
        if d < best.0 {
            best = (d, k);
        }
    }
    let h = 1.0 / (SAMPLES - 1) as f64;
    let (mut lo, mut hi) = (
        (best.1 as f64 * h - h).max(0.0),
        (best.1 as f64 * h + h).min(1.0),
    );
    let g = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..80 {
        let (m1, m2) = (hi - g * (hi - lo), lo + g * (hi - lo));
        if at(m1) < at(m2) {
            hi = m2;
        } else {
            lo = m1;
        }
    }
    best.0.min(at(0.5 * (lo + hi)))
}

/// A joint state whose smallest distance is `target` (between `safety` and `influence`), up to
/// bisection: on the segment from a state of `state()` with every pair beyond `influence` to one
/// with a pair inside `safety`, the last point found with the smallest distance ≥ `target`.
pub fn near_state(
    geometry: &LinkGeometry<7>,
    safety: f64,
    influence: f64,
    target: f64,
    state: &mut impl FnMut() -> Vec<SVector<f64, 7>>,
) -> Vec<SVector<f64, 7>> {
    let mut distances = Distances::new(geometry);
    let mut closest = |q: &[SVector<f64, 7>]| {
        distances.update(geometry, q, 0.0).expect("finite");
        distances.closest().expect("pairs").distance
    };
    let far = loop {
        let q = state();
        if closest(&q) >= influence {
            break q;
        }
    };
    let close = loop {
        let q = state();
        if closest(&q) < safety {
            break q;
        }
    };
    let at = |l: f64| -> Vec<SVector<f64, 7>> {
        far.iter()
            .zip(&close)
            .map(|(a, b)| a + (b - a) * l)
            .collect()
    };
    let (mut lo, mut hi) = (0.0, 1.0);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if closest(&at(mid)) >= target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    at(lo)
}

/// Each arm's resolver input at `q`: its Jacobian there and a linear request from `velocity`.
pub fn resolver_inputs(
    geometry: &LinkGeometry<7>,
    q: &[SVector<f64, 7>],
    mut velocity: impl FnMut() -> Vector3<f64>,
) -> Vec<ArmInput<7>> {
    geometry
        .arms()
        .iter()
        .zip(q)
        .map(|(arm, qa)| {
            let (_, jacobian) = arm.chain.fk_jacobian(qa);
            ArmInput::new(jacobian, *qa, velocity())
        })
        .collect()
}

/// dumbo's limits (±120° for joints 2, 4, 6, ±180° for the others, 20°/s) for the `actuated`
/// joints, control period `dt`.
pub fn dumbo_arm_params(task: TaskRows, actuated: u32, dt: f64) -> ArmParams<7> {
    let range = SVector::<f64, 7>::from([180.0, 120.0, 180.0, 120.0, 180.0, 120.0, 180.0])
        .map(f64::to_radians);
    ArmParams {
        task,
        actuated,
        q_min: -range,
        q_max: range,
        qd_max: SVector::repeat(20f64.to_radians()),
        position_margin: 2f64.to_radians(),
        dt,
        sigma_threshold: 0.02,
        lambda_max: 0.02,
        posture: None,
    }
}
