//! Link distances: the arms' links as capsules attached to their joint frames, the smallest
//! distance of every configured pair (link–link of two arms, link–link of one arm, link–obstacle)
//! per tick, the witness points and, for each pair within an influence distance, the distance
//! Jacobian (ḋ as a row over each involved arm's joint velocities).
//!
//! # Layout
//! - [`Capsule`] is one link part: a segment between two points given in a [`LinkFrame`] of its
//!   arm (the base frame, a joint frame, the tool frame), and a radius. [`WorldCapsule`] is a
//!   fixed obstacle (a sphere is a capsule of zero length).
//! - [`LinkGeometry`] holds each arm's [`DhChain`] and capsules, the obstacles, and the [`Pair`]s
//!   to check; which pairs are checked is configuration (adjacent links that always touch and
//!   pairs that can never meet are simply not listed), checked once by [`LinkGeometry::new`].
//! - [`Distances`] holds the buffers of one tick (allocated once, by [`Distances::new`]);
//!   [`Distances::update`] fills them from the arms' joint positions: one pass of
//!   [`DhChain::joint_frames`] per arm, the capsules' world segments, then
//!   [`segment_closest_points`] per pair and the Jacobian rows only for pairs within the
//!   influence distance. [`Distances::pairs`] has every pair, [`Distances::within`] the indices of
//!   those within it, [`Distances::closest`] and [`Distances::closest_of_arm`] the smallest.
//!
//! # Why closed form, not a geometry library
//! Capsule–capsule distance is segment–segment distance less the radii. Closed form: the squared
//! distance is a convex quadratic in the two segment parameters on the unit square, so its
//! minimum is the two lines' closest pair if that lies inside the square, and otherwise lies on
//! an edge of the square (an endpoint against the other segment: one clamped projection each).
//! That costs a few dot products (tens of ns per pair), needs no conversion of the nalgebra
//! vectors the kinematics produce, and is robust at parallel segments: when the lines are
//! (near-)parallel (sin²θ < 1e-12) the ill-conditioned line solution is only one candidate
//! among the four edges, whose minimum is exact for parallel segments (the distance is then
//! attained at an endpoint). The witness points are always an actual pair of points on the two
//! segments. Ericson's clamp-and-recompute variant (Real-Time Collision Detection, 5.1.9), which
//! `parry3d` uses, answers near-parallel segments by an arbitrary endpoint and can be off by
//! ~θ·L there (6e-9 m in this crate's tests); `parry3d` 0.25 also puts its shape-dispatch
//! layer in front and depends on nalgebra 0.34: a second nalgebra in the build and a conversion
//! of every frame and point per tick, for no gain on capsules.
//!
//! # Jacobian
//! With witness points p (on pair side a's axis) and p' (side b's) and the unit normal
//! n = (p − p')/‖p − p'‖, ḋ = n·(v(p) − v(p')) (the witness points' motion along the segments
//! does not change the distance to first order). A point attached to joint frame k moves with
//! joints 1..=k: column i of its linear Jacobian is zᵢ × (p − oᵢ). So side a's row is
//! `nᵀ [zᵢ × (p − oᵢ)]ᵢ` over its arm's joints and side b's the negated same for p'; an obstacle
//! side has none. Where the axes touch (‖p − p'‖ below 1e-12 m, links interpenetrating by their
//! whole radii) the normal is undefined: the pair is marked [`PairDistance::degenerate`] and its
//! rows are zero.
//!
//! Everything is SI (metres, radians); no allocation after [`Distances::new`].

use nalgebra::{SVector, Vector3};

use crate::kinematics::{DhChain, Frame};

/// Errors of the link geometry and of a tick's input.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum Error {
    /// A geometry value is invalid; `item` names it (e.g. `arms[1].links[2].radius`).
    #[error("invalid link geometry `{item}`: {reason}")]
    InvalidGeometry { item: String, reason: String },
    /// [`Distances::update`] got joint positions for a different number of arms.
    #[error("{got} joint vectors for {arms} arms")]
    ArmCount { arms: usize, got: usize },
    /// A joint position is NaN or infinite (nothing was computed).
    #[error("arm {arm}: joint {joint} is not finite")]
    NonFinite { arm: usize, joint: usize },
}

