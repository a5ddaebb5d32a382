//! Robot descriptions (`config/robots/*.ron`): each arm as a modified-DH chain with joint
//! limits, its links as capsules, and an optional tool box.
//!
//! Layout: [`RobotDescription`] (and [`ArmDescription`], [`FixedFrame`], [`ConstRow`],
//! [`JointRow`], [`LimitsDescription`], [`LinkDescription`], [`BoxDescription`]) mirror the file
//! as written, with explicit-unit angles; [`RobotDescription::check`] records semantic errors in
//! a [`Validator`]; [`Robot::from_description`] validates and converts to SI: a [`Robot`] of
//! [`Arm`]s, each with a [`DynChain`] for kinematics, [`JointLimits`] in radians, its [`Link`]s
//! and its [`ToolBox`], and the robot's link pairs (every pair of links, within an arm and
//! across arms, except the file's `link_exclusions`). [`Robot::link_geometry`] adds obstacles
//! and gives the `dualarm_math::distance::LinkGeometry` of one joint count. [`load_robot`] does
//! all of it for a path. The format is docs/formats.md#robot-description; the examples are
//! `config/robots/thesis-sim.ron` and `config/robots/dumbo.ron`.

use std::path::Path;

use dualarm_math::clearance::ToolBox;
use dualarm_math::distance::{
    self, ArmLinks, Body, Capsule, LinkFrame, LinkGeometry, LinkRef, Pair, WorldCapsule,
};
use dualarm_math::kinematics::{DhJoint, DhRow, DynChain, MAX_JOINTS, rows_transform};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::load::{ConfigError, LoadedFile, Validator, load};
use crate::units::{Angle, Angles};

/// A link–obstacle pair left out of the distances: a link and `Some(i)` for obstacle i only,
/// `None` for every obstacle.
pub type ObstacleExclusion = (LinkRef, Option<usize>);

/// A robot description as written in its file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotDescription {
    pub name: String,
    /// In order: agent i of the planner is `arms[i]`.
    pub arms: Vec<ArmDescription>,
    /// Link pairs whose distance is not checked, each as `("arm.link", "arm.link")`: adjacent
    /// links that always touch at their joint, pairs that can never meet. Every other pair of
    /// links (of one arm or of two) is checked.
    #[serde(default)]
    pub link_exclusions: Vec<(String, String)>,
}

/// One arm: base frame, joint rows, tool frame, limits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmDescription {
    /// An identifier; upper-cased it prefixes the arm's channels (`LEFT_ARM_STATUS`).
    pub name: String,
    /// World frame → frame before joint 1's row.
    pub base: FixedFrame,
    /// One row per revolute joint, joint 1 first.
    pub joints: Vec<JointRow>,
    /// Last joint frame → tool point.
    pub tool: FixedFrame,
    pub limits: LimitsDescription,
    /// The arm's links as capsules (optional: an arm without links has no distances).
    #[serde(default)]
    pub links: Vec<LinkDescription>,
    /// A world-frame box the tool point is meant to stay in (optional).
    #[serde(default)]
    pub tool_box: Option<BoxDescription>,
}

/// One link part as written: the points within `radius` of the segment `from`–`to`, both given
/// in `frame` (metres).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkDescription {
    /// An identifier, unique within the arm; `arm.link` names it in `link_exclusions`.
    pub name: String,
    pub frame: FrameRef,
    pub from: (f64, f64, f64),
    pub to: (f64, f64, f64),
    /// m, > 0.
    pub radius: f64,
}

/// Which frame of its arm a link's points are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FrameRef {
    /// Before joint 1's row (fixed to the robot).
    Base,
    /// After joint k's row (1-based): moves with joints 1..=k.
    Joint(usize),
    /// The tool frame.
    Tool,
}

/// An axis-aligned world-frame box (metres), `min < max` on every axis.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoxDescription {
    pub min: (f64, f64, f64),
    pub max: (f64, f64, f64),
}

