//! Forward kinematics and analytic geometric Jacobians of serial revolute chains in Craig's
//! modified Denavit–Hartenberg convention.
//!
//! Layout: [`DhRow`] is one constant row (α, a, θ, d) and [`DhJoint`] one joint row whose θ is
//! `q + offset`; [`dh_transform`] and [`rows_transform`] turn constant rows into isometries (for
//! base and tool frames). [`DhChain<N>`] is a chain of `N` revolute joints between a constant
//! base and a constant tool transform: [`DhChain::fk`] gives the tool pose and
//! [`DhChain::fk_jacobian`] the pose and the 6 × N world-frame Jacobian in one pass, both with
//! fixed-size types and no heap allocation. [`DynChain`] wraps the supported joint counts
//! (1..=[`MAX_JOINTS`]) for callers that learn N at run time (robot files);
//! [`dispatch_chain!`](crate::dispatch_chain) hands the statically sized chain inside it to
//! generic code. [`finite_difference_jacobian`] is the numerical reference the analytic
//! Jacobian is tested against. [`DhChain::joint_frames`] gives every joint's [`Frame`] (what
//! link geometry attached to the joints needs, `crate::distance`) in a pass of its own.
//!
//! Convention: each row is `T = Rx(α) · Tx(a) · Rz(θ) · Tz(d)`, rows are chained base rows,
//! joints 1..N, tool. Everything is SI: radians and metres.

use nalgebra::{
    DMatrix, Isometry3, Matrix3, Quaternion, SMatrix, SVector, Translation3, UnitQuaternion,
    Vector3,
};

/// Largest joint count [`DynChain`] supports.
pub const MAX_JOINTS: usize = 8;

/// Errors of the runtime-sized entry points (the statically sized ones cannot fail).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Error {
    #[error("a chain needs 1 to {MAX_JOINTS} joints, got {0}")]
    UnsupportedJointCount(usize),
    #[error("the chain has {expected} joints, got {got} joint values")]
    JointCount { expected: usize, got: usize },
}

/// One constant modified-DH row: `Rx(alpha) · Tx(a) · Rz(theta) · Tz(d)` (rad, m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DhRow {
    pub alpha: f64,
    pub a: f64,
    pub theta: f64,
    pub d: f64,
}

impl DhRow {
    pub const fn new(alpha: f64, a: f64, theta: f64, d: f64) -> Self {
        DhRow { alpha, a, theta, d }
    }
}

/// One revolute joint row: `Rx(alpha) · Tx(a) · Rz(q + offset) · Tz(d)` (rad, m).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DhJoint {
    pub alpha: f64,
    pub a: f64,
    pub offset: f64,
    pub d: f64,
}

impl DhJoint {
    pub const fn new(alpha: f64, a: f64, offset: f64, d: f64) -> Self {
        DhJoint {
            alpha,
            a,
            offset,
            d,
        }
    }

    /// The row this joint makes at joint angle `q`.
    pub fn row(&self, q: f64) -> DhRow {
        DhRow::new(self.alpha, self.a, q + self.offset, self.d)
    }
}

/// The transform of one row, `Rx(α) · Tx(a) · Rz(θ) · Tz(d)`.
pub fn dh_transform(row: &DhRow) -> Isometry3<f64> {
    let rx = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), row.alpha),
    );
    let tx = Isometry3::translation(row.a, 0.0, 0.0);
    let rz = Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), row.theta),
    );
    let tz = Isometry3::translation(0.0, 0.0, row.d);
    rx * tx * rz * tz
}

/// The product of constant rows in order (identity for none).
pub fn rows_transform(rows: &[DhRow]) -> Isometry3<f64> {
    rows.iter()
        .fold(Isometry3::identity(), |t, row| t * dh_transform(row))
}

/// How `Rx(α)` turns a frame's y and z columns. The right angles of DH tables need no
/// arithmetic, which shortens the per-joint dependency chain of the forward pass.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Twist {
    Zero,
    Quarter,
    MinusQuarter,
    Half,
    General { cos: f64, sin: f64 },
}

impl Twist {
    fn new(alpha: f64) -> Self {
        let (sin, cos) = alpha.sin_cos();
        // Deg(±90) converts to ±π/2 within an ulp, whose cosine is ~6e-17, not 0: such angles
        // are taken as the exact right angle (a change below 1e-15 of any result).
        const TOL: f64 = 1e-15;
        let is = |c: f64, s: f64| (cos - c).abs() <= TOL && (sin - s).abs() <= TOL;
        if is(1.0, 0.0) {
            Twist::Zero
        } else if is(0.0, 1.0) {
            Twist::Quarter
        } else if is(0.0, -1.0) {
            Twist::MinusQuarter
        } else if is(-1.0, 0.0) {
            Twist::Half
        } else {
            Twist::General { cos, sin }
        }
    }

