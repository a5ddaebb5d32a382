//! Link distances against brute force and their Jacobians against finite differences, over
//! random segments and random joint states of both robots (dumbo, thesis-sim), link–link and
//! link–obstacle pairs (random capsules, spheres and planar obstacles' vertical capsules). The worst errors
//! are printed (`cargo nextest run -p dualarm-math --no-capture distance`).

mod links_common;

use dualarm_math::distance::{
    Body, Distances, Error, LinkFrame, LinkGeometry, WorldCapsule, segment_closest_points,
};
use dualarm_math::kinematics::Frame;
use links_common::*;
use nalgebra::{SVector, Vector3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};

fn random_point(rng: &mut impl Rng, scale: f64) -> Vector3<f64> {
    Vector3::from_fn(|_, _| rng.random_range(-scale..scale))
}

fn unit(rng: &mut impl Rng) -> Vector3<f64> {
    loop {
        let v = random_point(rng, 1.0);
        if v.norm() > 0.1 {
            return v.normalize();
        }
    }
}

fn closed_form_distance(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> f64 {
    let (s, t) = segment_closest_points(p1, q1, p2, q2);
    assert!(
        (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t),
        "{s} {t}"
    );
    ((p1 + (q1 - p1) * s) - (p2 + (q2 - p2) * t)).norm()
}

#[test]
fn segment_distance_matches_brute_force() {
    let mut rng = StdRng::seed_from_u64(1);
    let kinds = [
        "generic",
        "near-parallel",
        "parallel",
        "collinear",
        "point",
        "short",
    ];
    let mut worst = [0.0f64; 6];
    for case in 0..30_000 {
        let kind = case % kinds.len();
        let p1 = random_point(&mut rng, 0.5);
        let len1 = rng.random_range(0.01..0.6);
        let dir1 = unit(&mut rng);
        let q1 = p1 + dir1 * len1;
        let (p2, q2) = match kind {
            0 => (random_point(&mut rng, 0.5), random_point(&mut rng, 0.5)),
            1..=3 => {
                let dir = if kind == 1 {
                    // 1e-10 to 1e-2 rad off parallel.
                    let angle = 10f64.powf(rng.random_range(-10.0..-2.0));
                    (dir1 + unit(&mut rng).cross(&dir1).normalize() * angle).normalize()
                } else {
                    dir1
                };
                let offset = if kind == 3 {
                    Vector3::zeros()
                } else {
                    dir1.cross(&unit(&mut rng)).normalize() * rng.random_range(0.0..0.3)
                };
                let start = p1 + offset + dir1 * rng.random_range(-0.8..0.8);
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                (start, start + dir * sign * rng.random_range(0.01..0.6))
            }
            4 => {
                let p = random_point(&mut rng, 0.5);
                (p, p)
            }
            _ => {
                let p = random_point(&mut rng, 0.5);
                (p, p + unit(&mut rng) * 1e-9)
            }
        };
        let got = closed_form_distance(&p1, &q1, &p2, &q2);
        let want = brute_force_segment_distance(&p1, &q1, &p2, &q2);
        let err = (got - want).abs();
        worst[kind] = worst[kind].max(err);
        assert!(
            err < 1e-9,
            "case {case} ({}): closed form {got}, brute force {want}",
            kinds[kind]
        );
        // Symmetric in the order of the segments and of their endpoints.
        let swapped = closed_form_distance(&q2, &p2, &p1, &q1);
        assert!(
            (swapped - got).abs() < 1e-9,
            "case {case}: {swapped} vs {got}"
        );
    }
    for (kind, w) in kinds.iter().zip(worst) {
        println!("segment distance, {kind}: worst |closed form - brute force| = {w:.2e} m");
    }
}

/// A capsule in the world: endpoints and radius.
type WorldSegment = (Vector3<f64>, Vector3<f64>, f64);

/// World endpoints and radius of every capsule of `geometry` at `q`, computed from the joint
/// frames directly.
fn world_capsules(geometry: &LinkGeometry<7>, q: &[SVector<f64, 7>]) -> Vec<Vec<WorldSegment>> {
    geometry
        .arms()
        .iter()
        .zip(q)
        .map(|(arm, qa)| {
            let mut frames = [Frame::default(); 7];
            arm.chain.joint_frames(qa, &mut frames);
            arm.links
                .iter()
                .map(|c| {
                    let f = match c.frame {
                        LinkFrame::Base => arm.chain.base_frame(),
                        LinkFrame::Joint(k) => frames[k - 1],
                        LinkFrame::Tool => arm.chain.tool_frame(&frames[6]),
                    };
                    (f.point(&c.a), f.point(&c.b), c.radius)
                })
                .collect()
        })
        .collect()
}

/// A random capsule, a sphere, and a planar scenario's obstacle: a vertical capsule over a disc
/// spanning every height dumbo's links reach (`Scenario::obstacle_capsules`).
fn obstacles(rng: &mut impl Rng) -> Vec<WorldCapsule> {
    let column = random_point(rng, 0.6);
    vec![
        WorldCapsule {
            a: random_point(rng, 0.6),
            b: random_point(rng, 0.6),
            radius: 0.05,
        },
        {
            let p = random_point(rng, 0.6);
            WorldCapsule {
                a: p,
                b: p,
                radius: 0.1,
            }
        },
        WorldCapsule {
            a: Vector3::new(column.x, column.y, -1.4645),
            b: Vector3::new(column.x, column.y, 1.4645),
            radius: 0.05,
        },
    ]
}

/// 0 for a link–link pair, 1 for a link–obstacle pair (the index of the printed worst errors).
fn kind(body: Body) -> usize {
    usize::from(matches!(body, Body::Obstacle(_)))
}

const KINDS: [&str; 2] = ["link-link", "link-obstacle"];

type Robot = (&'static str, fn(&[WorldCapsule]) -> LinkGeometry<7>);
const ROBOTS: [Robot; 2] = [
    ("dumbo", dumbo_geometry),
    ("thesis-sim", thesis_sim_geometry),
];

#[test]
fn pair_distances_and_witnesses_match_brute_force_on_both_robots() {
    let mut rng = StdRng::seed_from_u64(2);
    for (name, make) in ROBOTS {
        let (mut worst_distance, mut worst_witness) = ([0.0f64; 2], [0.0f64; 2]);
        let mut negative = [0; 2];
        for _ in 0..300 {
            let geometry = make(&obstacles(&mut rng));
            let mut distances = Distances::new(&geometry);
            let q = [random_q(&mut rng), random_q(&mut rng)];
            distances.update(&geometry, &q, 0.1).expect("finite q");
            let world = world_capsules(&geometry, &q);
            for (pair, got) in geometry.pairs().iter().zip(distances.pairs()) {
                let (a1, b1, r1) = world[pair.a.arm][pair.a.link];
                let (a2, b2, r2) = match pair.b {
                    Body::Link(l) => world[l.arm][l.link],
                    Body::Obstacle(o) => {
                        let o = geometry.obstacles()[o];
                        (o.a, o.b, o.radius)
                    }
                };
                let want = brute_force_segment_distance(&a1, &b1, &a2, &b2) - r1 - r2;
                let k = kind(pair.b);
                worst_distance[k] = worst_distance[k].max((got.distance - want).abs());
                assert!(
                    (got.distance - want).abs() < 1e-9,
                    "{name} {pair:?}: {} vs {want}",
                    got.distance
                );
                negative[k] += usize::from(want < 0.0);
                // Each witness lies on its capsule's surface; they are `distance` apart along
                // the normal.
                let on_a = (point_segment_distance(&got.witness[0], &a1, &b1) - r1).abs();
                let on_b = (point_segment_distance(&got.witness[1], &a2, &b2) - r2).abs();
                let apart = (got.witness[0] - got.witness[1] - got.normal * got.distance).norm();
                let w = on_a.max(on_b).max(apart);
                worst_witness[k] = worst_witness[k].max(w);
                assert!(w < 1e-9, "{name} {pair:?}: witness off by {w}");
                assert!((got.normal.norm() - 1.0).abs() < 1e-12 || got.degenerate);
            }
        }
        for k in 0..2 {
            println!(
                "{name}, {}: worst |distance - brute force| = {:.2e} m, worst witness error = \
                 {:.2e} m ({} overlapping pairs seen)",
                KINDS[k], worst_distance[k], worst_witness[k], negative[k]
            );
            assert!(
                negative[k] > 0,
                "{name}, {}: random states should include contacts",
                KINDS[k]
            );
        }
    }
}

#[test]
fn jacobians_match_finite_differences_on_both_robots() {
    let mut rng = StdRng::seed_from_u64(3);
    const H: f64 = 1e-6;
    for (name, make) in ROBOTS {
        let mut worst = [0.0f64; 2];
        let mut checked = [0; 2];
        for _ in 0..300 {
            let geometry = make(&obstacles(&mut rng));
            let mut distances = Distances::new(&geometry);
            let mut probe = Distances::new(&geometry);
            let q = [random_q(&mut rng), random_q(&mut rng)];
            distances
                .update(&geometry, &q, f64::INFINITY)
                .expect("finite q");
            assert_eq!(distances.within().len(), geometry.pairs().len());
            for (index, got) in distances.pairs().iter().enumerate() {
                let k = kind(geometry.pairs()[index].b);
                for side in 0..2 {
                    let Some(arm) = got.arms[side] else {
                        assert_eq!(got.jacobian[side], SVector::<f64, 7>::zeros());
                        continue;
                    };
                    // A pair of one arm: both rows are that arm's; ḋ is their sum.
                    let same_arm = got.arms[0] == got.arms[1];
                    if same_arm && side == 1 {
                        continue;
                    }
                    let row = if same_arm {
                        got.jacobian[0] + got.jacobian[1]
                    } else {
                        got.jacobian[side]
                    };
                    for j in 0..7 {
                        let mut at = |delta: f64| {
                            let mut qq = q;
                            qq[arm][j] += delta;
                            probe.update(&geometry, &qq, 0.0).expect("finite q");
                            probe.pairs()[index].distance
                        };
                        let fd = (at(H) - at(-H)) / (2.0 * H);
                        // Skip where the distance is not smooth: axes (nearly) touching, or the
                        // witness jumping between minima (the two one-sided slopes disagree).
                        let d0 = got.distance;
                        let (plus, minus) = ((at(H) - d0) / H, (d0 - at(-H)) / H);
                        if got.degenerate || (plus - minus).abs() > 1e-4 {
                            continue;
                        }
                        let err = (row[j] - fd).abs();
                        worst[k] = worst[k].max(err);
                        checked[k] += 1;
                        assert!(
                            err < 1e-6,
                            "{name} pair {index} arm {arm} joint {}: {} vs {fd}",
                            j + 1,
                            row[j]
                        );
                    }
                }
            }
        }
        for k in 0..2 {
            println!(
                "{name}, {}: worst |Jacobian - central difference| = {:.2e} m/rad over {} entries",
                KINDS[k], worst[k], checked[k]
            );
            assert!(
                checked[k] > 1000,
                "{name}, {}: only {} entries checked",
                KINDS[k],
                checked[k]
            );
        }
    }
}

#[test]
fn only_pairs_within_the_influence_distance_get_rows() {
    let mut rng = StdRng::seed_from_u64(4);
    let geometry = dumbo_geometry(&[]);
    let mut distances = Distances::new(&geometry);
    let mut seen_within = 0;
    for _ in 0..500 {
        let q = [random_q(&mut rng), random_q(&mut rng)];
        let influence = 0.1;
        distances
            .update(&geometry, &q, influence)
            .expect("finite q");
        let want: Vec<usize> = (0..geometry.pairs().len())
            .filter(|&i| distances.pairs()[i].distance < influence)
            .collect();
        assert_eq!(distances.within(), want.as_slice());
        seen_within += want.len();
        for (i, p) in distances.pairs().iter().enumerate() {
            assert_eq!(p.within, want.contains(&i));
            if !p.within {
                assert_eq!(p.jacobian, [SVector::<f64, 7>::zeros(); 2]);
            }
        }
        // The smallest distance overall and per arm.
        let min = distances
            .pairs()
            .iter()
            .map(|p| p.distance)
            .fold(f64::INFINITY, f64::min);
        let closest = distances.closest().expect("pairs exist");
        assert_eq!(closest.distance, min);
        assert_eq!(distances.pairs()[closest.pair].distance, min);
        for arm in 0..2 {
            let of_arm = distances.closest_of_arm(arm).expect("arm has pairs");
            let min_arm = geometry
                .pairs()
                .iter()
                .zip(distances.pairs())
                .filter(|(pair, _)| {
                    pair.a.arm == arm || matches!(pair.b, Body::Link(l) if l.arm == arm)
                })
                .map(|(_, p)| p.distance)
                .fold(f64::INFINITY, f64::min);
            assert_eq!(of_arm.distance, min_arm);
        }
    }
    assert!(seen_within > 100, "{seen_within}");
}

#[test]
fn bad_joint_positions_are_errors_and_leave_nothing_valid() {
    let geometry = dumbo_geometry(&[]);
    let mut distances = Distances::new(&geometry);
    let mut q = [SVector::<f64, 7>::zeros(); 2];
    q[1][4] = f64::NAN;
    assert_eq!(
        distances.update(&geometry, &q, 0.1),
        Err(Error::NonFinite { arm: 1, joint: 5 })
    );
    assert!(distances.pairs().iter().all(|p| p.distance.is_nan()));
    assert!(distances.within().is_empty());
    assert!(distances.closest().is_none());
    assert_eq!(
        distances.update(&geometry, &q[..1], 0.1),
        Err(Error::ArmCount { arms: 2, got: 1 })
    );
}