/// A constant transform: modified-DH rows chained in order, or a translation and
/// roll-pitch-yaw angles.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum FixedFrame {
    Rows(Vec<ConstRow>),
    /// `R = Rz(yaw) · Ry(pitch) · Rx(roll)`; translation in metres.
    Transform {
        translation: (f64, f64, f64),
        rpy: (Angle, Angle, Angle),
    },
}

/// A constant modified-DH row `Rx(alpha) · Tx(a) · Rz(theta) · Tz(d)` (lengths in m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConstRow {
    pub alpha: Angle,
    pub a: f64,
    pub theta: Angle,
    pub d: f64,
}

/// A revolute joint row `Rx(alpha) · Tx(a) · Rz(q + offset) · Tz(d)` (lengths in m).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct JointRow {
    pub alpha: Angle,
    pub a: f64,
    pub offset: Angle,
    pub d: f64,
}

/// Per-joint limits, one entry per joint in joint order.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LimitsDescription {
    pub position_min: Angles,
    pub position_max: Angles,
    /// Joint speed limits: the unit is per second (`Deg([20, ..])` is 20 °/s).
    pub velocity_max: Angles,
}

impl ConstRow {
    pub fn to_row(&self) -> DhRow {
        DhRow::new(self.alpha.radians(), self.a, self.theta.radians(), self.d)
    }
}

impl JointRow {
    pub fn to_joint(&self) -> DhJoint {
        DhJoint::new(self.alpha.radians(), self.a, self.offset.radians(), self.d)
    }
}

impl FixedFrame {
    pub fn to_isometry(&self) -> Isometry3<f64> {
        match self {
            FixedFrame::Rows(rows) => {
                let rows: Vec<DhRow> = rows.iter().map(ConstRow::to_row).collect();
                rows_transform(&rows)
            }
            FixedFrame::Transform { translation, rpy } => Isometry3::from_parts(
                Translation3::new(translation.0, translation.1, translation.2),
                UnitQuaternion::from_euler_angles(
                    rpy.0.radians(),
                    rpy.1.radians(),
                    rpy.2.radians(),
                ),
            ),
        }
    }

    fn check(&self, v: &mut Validator<'_>, key: &str) {
        match self {
            FixedFrame::Rows(rows) => {
                for (k, row) in rows.iter().enumerate() {
                    let key = format!("{key}[{k}]");
                    v.finite(&format!("{key}.alpha"), row.alpha.written());
                    v.finite(&format!("{key}.a"), row.a);
                    v.finite(&format!("{key}.theta"), row.theta.written());
                    v.finite(&format!("{key}.d"), row.d);
                }
            }
            FixedFrame::Transform { translation, rpy } => {
                let (x, y, z) = *translation;
                if !(x.is_finite() && y.is_finite() && z.is_finite()) {
                    v.error(
                        format!("{key}.translation"),
                        format!("must be finite numbers, got ({x}, {y}, {z})"),
                    );
                }
                let (r, p, yaw) = (rpy.0.written(), rpy.1.written(), rpy.2.written());
                if !(r.is_finite() && p.is_finite() && yaw.is_finite()) {
                    v.error(
                        format!("{key}.rpy"),
                        format!("must be finite angles, got ({r}, {p}, {yaw})"),
                    );
                }
            }
        }
    }
}