    /// `(y', z')` of `R · Rx(α)` for rotation columns `y`, `z` of `R` (x is unchanged).
    #[inline(always)]
    fn apply(self, y: Vector3<f64>, z: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        match self {
            Twist::Zero => (y, z),
            Twist::Quarter => (z, -y),
            Twist::MinusQuarter => (-z, y),
            Twist::Half => (-y, -z),
            Twist::General { cos, sin } => (y * cos + z * sin, z * cos - y * sin),
        }
    }
}

/// What the forward pass needs of one joint, precomputed at construction.
#[derive(Debug, Clone, Copy, PartialEq)]
struct JointConst {
    twist: Twist,
    a: f64,
    d: f64,
    offset: f64,
}

impl JointConst {
    /// The frame after this joint's row, from the frame before it and sin, cos of θ.
    #[inline(always)]
    fn step(&self, f: &Frame, s: f64, c: f64) -> Frame {
        let (y1, z1) = self.twist.apply(f.y, f.z);
        // Tx(a) runs along x (kept by Rx), Tz(d) along the new z (kept by Rz): the joint
        // axis is z1 through p + a·x, and the frame origin p + a·x + d·z1 lies on it.
        Frame {
            p: f.p + f.x * self.a + z1 * self.d,
            x: f.x * c + y1 * s,
            y: y1 * c - f.x * s,
            z: z1,
        }
    }
}

/// A rigid transform kept as rotation columns and translation: the forward pass composes
/// columns directly, which is cheaper than general 4 × 4 (or quaternion) products. `x`, `y`, `z`
/// are the frame's axes and `p` its origin, all in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    pub x: Vector3<f64>,
    pub y: Vector3<f64>,
    pub z: Vector3<f64>,
    pub p: Vector3<f64>,
}

impl Default for Frame {
    /// The identity (the world frame itself).
    fn default() -> Self {
        Frame {
            x: Vector3::x(),
            y: Vector3::y(),
            z: Vector3::z(),
            p: Vector3::zeros(),
        }
    }
}

impl Frame {
    /// World coordinates of the point with coordinates `v` in this frame.
    #[inline(always)]
    pub fn point(&self, v: &Vector3<f64>) -> Vector3<f64> {
        self.p + self.x * v.x + self.y * v.y + self.z * v.z
    }

    /// The same transform as an isometry.
    pub fn to_isometry(&self) -> Isometry3<f64> {
        to_isometry(&Matrix3::from_columns(&[self.x, self.y, self.z]), self.p)
    }

    fn from_isometry(t: &Isometry3<f64>) -> Self {
        let r = t.rotation.to_rotation_matrix().into_inner();
        Frame {
            x: r.column(0).into_owned(),
            y: r.column(1).into_owned(),
            z: r.column(2).into_owned(),
            p: t.translation.vector,
        }
    }
}

/// A serial chain of `N` revolute joints in modified DH between a constant base and tool.
///
/// Construction precomputes the base and tool frames and how each α acts, so a call costs one
/// (fast) `sin_cos` and a few 3-vector operations per joint.
#[derive(Debug, Clone, PartialEq)]
pub struct DhChain<const N: usize> {
    base: Isometry3<f64>,
    joints: [DhJoint; N],
    tool: Isometry3<f64>,
    base_frame: Frame,
    /// `None` for a pure translation (the usual tool): saves a 3 × 3 product.
    tool_rotation: Option<Matrix3<f64>>,
    tool_translation: Vector3<f64>,
    consts: [JointConst; N],
}

impl<const N: usize> DhChain<N> {
    /// A chain `base · joints[0] · … · joints[N-1] · tool`.
    pub fn new(base: Isometry3<f64>, joints: [DhJoint; N], tool: Isometry3<f64>) -> Self {
        let consts = joints.map(|j| JointConst {
            twist: Twist::new(j.alpha),
            a: j.a,
            d: j.d,
            offset: j.offset,
        });
        let tool_rotation = tool.rotation.to_rotation_matrix().into_inner();
        DhChain {
            base,
            joints,
            tool,
            base_frame: Frame::from_isometry(&base),
            tool_rotation: (tool_rotation != Matrix3::identity()).then_some(tool_rotation),
            tool_translation: tool.translation.vector,
            consts,
        }
    }

    /// A chain whose base and tool are given as constant rows.
    pub fn from_rows(base: &[DhRow], joints: [DhJoint; N], tool: &[DhRow]) -> Self {
        Self::new(rows_transform(base), joints, rows_transform(tool))
    }

    pub const fn joint_count(&self) -> usize {
        N
    }

    pub fn base(&self) -> &Isometry3<f64> {
        &self.base
    }

    pub fn joints(&self) -> &[DhJoint; N] {
        &self.joints
    }

    pub fn tool(&self) -> &Isometry3<f64> {
        &self.tool
    }