fn invalid(item: impl Into<String>, reason: impl Into<String>) -> Error {
    Error::InvalidGeometry {
        item: item.into(),
        reason: reason.into(),
    }
}

/// The frame a capsule's points are given in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LinkFrame {
    /// The arm's base frame (before joint 1's row): moves with no joint.
    Base,
    /// Joint k's frame (1-based, after joint k's row): moves with joints 1..=k.
    Joint(usize),
    /// The tool frame: moves with every joint.
    Tool,
}

impl LinkFrame {
    /// How many leading joints move this frame, for an arm of `n` joints.
    fn moving_joints(self, n: usize) -> usize {
        match self {
            LinkFrame::Base => 0,
            LinkFrame::Joint(k) => k.min(n),
            LinkFrame::Tool => n,
        }
    }
}

/// One link part: the points within `radius` of the segment `a`–`b` (metres, in `frame`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule {
    pub frame: LinkFrame,
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    /// m, ≥ 0.
    pub radius: f64,
}

/// A fixed capsule in the world frame (an obstacle; a sphere has `a == b`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldCapsule {
    pub a: Vector3<f64>,
    pub b: Vector3<f64>,
    /// m, ≥ 0.
    pub radius: f64,
}

/// One arm: its kinematic chain and its capsules.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmLinks<const N: usize> {
    pub chain: DhChain<N>,
    pub links: Vec<Capsule>,
}

/// A link of an arm: `links[link]` of `arms[arm]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct LinkRef {
    pub arm: usize,
    pub link: usize,
}

/// The other side of a pair.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Body {
    Link(LinkRef),
    /// `obstacles[i]`.
    Obstacle(usize),
}

/// A pair whose distance is checked: a link and a link (of any arm, itself excluded) or an
/// obstacle.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Pair {
    pub a: LinkRef,
    pub b: Body,
}

/// The validated geometry of a robot and its obstacles.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkGeometry<const N: usize> {
    arms: Vec<ArmLinks<N>>,
    obstacles: Vec<WorldCapsule>,
    pairs: Vec<Pair>,
}