/// `[A-Za-z][A-Za-z0-9_]*`: usable in an LCM channel name and as a Rust/C identifier.
pub(crate) fn is_identifier(name: &str) -> bool {
    let mut chars = name.chars();
    chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

impl RobotDescription {
    /// Records every semantic error of the description in `v` (keys like
    /// `arms[1].limits.position_min[3]`).
    pub fn check(&self, v: &mut Validator<'_>) {
        v.check(!self.name.trim().is_empty(), "name", || {
            "must not be empty".to_string()
        });
        v.check(!self.arms.is_empty(), "arms", || {
            "a robot needs at least one arm".to_string()
        });
        for (i, arm) in self.arms.iter().enumerate() {
            let key = format!("arms[{i}]");
            if !is_identifier(&arm.name) {
                v.error(
                    format!("{key}.name"),
                    format!(
                        "`{}` is not an identifier ([A-Za-z][A-Za-z0-9_]*); it names the \
                         arm's channels",
                        arm.name
                    ),
                );
            }
            // Channel names are upper-cased: `left_arm` and `LEFT_ARM` would share them.
            if let Some(j) = self.arms[..i]
                .iter()
                .position(|other| other.name.eq_ignore_ascii_case(&arm.name))
            {
                v.error(
                    format!("{key}.name"),
                    format!(
                        "`{}` repeats arms[{j}] (`{}`); arm names must be unique, ignoring case",
                        arm.name, self.arms[j].name
                    ),
                );
            }
            arm.check(v, &key);
        }
        let mut seen: Vec<(LinkRef, LinkRef)> = Vec::new();
        for (k, (a, b)) in self.link_exclusions.iter().enumerate() {
            let key = format!("link_exclusions[{k}]");
            let (Some(ra), Some(rb)) = (self.find_link(a), self.find_link(b)) else {
                let missing = if self.find_link(a).is_none() { a } else { b };
                v.error(
                    key,
                    format!(
                        "`{missing}` is not a link (write `arm.link` with an arm's name and \
                         one of its links' names)"
                    ),
                );
                continue;
            };
            if ra == rb {
                v.error(key, format!("`{a}` excluded against itself"));
                continue;
            }
            let pair = if ra < rb { (ra, rb) } else { (rb, ra) };
            if let Some(j) = seen.iter().position(|p| *p == pair) {
                v.error(key, format!("repeats link_exclusions[{j}]"));
            }
            seen.push(pair);
        }
    }

    /// `arm.link` → its indices.
    fn find_link(&self, name: &str) -> Option<LinkRef> {
        link_by_name(
            name,
            &self.arms,
            |a| &a.name,
            |a, link| a.links.iter().position(|l| l.name == link),
        )
    }
}

/// `arm.link` → its indices among `arms` (each arm's name by `arm_name`, a link's index by
/// `link_index`): the one lookup of the description and of the validated robot.
fn link_by_name<A>(
    name: &str,
    arms: &[A],
    arm_name: impl Fn(&A) -> &str,
    link_index: impl Fn(&A, &str) -> Option<usize>,
) -> Option<LinkRef> {
    let (arm_part, link_part) = name.split_once('.')?;
    let arm = arms.iter().position(|a| arm_name(a) == arm_part)?;
    let link = link_index(&arms[arm], link_part)?;
    Some(LinkRef { arm, link })
}

impl ArmDescription {
    /// m: a bound on the distance of any point of the arm's links from its base frame's origin
    /// (see [`Arm::z_span`]).
    fn reach(&self) -> f64 {
        let chain: f64 = self.joints.iter().map(|j| j.a.abs() + j.d.abs()).sum();
        let tool = self.tool.to_isometry().translation.vector.norm();
        let norm = |p: (f64, f64, f64)| vector(p).norm();
        let link = self
            .links
            .iter()
            .map(|l| norm(l.from).max(norm(l.to)) + l.radius)
            .fold(0.0, f64::max);
        chain + tool + link
    }

    fn check(&self, v: &mut Validator<'_>, key: &str) {
        self.base.check(v, &format!("{key}.base"));
        self.tool.check(v, &format!("{key}.tool"));
        let n = self.joints.len();
        v.check(
            (1..=MAX_JOINTS).contains(&n),
            format!("{key}.joints"),
            || format!("an arm needs 1 to {MAX_JOINTS} joints, got {n}"),
        );
        for (j, row) in self.joints.iter().enumerate() {
            let key = format!("{key}.joints[{j}]");
            v.finite(&format!("{key}.alpha"), row.alpha.written());
            v.finite(&format!("{key}.a"), row.a);
            v.finite(&format!("{key}.offset"), row.offset.written());
            v.finite(&format!("{key}.d"), row.d);
        }
        let limits = &self.limits;
        let lists = [
            ("position_min", &limits.position_min),
            ("position_max", &limits.position_max),
            ("velocity_max", &limits.velocity_max),
        ];
        let mut counts_ok = true;
        for (field, list) in lists {
            let key = format!("{key}.limits.{field}");
            if list.len() != n {
                counts_ok = false;
                v.error(
                    key.clone(),
                    format!("has {} entries but the arm has {n} joints", list.len()),
                );
            }
            for (j, &value) in list.written().iter().enumerate() {
                v.finite(&format!("{key}[{j}]"), value);
            }
        }
        for (j, &speed) in limits.velocity_max.written().iter().enumerate() {
            if speed.is_finite() {
                v.positive(&format!("{key}.limits.velocity_max[{j}]"), speed);
            }
        }
        for (k, link) in self.links.iter().enumerate() {
            let key = format!("{key}.links[{k}]");
            if !is_identifier(&link.name) {
                v.error(
                    format!("{key}.name"),
                    format!(
                        "`{}` is not an identifier ([A-Za-z][A-Za-z0-9_]*)",
                        link.name
                    ),
                );
            }
            if let Some(j) = self.links[..k].iter().position(|l| l.name == link.name) {
                v.error(
                    format!("{key}.name"),
                    format!(
                        "`{}` repeats links[{j}]; link names must be unique",
                        link.name
                    ),
                );
            }
            if let FrameRef::Joint(j) = link.frame
                && !(1..=n).contains(&j)
            {
                v.error(
                    format!("{key}.frame"),
                    format!("Joint({j}) does not exist: the arm has joints 1..={n}"),
                );
            }
            for (field, p) in [("from", link.from), ("to", link.to)] {
                if !(p.0.is_finite() && p.1.is_finite() && p.2.is_finite()) {
                    v.error(
                        format!("{key}.{field}"),
                        format!("must be finite numbers, got ({}, {}, {})", p.0, p.1, p.2),
                    );
                }
            }
            v.positive(&format!("{key}.radius"), link.radius);
        }
        if let Some(b) = &self.tool_box {
            let key = format!("{key}.tool_box");
            let (lo, hi) = ([b.min.0, b.min.1, b.min.2], [b.max.0, b.max.1, b.max.2]);
            if !lo.iter().chain(&hi).all(|x| x.is_finite()) {
                v.error(&key, "min and max must be finite numbers".to_string());
            } else if let Some(axis) = (0..3).find(|&i| lo[i] >= hi[i]) {
                v.error(
                    format!("{key}.min"),
                    format!(
                        "{} = {} must be below max's {}",
                        ["x", "y", "z"][axis],
                        lo[axis],
                        hi[axis]
                    ),
                );
            }
        }
        if counts_ok {
            let (min, max) = (limits.position_min.radians(), limits.position_max.radians());
            for (j, (lo, hi)) in min.iter().zip(&max).enumerate() {
                if lo.is_finite() && hi.is_finite() && lo >= hi {
                    v.error(
                        format!("{key}.limits.position_min[{j}]"),
                        format!(
                            "joint {} minimum {} must be below its maximum {} (position_max[{j}])",
                            j + 1,
                            limits.position_min.written()[j],
                            limits.position_max.written()[j],
                        ),
                    );
                }
            }
        }
    }
}

/// Joint limits of one arm in SI (rad, rad/s), validated: same length as the joints, finite,
/// `min < max`, speeds > 0.
#[derive(Debug, Clone, PartialEq)]
pub struct JointLimits {
    position_min: Vec<f64>,
    position_max: Vec<f64>,
    velocity_max: Vec<f64>,
}

impl JointLimits {
    /// Lower position limits (rad).
    pub fn position_min(&self) -> &[f64] {
        &self.position_min
    }

    /// Upper position limits (rad).
    pub fn position_max(&self) -> &[f64] {
        &self.position_max
    }

    /// Joint speed limits (rad/s).
    pub fn velocity_max(&self) -> &[f64] {
        &self.velocity_max
    }
}

/// One link of an arm in SI: its name and capsule.
#[derive(Debug, Clone, PartialEq)]
pub struct Link {
    pub name: String,
    pub capsule: Capsule,
}

/// One validated arm.
#[derive(Debug, Clone, PartialEq)]
pub struct Arm {
    name: String,
    chain: DynChain,
    limits: JointLimits,
    links: Vec<Link>,
    tool_box: Option<ToolBox>,
    /// World z of the base frame's origin (m).
    base_z: f64,
    /// m: no point of any link is farther than this from the base frame's origin.
    reach: f64,
}

impl Arm {
    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn joint_count(&self) -> usize {
        self.chain.joint_count()
    }

    /// Kinematics of the arm (base, joints, tool).
    pub fn chain(&self) -> &DynChain {
        &self.chain
    }

    pub fn limits(&self) -> &JointLimits {
        &self.limits
    }

    /// The arm's links (capsules), in file order.
    pub fn links(&self) -> &[Link] {
        &self.links
    }

    /// The box the tool point is meant to stay in, if the file gives one.
    pub fn tool_box(&self) -> Option<&ToolBox> {
        self.tool_box.as_ref()
    }

    /// World z range (m) that every point of the arm's links stays within, whatever the joints:
    /// the base frame's z ± a bound on the links' distance from it (each joint row moves its
    /// frame's origin by at most |a| + |d|, the tool frame by its translation, and a link
    /// reaches its farthest end plus its radius).
    pub fn z_span(&self) -> (f64, f64) {
        (self.base_z - self.reach, self.base_z + self.reach)
    }

    /// The upper-cased name that prefixes the arm's channels (`left_arm` → `LEFT_ARM`).
    pub fn channel_prefix(&self) -> String {
        self.name.to_ascii_uppercase()
    }

    /// Default status channel, e.g. `LEFT_ARM_STATUS`.
    pub fn status_channel(&self) -> String {
        format!("{}_STATUS", self.channel_prefix())
    }

    /// Default command channel, e.g. `LEFT_ARM_COMMAND`.
    pub fn command_channel(&self) -> String {
        format!("{}_COMMAND", self.channel_prefix())
    }
}

/// A validated robot description in SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct Robot {
    name: String,
    arms: Vec<Arm>,
    link_pairs: Vec<(LinkRef, LinkRef)>,
}