    /// The forward pass: returns the last joint's frame and stores each joint's world-frame
    /// axis and a point on it (its frame origin).
    #[inline(always)]
    fn forward(
        &self,
        q: &SVector<f64, N>,
        axes: &mut [Vector3<f64>; N],
        origins: &mut [Vector3<f64>; N],
    ) -> Frame {
        self.walk(q, |i, f| {
            axes[i] = f.z;
            origins[i] = f.p;
        })
    }

    /// The frame chain at `q`: `visit(i, frame after joint i + 1's row)` for every joint, then
    /// the last joint's frame.
    #[inline(always)]
    fn walk(&self, q: &SVector<f64, N>, mut visit: impl FnMut(usize, &Frame)) -> Frame {
        // All sines and cosines first: they do not depend on the frame chain, so they overlap
        // with it instead of sitting on its critical path.
        let mut theta = [0.0; N];
        for ((t, j), qi) in theta.iter_mut().zip(&self.consts).zip(q.iter()) {
            *t = qi + j.offset;
        }
        let (sin, cos) = sin_cos_array(&theta);
        let mut f = self.base_frame;
        for (i, j) in self.consts.iter().enumerate() {
            f = j.step(&f, sin[i], cos[i]);
            visit(i, &f);
        }
        f
    }

    /// Every joint frame at `q`: `joints[i]` is the frame after joint i + 1's row (its z axis is
    /// that joint's axis, its origin on it), in the world frame. The base frame is
    /// [`DhChain::base_frame`], the tool frame [`DhChain::tool_frame`] of `joints[N - 1]`. A
    /// separate pass from [`DhChain::fk_jacobian`] (which keeps only axes and origins), so that
    /// path is not slowed by storing rotations it does not need.
    pub fn joint_frames(&self, q: &SVector<f64, N>, joints: &mut [Frame; N]) {
        self.walk(q, |i, f| joints[i] = *f);
    }

    /// The constant frame before joint 1's row (world → base), in the world frame.
    pub fn base_frame(&self) -> Frame {
        self.base_frame
    }

    /// The tool frame, given the last joint's frame.
    pub fn tool_frame(&self, last: &Frame) -> Frame {
        let r = self.tool_rotation(last);
        Frame {
            x: r.column(0).into_owned(),
            y: r.column(1).into_owned(),
            z: r.column(2).into_owned(),
            p: self.tool_position(last),
        }
    }

    #[inline(always)]
    fn tool_position(&self, f: &Frame) -> Vector3<f64> {
        let t = &self.tool_translation;
        f.p + f.x * t.x + f.y * t.y + f.z * t.z
    }

    #[inline(always)]
    fn tool_rotation(&self, f: &Frame) -> Matrix3<f64> {
        let r = Matrix3::from_columns(&[f.x, f.y, f.z]);
        match &self.tool_rotation {
            Some(t) => r * t,
            None => r,
        }
    }

    /// Tool pose in the world frame at joint angles `q` (rad).
    pub fn fk(&self, q: &SVector<f64, N>) -> Isometry3<f64> {
        let f = self.forward(q, &mut [Vector3::zeros(); N], &mut [Vector3::zeros(); N]);
        to_isometry(&self.tool_rotation(&f), self.tool_position(&f))
    }

    /// Tool position only (cheapest: no orientation).
    pub fn fk_position(&self, q: &SVector<f64, N>) -> Vector3<f64> {
        let f = self.forward(q, &mut [Vector3::zeros(); N], &mut [Vector3::zeros(); N]);
        self.tool_position(&f)
    }

    /// Tool pose and the geometric Jacobian at `q`, in one pass.
    ///
    /// Column i is `[z_i × (p_tool − o_i); z_i]` in the world frame (linear rows first), so
    /// `[v; ω] = J · q̇` for the tool point.
    pub fn fk_jacobian(&self, q: &SVector<f64, N>) -> (Isometry3<f64>, SMatrix<f64, 6, N>) {
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        let (r, p) = self.fill_jacobian(q, &mut jac);
        (to_isometry(&r, p), jac)
    }

    /// As [`DhChain::fk_jacobian`] with the orientation as a rotation matrix (skips the
    /// quaternion conversion).
    pub fn fk_jacobian_matrix(
        &self,
        q: &SVector<f64, N>,
    ) -> (Matrix3<f64>, Vector3<f64>, SMatrix<f64, 6, N>) {
        let mut jac = SMatrix::<f64, 6, N>::zeros();
        let (r, p) = self.fill_jacobian(q, &mut jac);
        (r, p, jac)
    }