fn finite_vector(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

fn check_radius(item: String, radius: f64) -> Result<(), Error> {
    if radius.is_finite() && radius >= 0.0 {
        Ok(())
    } else {
        Err(invalid(
            item,
            format!("radius must be finite and >= 0 m, got {radius}"),
        ))
    }
}

impl<const N: usize> LinkGeometry<N> {
    /// Checks points (finite), radii (finite, ≥ 0), joint frames (1..=N), and pairs (indices
    /// exist, no link with itself, no pair twice in either order).
    pub fn new(
        arms: Vec<ArmLinks<N>>,
        obstacles: Vec<WorldCapsule>,
        pairs: Vec<Pair>,
    ) -> Result<Self, Error> {
        for (i, arm) in arms.iter().enumerate() {
            for (k, c) in arm.links.iter().enumerate() {
                let item = format!("arms[{i}].links[{k}]");
                if let LinkFrame::Joint(j) = c.frame
                    && !(1..=N).contains(&j)
                {
                    return Err(invalid(
                        format!("{item}.frame"),
                        format!("joint {j} does not exist (the arm has joints 1..={N})"),
                    ));
                }
                if !(finite_vector(&c.a) && finite_vector(&c.b)) {
                    return Err(invalid(item, "points must be finite"));
                }
                check_radius(format!("{item}.radius"), c.radius)?;
            }
        }
        for (i, o) in obstacles.iter().enumerate() {
            if !(finite_vector(&o.a) && finite_vector(&o.b)) {
                return Err(invalid(format!("obstacles[{i}]"), "points must be finite"));
            }
            check_radius(format!("obstacles[{i}].radius"), o.radius)?;
        }
        let link_exists = |l: &LinkRef| arms.get(l.arm).is_some_and(|a| l.link < a.links.len());
        let mut seen: Vec<(Body, Body)> = Vec::with_capacity(pairs.len());
        for (k, p) in pairs.iter().enumerate() {
            let item = format!("pairs[{k}]");
            if !link_exists(&p.a) {
                return Err(invalid(item, format!("no link {:?}", p.a)));
            }
            match p.b {
                Body::Link(l) if !link_exists(&l) => {
                    return Err(invalid(item, format!("no link {l:?}")));
                }
                Body::Link(l) if l == p.a => {
                    return Err(invalid(item, "a link paired with itself"));
                }
                Body::Obstacle(o) if o >= obstacles.len() => {
                    return Err(invalid(item, format!("no obstacle {o}")));
                }
                _ => {}
            }
            let key = {
                let a = Body::Link(p.a);
                if a <= p.b { (a, p.b) } else { (p.b, a) }
            };
            if seen.contains(&key) {
                return Err(invalid(item, "pair listed twice"));
            }
            seen.push(key);
        }
        Ok(Self {
            arms,
            obstacles,
            pairs,
        })
    }

    pub fn arms(&self) -> &[ArmLinks<N>] {
        &self.arms
    }

    pub fn obstacles(&self) -> &[WorldCapsule] {
        &self.obstacles
    }

    pub fn pairs(&self) -> &[Pair] {
        &self.pairs
    }
}

/// Closest points of the segments `p1`–`q1` and `p2`–`q2`: parameters (s, t) in [0, 1]² with
/// the points `p1 + s (q1 − p1)` and `p2 + t (q2 − p2)`. The squared distance is a convex
/// quadratic on the unit square: its minimum is the lines' closest pair when that lies inside
/// the square (and the lines are not (near-)parallel), otherwise on one of the square's four
/// edges, each an endpoint against the other segment. A segment of zero length is a point.
#[inline]
pub fn segment_closest_points(
    p1: &Vector3<f64>,
    q1: &Vector3<f64>,
    p2: &Vector3<f64>,
    q2: &Vector3<f64>,
) -> (f64, f64) {
    // A length² at or below this (m²) is a point: 1e-12 m.
    const POINT: f64 = 1e-24;
    // Relative size of a e − b² (= a e sin²θ) below which the lines' closest pair is not
    // trusted (θ below 1e-6 rad) and the edges decide.
    const PARALLEL: f64 = 1e-12;
    let d1 = q1 - p1;
    let d2 = q2 - p2;
    let r = p1 - p2;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let f = d2.dot(&r);
    if a <= POINT && e <= POINT {
        return (0.0, 0.0);
    }
    if a <= POINT {
        return (0.0, (f / e).clamp(0.0, 1.0));
    }
    let c = d1.dot(&r);
    if e <= POINT {
        return ((-c / a).clamp(0.0, 1.0), 0.0);
    }
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    let squared = |s: f64, t: f64| (r + d1 * s - d2 * t).norm_squared();
    let mut best = (f64::INFINITY, 0.0, 0.0);
    if denom > 0.0 {
        let s = (b * f - c * e) / denom;
        let t = (a * f - b * c) / denom;
        if (0.0..=1.0).contains(&s) && (0.0..=1.0).contains(&t) {
            if denom > PARALLEL * a * e {
                return (s, t);
            }
            // Near-parallel: ill-conditioned, but still a candidate pair of points.
            best = (squared(s, t), s, t);
        }
    }
    for (s, t) in [
        (0.0, (f / e).clamp(0.0, 1.0)),
        (1.0, ((b + f) / e).clamp(0.0, 1.0)),
        ((-c / a).clamp(0.0, 1.0), 0.0),
        (((b - c) / a).clamp(0.0, 1.0), 1.0),
    ] {
        let d = squared(s, t);
        if d < best.0 {
            best = (d, s, t);
        }
    }
    (best.1, best.2)
}

/// One pair's result at the last [`Distances::update`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PairDistance<const N: usize> {
    /// m: surface distance ‖p − p'‖ − r_a − r_b (negative: the capsules overlap).
    pub distance: f64,
    /// World points on the two surfaces where the distance is attained (side a, side b).
    pub witness: [Vector3<f64>; 2],
    /// Unit vector from side b's axis point to side a's (zero if degenerate).
    pub normal: Vector3<f64>,
    /// The arms of side a and side b (`None` for an obstacle).
    pub arms: [Option<usize>; 2],
    /// ḋ = jacobian[0]·q̇(arms[0]) + jacobian[1]·q̇(arms[1]) (m/rad); valid only when
    /// [`PairDistance::within`] (zero otherwise: not computed).
    pub jacobian: [SVector<f64, N>; 2],
    /// The distance is below the influence distance of the last update.
    pub within: bool,
    /// The axes touch: the normal is undefined and the Jacobian rows are zero.
    pub degenerate: bool,
}