fn vector(p: (f64, f64, f64)) -> Vector3<f64> {
    Vector3::new(p.0, p.1, p.2)
}

impl Robot {
    /// Validates `desc` (parsed from `file`) and converts it; the error names the file, line
    /// and key of the first problem.
    pub fn from_description(
        desc: &RobotDescription,
        file: &LoadedFile,
    ) -> Result<Self, ConfigError> {
        let mut v = file.validator();
        desc.check(&mut v);
        let mut arms = Vec::with_capacity(desc.arms.len());
        if v.is_ok() {
            for (i, arm) in desc.arms.iter().enumerate() {
                let joints: Vec<DhJoint> = arm.joints.iter().map(JointRow::to_joint).collect();
                // `check` bounds the joint count, so this does not fail; if the two ever
                // disagree it is still a located error, not a panic.
                match DynChain::new(arm.base.to_isometry(), &joints, arm.tool.to_isometry()) {
                    Ok(chain) => arms.push(Arm {
                        name: arm.name.clone(),
                        chain,
                        limits: JointLimits {
                            position_min: arm.limits.position_min.radians(),
                            position_max: arm.limits.position_max.radians(),
                            velocity_max: arm.limits.velocity_max.radians(),
                        },
                        links: arm
                            .links
                            .iter()
                            .map(|l| Link {
                                name: l.name.clone(),
                                capsule: Capsule {
                                    frame: match l.frame {
                                        FrameRef::Base => LinkFrame::Base,
                                        FrameRef::Joint(k) => LinkFrame::Joint(k),
                                        FrameRef::Tool => LinkFrame::Tool,
                                    },
                                    a: vector(l.from),
                                    b: vector(l.to),
                                    radius: l.radius,
                                },
                            })
                            .collect(),
                        tool_box: arm.tool_box.as_ref().map(|b| ToolBox {
                            min: vector(b.min),
                            max: vector(b.max),
                        }),
                        base_z: arm.base.to_isometry().translation.z,
                        reach: arm.reach(),
                    }),
                    Err(e) => v.error(format!("arms[{i}].joints"), e.to_string()),
                }
            }
        }
        v.finish()?;
        // Every unordered pair of links, arm-major, minus the exclusions (validated above).
        let excluded: Vec<(LinkRef, LinkRef)> = desc
            .link_exclusions
            .iter()
            .filter_map(|(a, b)| {
                let (a, b) = (desc.find_link(a)?, desc.find_link(b)?);
                Some(if a < b { (a, b) } else { (b, a) })
            })
            .collect();
        let all: Vec<LinkRef> = arms
            .iter()
            .enumerate()
            .flat_map(|(arm, a)| (0..a.links.len()).map(move |link| LinkRef { arm, link }))
            .collect();
        let mut link_pairs = Vec::new();
        for (i, &a) in all.iter().enumerate() {
            for &b in &all[i + 1..] {
                if !excluded.contains(&(a, b)) {
                    link_pairs.push((a, b));
                }
            }
        }
        Ok(Robot {
            name: desc.name.clone(),
            arms,
            link_pairs,
        })
    }