    /// Writes the Jacobian into `jac` (the caller's return slot: no copy of the 6 × N matrix)
    /// and returns the tool rotation and position.
    #[inline(always)]
    fn fill_jacobian(
        &self,
        q: &SVector<f64, N>,
        jac: &mut SMatrix<f64, 6, N>,
    ) -> (Matrix3<f64>, Vector3<f64>) {
        let mut axes = [Vector3::zeros(); N];
        let mut origins = [Vector3::zeros(); N];
        let f = self.forward(q, &mut axes, &mut origins);
        let p = self.tool_position(&f);
        // Column-major storage: each chunk of 6 is one column.
        for (col, (z, o)) in jac
            .as_mut_slice()
            .chunks_exact_mut(6)
            .zip(axes.iter().zip(origins.iter()))
        {
            let v = z.cross(&(p - o));
            col.copy_from_slice(&[v.x, v.y, v.z, z.x, z.y, z.z]);
        }
        (self.tool_rotation(&f), p)
    }
}

/// Rotation matrix to unit quaternion (Shepperd's method: the largest of w, x, y, z is taken
/// from the diagonal, so the square root is never of a small number), with one division.
#[inline]
fn to_isometry(r: &Matrix3<f64>, p: Vector3<f64>) -> Isometry3<f64> {
    let (m00, m11, m22) = (r[(0, 0)], r[(1, 1)], r[(2, 2)]);
    let trace = m00 + m11 + m22;
    let q = if trace > 0.0 {
        let s = 2.0 * (1.0 + trace).sqrt(); // 4w
        let k = 1.0 / s;
        Quaternion::new(
            0.25 * s,
            (r[(2, 1)] - r[(1, 2)]) * k,
            (r[(0, 2)] - r[(2, 0)]) * k,
            (r[(1, 0)] - r[(0, 1)]) * k,
        )
    } else if m00 > m11 && m00 > m22 {
        let s = 2.0 * (1.0 + m00 - m11 - m22).sqrt(); // 4x
        let k = 1.0 / s;
        Quaternion::new(
            (r[(2, 1)] - r[(1, 2)]) * k,
            0.25 * s,
            (r[(0, 1)] + r[(1, 0)]) * k,
            (r[(0, 2)] + r[(2, 0)]) * k,
        )
    } else if m11 > m22 {
        let s = 2.0 * (1.0 + m11 - m00 - m22).sqrt(); // 4y
        let k = 1.0 / s;
        Quaternion::new(
            (r[(0, 2)] - r[(2, 0)]) * k,
            (r[(0, 1)] + r[(1, 0)]) * k,
            0.25 * s,
            (r[(1, 2)] + r[(2, 1)]) * k,
        )
    } else {
        let s = 2.0 * (1.0 + m22 - m00 - m11).sqrt(); // 4z
        let k = 1.0 / s;
        Quaternion::new(
            (r[(1, 0)] - r[(0, 1)]) * k,
            (r[(0, 2)] + r[(2, 0)]) * k,
            (r[(1, 2)] + r[(2, 1)]) * k,
            0.25 * s,
        )
    };
    // The matrix is orthonormal to rounding, so q is unit to rounding.
    Isometry3::from_parts(Translation3::from(p), UnitQuaternion::new_unchecked(q))
}

/// Sines and cosines of `N` angles. Seven glibc `sincos` calls alone take about as long as
/// the whole FK + Jacobian budget; this evaluates the angles two at a time, branch-free, in
/// SSE2 packed operations. Angles beyond ±1e5 rad (or non-finite) go to libm.
#[inline(always)]
fn sin_cos_array<const N: usize>(x: &[f64; N]) -> ([f64; N], [f64; N]) {
    let mut sin = [0.0; N];
    let mut cos = [0.0; N];
    if x.iter().all(|v| v.abs() <= 1.0e5) {
        // Two lanes at a time, written lane-wise so that they become SSE2 packed operations.
        for start in (0..N).step_by(2) {
            let lanes = [x[start], if start + 1 < N { x[start + 1] } else { 0.0 }];
            let (s, c) = sin_cos_reduced(lanes);
            let n = 2.min(N - start);
            sin[start..start + n].copy_from_slice(&s[..n]);
            cos[start..start + n].copy_from_slice(&c[..n]);
        }
    } else {
        for ((s, c), &v) in sin.iter_mut().zip(cos.iter_mut()).zip(x) {
            (*s, *c) = v.sin_cos();
        }
    }
    (sin, cos)
}