impl<const N: usize> Default for PairDistance<N> {
    fn default() -> Self {
        Self {
            distance: f64::INFINITY,
            witness: [Vector3::zeros(); 2],
            normal: Vector3::zeros(),
            arms: [None, None],
            jacobian: [SVector::zeros(); 2],
            within: false,
            degenerate: false,
        }
    }
}

/// One arm's frames of a tick.
#[derive(Debug, Clone, Copy)]
struct ArmFrames<const N: usize> {
    base: Frame,
    joints: [Frame; N],
    tool: Frame,
}

impl<const N: usize> ArmFrames<N> {
    fn get(&self, f: LinkFrame) -> &Frame {
        match f {
            LinkFrame::Base => &self.base,
            LinkFrame::Joint(k) => &self.joints[k - 1],
            LinkFrame::Tool => &self.tool,
        }
    }
}

/// A capsule's world segment of a tick and the number of joints that move it.
#[derive(Debug, Clone, Copy)]
struct Placed {
    a: Vector3<f64>,
    b: Vector3<f64>,
    radius: f64,
    moving: usize,
}

/// The smallest distance of a set of pairs: its value and the pair's index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Closest {
    pub distance: f64,
    pub pair: usize,
}

/// The per-tick buffers and results (see the module docs).
#[derive(Debug, Clone)]
pub struct Distances<const N: usize> {
    frames: Vec<ArmFrames<N>>,
    /// Placed capsules, arm-major; `offsets[arm]` is the arm's first.
    placed: Vec<Placed>,
    offsets: Vec<usize>,
    pairs: Vec<PairDistance<N>>,
    within: Vec<usize>,
}

impl<const N: usize> Distances<N> {
    /// Buffers for `geometry` (the only allocation).
    pub fn new(geometry: &LinkGeometry<N>) -> Self {
        let mut offsets = Vec::with_capacity(geometry.arms.len());
        let mut count = 0;
        for arm in &geometry.arms {
            offsets.push(count);
            count += arm.links.len();
        }
        let idle = Frame::default();
        Self {
            frames: vec![
                ArmFrames {
                    base: idle,
                    joints: [idle; N],
                    tool: idle,
                };
                geometry.arms.len()
            ],
            placed: vec![
                Placed {
                    a: Vector3::zeros(),
                    b: Vector3::zeros(),
                    radius: 0.0,
                    moving: 0,
                };
                count
            ],
            offsets,
            pairs: vec![PairDistance::default(); geometry.pairs.len()],
            within: Vec::with_capacity(geometry.pairs.len()),
        }
    }