    /// The link pairs whose distance is checked (every pair not excluded by the file), each
    /// in ascending order.
    pub fn link_pairs(&self) -> &[(LinkRef, LinkRef)] {
        &self.link_pairs
    }

    /// The link called `arm.link` (the names of the file).
    pub fn find_link(&self, name: &str) -> Option<LinkRef> {
        link_by_name(
            name,
            &self.arms,
            |a| &a.name,
            |a, link| a.links.iter().position(|l| l.name == link),
        )
    }

    /// The world z range every link of every arm stays within ([`Arm::z_span`] of all arms).
    pub fn z_span(&self) -> (f64, f64) {
        self.arms
            .iter()
            .map(Arm::z_span)
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), (a, b)| {
                (lo.min(a), hi.max(b))
            })
    }

    /// `arm.link` of a link.
    pub fn link_name(&self, link: LinkRef) -> String {
        let arm = &self.arms[link.arm];
        format!("{}.{}", arm.name, arm.links[link.link].name)
    }

    /// `arm.link–arm.link` or `arm.link–obstacle[i]` of a pair of [`Robot::link_geometry`].
    pub fn pair_name(&self, pair: &Pair) -> String {
        let b = match pair.b {
            Body::Link(l) => self.link_name(l),
            Body::Obstacle(o) => format!("obstacle[{o}]"),
        };
        format!("{}–{}", self.link_name(pair.a), b)
    }

    /// The pairs of [`Robot::link_geometry_excluding`], in its order: the link pairs, then each
    /// link (arm-major) against each of `obstacles` obstacles not in `excluded`.
    pub fn pairs_excluding(&self, obstacles: usize, excluded: &[ObstacleExclusion]) -> Vec<Pair> {
        let mut pairs: Vec<Pair> = self
            .link_pairs
            .iter()
            .map(|&(a, b)| Pair {
                a,
                b: Body::Link(b),
            })
            .collect();
        for (arm, a) in self.arms.iter().enumerate() {
            for link in 0..a.links.len() {
                let l = LinkRef { arm, link };
                for o in 0..obstacles {
                    if !excluded.contains(&(l, None)) && !excluded.contains(&(l, Some(o))) {
                        pairs.push(Pair {
                            a: l,
                            b: Body::Obstacle(o),
                        });
                    }
                }
            }
        }
        pairs
    }

    /// The link geometry for distances: every arm as a [`DhChain<N>`](dualarm_math::kinematics::DhChain)
    /// (every arm must have `N` joints), the robot's link pairs, then every link against every
    /// one of `obstacles` (link-major).
    pub fn link_geometry<const N: usize>(
        &self,
        obstacles: &[WorldCapsule],
    ) -> Result<LinkGeometry<N>, distance::Error> {
        self.link_geometry_excluding(obstacles, &[])
    }

    /// [`Robot::link_geometry`] without the link–obstacle pairs of `excluded`: a link and
    /// `Some(i)` leaves out its pair with obstacle i, `None` its pairs with every obstacle.
    pub fn link_geometry_excluding<const N: usize>(
        &self,
        obstacles: &[WorldCapsule],
        excluded: &[ObstacleExclusion],
    ) -> Result<LinkGeometry<N>, distance::Error> {
        let mut arms = Vec::with_capacity(self.arms.len());
        for (i, arm) in self.arms.iter().enumerate() {
            let chain =
                arm.chain
                    .to_fixed::<N>()
                    .ok_or_else(|| distance::Error::InvalidGeometry {
                        item: format!("arms[{i}]"),
                        reason: format!("{} joints, not {N}", arm.joint_count()),
                    })?;
            arms.push(ArmLinks {
                chain,
                links: arm.links.iter().map(|l| l.capsule).collect(),
            });
        }
        let pairs = self.pairs_excluding(obstacles.len(), excluded);
        LinkGeometry::new(arms, obstacles.to_vec(), pairs)
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// The arms in file order (agent i of the planner is `arms()[i]`).
    pub fn arms(&self) -> &[Arm] {
        &self.arms
    }

    pub fn arm_names(&self) -> Vec<&str> {
        self.arms.iter().map(Arm::name).collect()
    }

    /// The arm called `name` (exact match).
    pub fn arm(&self, name: &str) -> Option<&Arm> {
        self.arms.iter().find(|a| a.name == name)
    }

    /// Position of the arm called `name` in file order (its planner agent index).
    pub fn arm_index(&self, name: &str) -> Option<usize> {
        self.arms.iter().position(|a| a.name == name)
    }
}