/// `(sin x, cos x)` for |x| ≤ 1e5 from one shared range reduction: Cody–Waite reduction by
/// π/2 with a 3-part constant (the products with k are exact for |k| < 2^20) and the fdlibm
/// kernels on [−π/4, π/4]; error within an ulp or so of libm.
#[inline(always)]
fn sin_cos_reduced<const L: usize>(x: [f64; L]) -> ([f64; L], [f64; L]) {
    // π/2 split so that k·PIO2_1 and k·PIO2_2 are exact (fdlibm's pio2_1, pio2_2, pio2_3).
    const PIO2_1: f64 = 1.570_796_326_734_125_6;
    const PIO2_2: f64 = 6.077_100_506_303_966e-11;
    const PIO2_3: f64 = 2.022_266_248_711_166_5e-21;
    // Adding and subtracting 1.5·2^52 rounds to the nearest integer without a libm call.
    const ROUND: f64 = 6_755_399_441_055_744.0;
    const S: [f64; 6] = [
        -1.666_666_666_666_663_2e-1,
        8.333_333_333_322_49e-3,
        -1.984_126_982_985_795e-4,
        2.755_731_370_707_006_8e-6,
        -2.505_076_025_340_686_3e-8,
        1.589_690_995_211_55e-10,
    ];
    const C: [f64; 6] = [
        4.166_666_666_666_66e-2,
        -1.388_888_888_887_411e-3,
        2.480_158_728_947_673e-5,
        -2.755_731_435_139_066_3e-7,
        2.087_572_321_298_175e-9,
        -1.135_964_755_778_819_5e-11,
    ];
    let mut sin = [0.0; L];
    let mut cos = [0.0; L];
    for l in 0..L {
        let x = x[l];
        let shifted = x * std::f64::consts::FRAC_2_PI + ROUND;
        let k = shifted - ROUND;
        // The low mantissa bits of `shifted` hold k (two's complement): k mod 4 is the quadrant.
        let quadrant = shifted.to_bits();
        let r = ((x - k * PIO2_1) - k * PIO2_2) - k * PIO2_3;
        let z = r * r;
        let sr = S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5])));
        let s = r + z * r * (S[0] + z * sr);
        let cr = z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
        let hz = 0.5 * z;
        let w = 1.0 - hz;
        let c = w + (((1.0 - w) - hz) + z * cr);
        // Quadrants 0..3 give (s, c), (c, −s), (−s, −c), (−c, s): a swap and two sign flips,
        // as bit operations so that the lanes stay branch-free.
        let swap = 0u64.wrapping_sub(quadrant & 1);
        let (sb, cb) = (s.to_bits(), c.to_bits());
        let sin_bits = (sb & !swap) | (cb & swap);
        let cos_bits = (cb & !swap) | (sb & swap);
        sin[l] = f64::from_bits(sin_bits ^ ((quadrant & 2) << 62));
        cos[l] = f64::from_bits(cos_bits ^ ((quadrant.wrapping_add(1) & 2) << 62));
    }
    (sin, cos)
}

/// A chain whose joint count is known only at run time (read from a robot file).
#[derive(Debug, Clone, PartialEq)]
pub enum DynChain {
    J1(DhChain<1>),
    J2(DhChain<2>),
    J3(DhChain<3>),
    J4(DhChain<4>),
    J5(DhChain<5>),
    J6(DhChain<6>),
    J7(DhChain<7>),
    J8(DhChain<8>),
}

/// Runs `$body` with `$c` bound to the statically sized [`DhChain`] inside a [`DynChain`]
/// (`$chain` is an expression of type `&DynChain`), e.g.
/// `dispatch_chain!(&chain, c => c.joint_count())`.
#[macro_export]
macro_rules! dispatch_chain {
    ($chain:expr, $c:ident => $body:expr) => {
        match $chain {
            $crate::kinematics::DynChain::J1($c) => $body,
            $crate::kinematics::DynChain::J2($c) => $body,
            $crate::kinematics::DynChain::J3($c) => $body,
            $crate::kinematics::DynChain::J4($c) => $body,
            $crate::kinematics::DynChain::J5($c) => $body,
            $crate::kinematics::DynChain::J6($c) => $body,
            $crate::kinematics::DynChain::J7($c) => $body,
            $crate::kinematics::DynChain::J8($c) => $body,
        }
    };
}

fn array<const N: usize>(joints: &[DhJoint]) -> [DhJoint; N] {
    std::array::from_fn(|i| joints[i])
}

impl DynChain {
    /// A chain with `joints.len()` joints (1..=[`MAX_JOINTS`]).
    pub fn new(
        base: Isometry3<f64>,
        joints: &[DhJoint],
        tool: Isometry3<f64>,
    ) -> Result<Self, Error> {
        Ok(match joints.len() {
            1 => DynChain::J1(DhChain::new(base, array(joints), tool)),
            2 => DynChain::J2(DhChain::new(base, array(joints), tool)),
            3 => DynChain::J3(DhChain::new(base, array(joints), tool)),
            4 => DynChain::J4(DhChain::new(base, array(joints), tool)),
            5 => DynChain::J5(DhChain::new(base, array(joints), tool)),
            6 => DynChain::J6(DhChain::new(base, array(joints), tool)),
            7 => DynChain::J7(DhChain::new(base, array(joints), tool)),
            8 => DynChain::J8(DhChain::new(base, array(joints), tool)),
            n => return Err(Error::UnsupportedJointCount(n)),
        })
    }