    /// Computes every pair's distance at joint positions `q` (one vector per arm, rad) and the
    /// Jacobian rows of the pairs closer than `influence` (m). `self` must come from
    /// `Distances::new(geometry)`. On an error nothing is valid (every distance is NaN).
    pub fn update(
        &mut self,
        geometry: &LinkGeometry<N>,
        q: &[SVector<f64, N>],
        influence: f64,
    ) -> Result<(), Error> {
        self.within.clear();
        if q.len() != geometry.arms.len() {
            self.invalidate();
            return Err(Error::ArmCount {
                arms: geometry.arms.len(),
                got: q.len(),
            });
        }
        for (arm, qa) in q.iter().enumerate() {
            if let Some(joint) = qa.iter().position(|x| !x.is_finite()) {
                self.invalidate();
                return Err(Error::NonFinite {
                    arm,
                    joint: joint + 1,
                });
            }
        }
        for (i, (arm, qa)) in geometry.arms.iter().zip(q).enumerate() {
            let frames = &mut self.frames[i];
            frames.base = arm.chain.base_frame();
            arm.chain.joint_frames(qa, &mut frames.joints);
            frames.tool = arm.chain.tool_frame(&frames.joints[N - 1]);
            for (k, c) in arm.links.iter().enumerate() {
                let f = frames.get(c.frame);
                self.placed[self.offsets[i] + k] = Placed {
                    a: f.point(&c.a),
                    b: f.point(&c.b),
                    radius: c.radius,
                    moving: c.frame.moving_joints(N),
                };
            }
        }
        for (index, pair) in geometry.pairs.iter().enumerate() {
            let first = self.placed[self.offsets[pair.a.arm] + pair.a.link];
            let (second, second_arm) = match pair.b {
                Body::Link(l) => (self.placed[self.offsets[l.arm] + l.link], Some(l.arm)),
                Body::Obstacle(o) => {
                    let o = &geometry.obstacles[o];
                    (
                        Placed {
                            a: o.a,
                            b: o.b,
                            radius: o.radius,
                            moving: 0,
                        },
                        None,
                    )
                }
            };
            let (s, t) = segment_closest_points(&first.a, &first.b, &second.a, &second.b);
            let pa = first.a + (first.b - first.a) * s;
            let pb = second.a + (second.b - second.a) * t;
            let gap = pa - pb;
            let axis_distance = gap.norm();
            let out = &mut self.pairs[index];
            out.distance = axis_distance - first.radius - second.radius;
            out.arms = [Some(pair.a.arm), second_arm];
            out.degenerate = axis_distance <= 1e-12;
            out.normal = if out.degenerate {
                Vector3::zeros()
            } else {
                gap / axis_distance
            };
            out.witness = [
                pa - out.normal * first.radius,
                pb + out.normal * second.radius,
            ];
            out.within = out.distance < influence;
            if !out.within {
                out.jacobian = [SVector::zeros(); 2];
            } else {
                self.within.push(index);
                out.jacobian[0] =
                    point_row(&self.frames[pair.a.arm], first.moving, &pa, &out.normal);
                out.jacobian[1] = match second_arm {
                    Some(arm) => -point_row(&self.frames[arm], second.moving, &pb, &out.normal),
                    None => SVector::zeros(),
                };
            }
        }
        Ok(())
    }

    fn invalidate(&mut self) {
        for p in &mut self.pairs {
            *p = PairDistance {
                distance: f64::NAN,
                ..PairDistance::default()
            };
        }
    }

    /// Every pair, in the geometry's order.
    pub fn pairs(&self) -> &[PairDistance<N>] {
        &self.pairs
    }

    /// Indices of the pairs within the influence distance of the last update, ascending.
    pub fn within(&self) -> &[usize] {
        &self.within
    }

    /// The smallest distance of all pairs (`None` without pairs).
    pub fn closest(&self) -> Option<Closest> {
        self.closest_where(|_| true)
    }

    /// The smallest distance of the pairs involving arm `arm` (`None` if it has none).
    pub fn closest_of_arm(&self, arm: usize) -> Option<Closest> {
        self.closest_where(|p| p.arms[0] == Some(arm) || p.arms[1] == Some(arm))
    }

    fn closest_where(&self, keep: impl Fn(&PairDistance<N>) -> bool) -> Option<Closest> {
        let mut best: Option<Closest> = None;
        for (pair, p) in self.pairs.iter().enumerate() {
            // `<` keeps the first of equal distances; a NaN is never the smallest.
            if keep(p) && best.is_none_or(|b| p.distance < b.distance) && !p.distance.is_nan() {
                best = Some(Closest {
                    distance: p.distance,
                    pair,
                });
            }
        }
        best
    }
}