/// Loads, validates and converts a robot description. The [`LoadedFile`] keeps the text for
/// republishing (LAUNCH_CONFIG) and for locating later errors.
pub fn load_robot(path: impl AsRef<Path>) -> Result<(Robot, LoadedFile), ConfigError> {
    let (desc, file): (RobotDescription, LoadedFile) = load(path)?;
    let robot = Robot::from_description(&desc, &file)?;
    Ok((robot, file))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identifiers() {
        for ok in ["left_arm", "A", "arm2", "Right_Arm_3"] {
            assert!(is_identifier(ok), "{ok}");
        }
        for bad in [
            "", "2arm", "_arm", "left arm", "left-arm", "ärm", "LEFT.ARM",
        ] {
            assert!(!is_identifier(bad), "{bad}");
        }
    }

    #[test]
    fn transform_frame_is_translation_then_rpy() {
        let f = FixedFrame::Transform {
            translation: (1.0, 2.0, 3.0),
            rpy: (Angle::Deg(0.0), Angle::Deg(0.0), Angle::Deg(90.0)),
        };
        let t = f.to_isometry();
        assert!((t.translation.vector - nalgebra::Vector3::new(1.0, 2.0, 3.0)).norm() < 1e-15);
        // Yaw 90°: x goes to y.
        let x = t.rotation * nalgebra::Vector3::x();
        assert!((x - nalgebra::Vector3::y()).norm() < 1e-15);
    }
}