    pub fn joint_count(&self) -> usize {
        dispatch_chain!(self, c => c.joint_count())
    }

    pub fn joints(&self) -> &[DhJoint] {
        dispatch_chain!(self, c => c.joints().as_slice())
    }

    pub fn base(&self) -> &Isometry3<f64> {
        dispatch_chain!(self, c => c.base())
    }

    pub fn tool(&self) -> &Isometry3<f64> {
        dispatch_chain!(self, c => c.tool())
    }

    /// The chain as a [`DhChain<N>`] when it has `N` joints (`None` otherwise).
    pub fn to_fixed<const N: usize>(&self) -> Option<DhChain<N>> {
        let joints: [DhJoint; N] = self.joints().try_into().ok()?;
        Some(DhChain::new(*self.base(), joints, *self.tool()))
    }

    fn check(&self, q: &[f64]) -> Result<(), Error> {
        let expected = self.joint_count();
        if q.len() == expected {
            Ok(())
        } else {
            Err(Error::JointCount {
                expected,
                got: q.len(),
            })
        }
    }

    /// Tool pose at joint angles `q` (rad, one per joint).
    pub fn fk(&self, q: &[f64]) -> Result<Isometry3<f64>, Error> {
        self.check(q)?;
        Ok(dispatch_chain!(self, c => c.fk(&SVector::from_column_slice(q))))
    }

    /// Tool pose and the 6 × n geometric Jacobian written into `jacobian`. No allocation when
    /// `jacobian` already is 6 × n (it is reshaped once otherwise), so callers can reuse it.
    pub fn fk_jacobian_into(
        &self,
        q: &[f64],
        jacobian: &mut DMatrix<f64>,
    ) -> Result<Isometry3<f64>, Error> {
        self.check(q)?;
        if jacobian.shape() != (6, q.len()) {
            *jacobian = DMatrix::zeros(6, q.len());
        }
        Ok(dispatch_chain!(self, c => {
            let (pose, jac) = c.fk_jacobian(&SVector::from_column_slice(q));
            jacobian.copy_from(&jac);
            pose
        }))
    }

    /// Tool pose and a newly allocated 6 × n geometric Jacobian.
    pub fn fk_jacobian(&self, q: &[f64]) -> Result<(Isometry3<f64>, DMatrix<f64>), Error> {
        let mut jacobian = DMatrix::zeros(6, q.len());
        let pose = self.fk_jacobian_into(q, &mut jacobian)?;
        Ok((pose, jacobian))
    }
}