/// `nᵀ [zᵢ × (p − oᵢ)]` for the first `moving` joints (zero beyond): the rate of the point's
/// displacement along `n` per unit joint rate.
#[inline]
fn point_row<const N: usize>(
    frames: &ArmFrames<N>,
    moving: usize,
    p: &Vector3<f64>,
    n: &Vector3<f64>,
) -> SVector<f64, N> {
    let mut row = SVector::zeros();
    for (i, f) in frames.joints.iter().enumerate().take(moving) {
        // n · (z × r) = z · (r × n)
        row[i] = f.z.dot(&(p - f.p).cross(n));
    }
    row
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64, z: f64) -> Vector3<f64> {
        Vector3::new(x, y, z)
    }

    #[test]
    fn parallel_and_degenerate_segments() {
        // Parallel, overlapping: distance 1 for every witness pair.
        let (s, t) = segment_closest_points(
            &v(0.0, 0.0, 0.0),
            &v(2.0, 0.0, 0.0),
            &v(1.0, 1.0, 0.0),
            &v(3.0, 1.0, 0.0),
        );
        let p = v(2.0 * s, 0.0, 0.0);
        let q = v(1.0 + 2.0 * t, 1.0, 0.0);
        assert!(((p - q).norm() - 1.0).abs() < 1e-15, "{s} {t}");
        // Parallel, disjoint along the axis: the facing endpoints.
        let (s, t) = segment_closest_points(
            &v(0.0, 0.0, 0.0),
            &v(1.0, 0.0, 0.0),
            &v(3.0, 1.0, 0.0),
            &v(2.0, 1.0, 0.0),
        );
        assert_eq!((s, t), (1.0, 1.0));
        // Point against point, point against segment.
        assert_eq!(
            segment_closest_points(
                &v(1.0, 0.0, 0.0),
                &v(1.0, 0.0, 0.0),
                &v(0.0, 0.0, 0.0),
                &v(0.0, 0.0, 0.0)
            ),
            (0.0, 0.0)
        );
        let (s, t) = segment_closest_points(
            &v(0.5, 1.0, 0.0),
            &v(0.5, 1.0, 0.0),
            &v(0.0, 0.0, 0.0),
            &v(2.0, 0.0, 0.0),
        );
        assert_eq!((s, t), (0.0, 0.25));
    }

    #[test]
    fn geometry_is_validated() {
        let chain = DhChain::<1>::new(
            nalgebra::Isometry3::identity(),
            [crate::kinematics::DhJoint::new(0.0, 0.0, 0.0, 0.0)],
            nalgebra::Isometry3::identity(),
        );
        let capsule = |frame, radius| Capsule {
            frame,
            a: Vector3::zeros(),
            b: Vector3::x(),
            radius,
        };
        let arm = |links| ArmLinks {
            chain: chain.clone(),
            links,
        };
        let l = |arm, link| LinkRef { arm, link };
        let ok = LinkGeometry::new(
            vec![
                arm(vec![capsule(LinkFrame::Joint(1), 0.1)]),
                arm(vec![capsule(LinkFrame::Tool, 0.1)]),
            ],
            vec![],
            vec![Pair {
                a: l(0, 0),
                b: Body::Link(l(1, 0)),
            }],
        );
        assert!(ok.is_ok());
        let err =
            |arms, obstacles, pairs| LinkGeometry::<1>::new(arms, obstacles, pairs).unwrap_err();
        assert!(matches!(
            err(vec![arm(vec![capsule(LinkFrame::Joint(2), 0.1)])], vec![], vec![]),
            Error::InvalidGeometry { item, .. } if item == "arms[0].links[0].frame"
        ));
        assert!(matches!(
            err(vec![arm(vec![capsule(LinkFrame::Base, -0.1)])], vec![], vec![]),
            Error::InvalidGeometry { item, .. } if item == "arms[0].links[0].radius"
        ));
        let two = || {
            vec![
                arm(vec![capsule(LinkFrame::Base, 0.1)]),
                arm(vec![capsule(LinkFrame::Tool, 0.1)]),
            ]
        };
        let pair = |a, b| Pair { a, b };
        assert!(matches!(
            err(two(), vec![], vec![pair(l(0, 0), Body::Link(l(1, 0))), pair(l(1, 0), Body::Link(l(0, 0)))]),
            Error::InvalidGeometry { item, reason } if item == "pairs[1]" && reason.contains("twice")
        ));
        assert!(matches!(
            err(two(), vec![], vec![pair(l(0, 0), Body::Link(l(0, 0)))]),
            Error::InvalidGeometry { reason, .. } if reason.contains("itself")
        ));
        assert!(matches!(
            err(two(), vec![], vec![pair(l(0, 1), Body::Obstacle(0))]),
            Error::InvalidGeometry { item, .. } if item == "pairs[0]"
        ));
        assert!(matches!(
            err(two(), vec![], vec![pair(l(0, 0), Body::Obstacle(0))]),
            Error::InvalidGeometry { reason, .. } if reason.contains("obstacle")
        ));
        let bad_obstacle = WorldCapsule {
            a: Vector3::repeat(f64::NAN),
            b: Vector3::zeros(),
            radius: 0.1,
        };
        assert!(matches!(
            err(two(), vec![bad_obstacle], vec![]),
            Error::InvalidGeometry { item, .. } if item == "obstacles[0]"
        ));
    }
}