/// Central finite differences of FK at `q` with step `h` (rad): linear rows from the tool
/// position, angular rows from the rotation log of `R(q + h·e_i) · R(q − h·e_i)ᵀ / (2h)`,
/// which is the world-frame angular velocity per unit joint rate.
pub fn finite_difference_jacobian<const N: usize>(
    chain: &DhChain<N>,
    q: &SVector<f64, N>,
    h: f64,
) -> SMatrix<f64, 6, N> {
    let mut jac = SMatrix::<f64, 6, N>::zeros();
    for i in 0..N {
        let mut plus = *q;
        let mut minus = *q;
        plus[i] += h;
        minus[i] -= h;
        let tp = chain.fk(&plus);
        let tm = chain.fk(&minus);
        let v = (tp.translation.vector - tm.translation.vector) / (2.0 * h);
        let w = (tp.rotation * tm.rotation.inverse()).scaled_axis() / (2.0 * h);
        jac.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        jac.fixed_view_mut::<3, 1>(3, i).copy_from(&w);
    }
    jac
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Rotation3;
    use std::f64::consts::{FRAC_PI_2, PI};

    #[test]
    fn fast_sin_cos_matches_libm() {
        let mut worst: f64 = 0.0;
        for i in -200_000..=200_000 {
            // Dense over ±20 rad, the quadrant boundaries exactly, and large angles.
            let x = [
                i as f64 * 1.0e-4,
                i as f64 * FRAC_PI_2 / 1000.0,
                i as f64 * 0.4999,
            ];
            let (s, c) = sin_cos_array(&x);
            for k in 0..3 {
                let (ls, lc) = x[k].sin_cos();
                worst = worst.max((s[k] - ls).abs()).max((c[k] - lc).abs());
            }
        }
        assert!(worst <= 2.0 * f64::EPSILON, "worst error {worst:e}");
        let big = [0.5, 1.5e5, -3.0e7];
        let (s, c) = sin_cos_array(&big);
        for k in 0..3 {
            assert_eq!((s[k], c[k]), big[k].sin_cos());
        }
        let (s, c) = sin_cos_array(&[f64::NAN, f64::INFINITY]);
        assert!(s.iter().chain(&c).all(|v| v.is_nan()));
    }

    #[test]
    fn quaternion_conversion_covers_every_branch() {
        let mut rotations = vec![
            Rotation3::identity(),
            // Trace ≤ 0 with the largest diagonal entry in x, y and z in turn.
            Rotation3::from_axis_angle(&Vector3::x_axis(), PI),
            Rotation3::from_axis_angle(&Vector3::y_axis(), PI),
            Rotation3::from_axis_angle(&Vector3::z_axis(), PI),
            Rotation3::from_axis_angle(&Vector3::x_axis(), 2.5),
            Rotation3::from_axis_angle(&Vector3::y_axis(), -2.5),
            Rotation3::from_axis_angle(&Vector3::z_axis(), 3.0),
        ];
        for i in 0..50 {
            let t = i as f64;
            rotations.push(Rotation3::from_euler_angles(
                0.37 * t,
                -0.23 * t,
                0.11 * t * t,
            ));
        }
        for r in rotations {
            let iso = to_isometry(r.matrix(), Vector3::new(1.0, 2.0, 3.0));
            let back = iso.rotation.to_rotation_matrix();
            assert!((back.matrix() - r.matrix()).norm() < 1e-14, "{r}");
            assert!((iso.rotation.norm() - 1.0).abs() < 1e-15);
            assert_eq!(iso.translation.vector, Vector3::new(1.0, 2.0, 3.0));
        }
    }

    #[test]
    fn right_angle_twists_are_exact_and_others_general() {
        assert_eq!(Twist::new(0.0), Twist::Zero);
        assert_eq!(Twist::new(90f64.to_radians()), Twist::Quarter);
        assert_eq!(Twist::new((-90f64).to_radians()), Twist::MinusQuarter);
        assert_eq!(Twist::new(PI), Twist::Half);
        assert_eq!(Twist::new(-PI), Twist::Half);
        assert!(matches!(Twist::new(1.57), Twist::General { .. }));
        // Each shortcut equals the general formula.
        let (y, z) = (Vector3::new(0.1, 0.2, 0.3), Vector3::new(-0.4, 0.5, 0.6));
        for alpha in [0.0, FRAC_PI_2, -FRAC_PI_2, PI] {
            let (sin, cos) = f64::sin_cos(alpha);
            let (y1, z1) = Twist::new(alpha).apply(y, z);
            let (y2, z2) = Twist::General { cos, sin }.apply(y, z);
            assert!(
                (y1 - y2).norm() < 1e-15 && (z1 - z2).norm() < 1e-15,
                "{alpha}"
            );
        }
    }

    #[test]
    fn row_matches_craig_closed_form() {
        let row = DhRow::new(0.7, 0.3, -1.1, 0.25);
        let t = dh_transform(&row).to_homogeneous();
        let (sa, ca) = row.alpha.sin_cos();
        let (st, ct) = row.theta.sin_cos();
        // Craig (3.6): the modified-DH link transform.
        #[rustfmt::skip]
        let expected = nalgebra::Matrix4::new(
            ct,      -st,      0.0,  row.a,
            st * ca, ct * ca, -sa,  -sa * row.d,
            st * sa, ct * sa,  ca,   ca * row.d,
            0.0,     0.0,      0.0,  1.0,
        );
        assert!((t - expected).norm() < 1e-14, "{t}\n{expected}");
    }

    /// Rows, chain and joint state of [`three_joint_chain`].
    type ThreeJoints = (
        [DhRow; 2],
        [DhJoint; 3],
        [DhRow; 1],
        DhChain<3>,
        SVector<f64, 3>,
    );

    /// A 3-joint chain with non-trivial rows everywhere, its base mirrored by `side` (±1), and
    /// a joint state.
    fn three_joint_chain(side: f64) -> ThreeJoints {
        let base = [
            DhRow::new(0.0, side * 0.274, side * FRAC_PI_2, 0.0),
            DhRow::new(FRAC_PI_2, 0.0, 0.0, 0.0),
        ];
        let joints = [
            DhJoint::new(0.0, 0.1, 0.3, 0.2),
            DhJoint::new(-FRAC_PI_2, 0.05, PI, -0.1),
            DhJoint::new(0.4, 0.0, -0.2, 0.313),
        ];
        let tool = [DhRow::new(0.1, 0.02, 0.3, 0.42)];
        let chain = DhChain::from_rows(&base, joints, &tool);
        (
            base,
            joints,
            tool,
            chain,
            SVector::<f64, 3>::new(0.5, -1.2, 2.0),
        )
    }

    #[test]
    fn chain_equals_product_of_row_transforms() {
        let (base, joints, tool, chain, q) = three_joint_chain(1.0);
        let expected = joints
            .iter()
            .zip(q.iter())
            .fold(rows_transform(&base), |t, (j, &qi)| {
                t * dh_transform(&j.row(qi))
            })
            * rows_transform(&tool);
        let got = chain.fk(&q);
        assert!((got.to_homogeneous() - expected.to_homogeneous()).norm() < 1e-14);
        assert!((chain.fk_position(&q) - expected.translation.vector).norm() < 1e-15);
        let (r, p, _) = chain.fk_jacobian_matrix(&q);
        assert!((r - expected.rotation.to_rotation_matrix().into_inner()).norm() < 1e-14);
        assert!((p - expected.translation.vector).norm() < 1e-15);
    }

    #[test]
    fn joint_frames_are_the_partial_row_products() {
        let (base, joints, tool, chain, q) = three_joint_chain(-1.0);
        let mut frames = [Frame::default(); 3];
        chain.joint_frames(&q, &mut frames);
        let close = |f: &Frame, t: &Isometry3<f64>| {
            (f.to_isometry().to_homogeneous() - t.to_homogeneous()).norm() < 1e-14
        };
        let mut t = rows_transform(&base);
        assert!(close(&chain.base_frame(), &t));
        for (i, (j, &qi)) in joints.iter().zip(q.iter()).enumerate() {
            t *= dh_transform(&j.row(qi));
            assert!(close(&frames[i], &t), "joint {i}");
        }
        let tool_pose = t * rows_transform(&tool);
        assert!(close(&chain.tool_frame(&frames[2]), &tool_pose));
        assert!((chain.fk(&q).to_homogeneous() - tool_pose.to_homogeneous()).norm() < 1e-14);
        // The axes and origins of the Jacobian are those of the joint frames.
        let (_, jac) = chain.fk_jacobian(&q);
        for (i, f) in frames.iter().enumerate() {
            assert_eq!(jac.fixed_view::<3, 1>(3, i).into_owned(), f.z);
        }
        let v = Vector3::new(0.3, -0.2, 0.1);
        let expected = frames[1].to_isometry() * nalgebra::Point3::from(v);
        assert!((frames[1].point(&v) - expected.coords).norm() < 1e-15);
    }

    #[test]
    fn planar_two_link_jacobian_is_the_textbook_one() {
        // Two unit links in the x-y plane: J = [[-s1 - s12, -s12], [c1 + c12, c12]].
        let chain = DhChain::new(
            Isometry3::identity(),
            [
                DhJoint::new(0.0, 0.0, 0.0, 0.0),
                DhJoint::new(0.0, 1.0, 0.0, 0.0),
            ],
            Isometry3::translation(1.0, 0.0, 0.0),
        );
        let (q1, q2) = (0.4, 0.9);
        let (pose, j) = chain.fk_jacobian(&SVector::<f64, 2>::new(q1, q2));
        let (s1, c1) = f64::sin_cos(q1);
        let (s12, c12) = f64::sin_cos(q1 + q2);
        assert!((pose.translation.vector - Vector3::new(c1 + c12, s1 + s12, 0.0)).norm() < 1e-15);
        #[rustfmt::skip]
        let expected = SMatrix::<f64, 6, 2>::new(
            -s1 - s12, -s12,
            c1 + c12,  c12,
            0.0,       0.0,
            0.0,       0.0,
            0.0,       0.0,
            1.0,       1.0,
        );
        assert!((j - expected).norm() < 1e-15, "{j}");
    }

    #[test]
    fn dyn_chain_checks_counts_and_matches_static() {
        let joints = [DhJoint::new(0.2, 0.1, 0.0, 0.3); 9];
        assert_eq!(
            DynChain::new(Isometry3::identity(), &joints, Isometry3::identity()),
            Err(Error::UnsupportedJointCount(9))
        );
        assert_eq!(
            DynChain::new(Isometry3::identity(), &[], Isometry3::identity()),
            Err(Error::UnsupportedJointCount(0))
        );
        let tool = Isometry3::translation(0.0, 0.0, 0.42);
        let dynamic = DynChain::new(Isometry3::identity(), &joints[..4], tool).unwrap();
        let fixed = DhChain::new(Isometry3::identity(), array::<4>(&joints), tool);
        assert_eq!(dynamic.joint_count(), 4);
        assert_eq!(
            dynamic.fk(&[0.1; 3]),
            Err(Error::JointCount {
                expected: 4,
                got: 3
            })
        );
        let q = [0.1, -0.2, 0.3, -0.4];
        let (pose, jac) = dynamic.fk_jacobian(&q).unwrap();
        let (pose_s, jac_s) = fixed.fk_jacobian(&SVector::from(q));
        assert_eq!(pose, pose_s);
        assert_eq!(jac.as_slice(), jac_s.as_slice());
        assert_eq!(dynamic.to_fixed::<4>(), Some(fixed.clone()));
        assert_eq!(dynamic.to_fixed::<3>(), None);
        let mut reused = DMatrix::zeros(1, 1);
        dynamic.fk_jacobian_into(&q, &mut reused).unwrap();
        assert_eq!(reused, jac);
    }
}
