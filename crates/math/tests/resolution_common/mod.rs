//! Shared helpers of the joint-resolution tests and benchmark: a small modified-DH model of the
//! LWA3 arms (kinematics.md), random Jacobians of controlled conditioning, SVD reference values.
#![allow(dead_code)] // each test crate uses a different part

use nalgebra::{DMatrix, Isometry3, SMatrix, SVector, Translation3, UnitQuaternion, Vector3};
use rand::Rng;

pub const DEG: f64 = std::f64::consts::PI / 180.0;

/// One modified-DH row (α, a, θ, d): T = Rx(α) Tx(a) Rz(θ) Tz(d), θ = q + offset for a joint.
#[derive(Clone, Copy)]
pub struct Row {
    pub alpha: f64,
    pub a: f64,
    pub theta: f64,
    pub d: f64,
}

const fn row(alpha_deg: f64, a: f64, theta_deg: f64, d: f64) -> Row {
    Row {
        alpha: alpha_deg * DEG,
        a,
        theta: theta_deg * DEG,
        d,
    }
}

fn transform(r: &Row, q: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::identity(),
        UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r.alpha),
    ) * Isometry3::translation(r.a, 0.0, 0.0)
        * Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), r.theta + q),
        )
        * Isometry3::translation(0.0, 0.0, r.d)
}

/// A 7-joint serial chain: fixed base rows, joint rows (θ = q + offset), fixed tool rows.
pub struct Chain {
    pub base: Vec<Row>,
    pub joints: [Row; 7],
    pub tool: Vec<Row>,
}

impl Chain {
    /// Tool position and 6×7 geometric Jacobian (linear rows first) in the world frame.
    pub fn fk_jacobian(&self, q: &SVector<f64, 7>) -> (Vector3<f64>, SMatrix<f64, 6, 7>) {
        let mut t = Isometry3::identity();
        for r in &self.base {
            t *= transform(r, 0.0);
        }
        let mut axes = [(Vector3::zeros(), Vector3::zeros()); 7];
        for (i, r) in self.joints.iter().enumerate() {
            t *= transform(r, q[i]);
            // Joint i turns about the z axis of its own frame, through its origin.
            axes[i] = (t.rotation * Vector3::z(), t.translation.vector);
        }
        for r in &self.tool {
            t *= transform(r, 0.0);
        }
        let p = t.translation.vector;
        let mut jac = SMatrix::<f64, 6, 7>::zeros();
        for (i, (z, o)) in axes.iter().enumerate() {
            jac.fixed_view_mut::<3, 1>(0, i)
                .copy_from(&z.cross(&(p - o)));
            jac.fixed_view_mut::<3, 1>(3, i).copy_from(z);
        }
        (p, jac)
    }
}

/// Joint rows of table 4.1 (joint 1's and 3's offsets as given).
fn table_4_1(offset1: f64, offset3: f64) -> [Row; 7] {
    [
        row(0.0, 0.0, offset1, 0.0),
        row(-90.0, 0.0, 180.0, 0.0),
        row(-90.0, 0.0, offset3, 0.313),
        row(-90.0, 0.0, 180.0, 0.0),
        row(-90.0, 0.0, 180.0, 0.2665),
        row(-90.0, 0.0, 180.0, 0.0),
        row(-90.0, 0.0, 180.0, 0.0),
    ]
}

/// Description "thesis-sim": both arms identical, base identity, tool Tz(0.01).
pub fn thesis_sim() -> Chain {
    Chain {
        base: vec![],
        joints: table_4_1(0.0, 180.0),
        tool: vec![row(0.0, 0.0, 0.0, 0.01)],
    }
}

/// Description "dumbo", right (`right = true`) or left arm.
pub fn dumbo(right: bool) -> Chain {
    let (a, theta, offset3) = if right {
        (0.274, 90.0, 270.0)
    } else {
        (-0.274, -90.0, 90.0)
    };
    Chain {
        base: vec![row(0.0, a, theta, 0.0), row(90.0, 0.0, 0.0, 0.0)],
        joints: table_4_1(90.0, offset3),
        tool: vec![row(0.0, 0.0, 0.0, 0.42)],
    }
}

pub fn degrees(q: [f64; 7]) -> SVector<f64, 7> {
    SVector::from(q) * DEG
}

/// Smallest singular value of the given rows and columns of `jac` (reference SVD).
pub fn sigma_min<const N: usize>(jac: &SMatrix<f64, 6, N>, rows: usize, columns: u32) -> f64 {
    let cols: Vec<usize> = (0..N).filter(|j| columns & (1 << j) != 0).collect();
    let m = DMatrix::from_fn(rows, cols.len(), |i, k| jac[(i, cols[k])]);
    let sv = m.singular_values();
    // A wide matrix has `rows` singular values; fewer columns than rows means rank-deficient.
    if cols.len() < rows { 0.0 } else { sv.min() }
}

/// Orthonormal columns (rows × cols, cols ≤ rows) from the QR of a random matrix.
pub fn random_orthonormal(rng: &mut impl Rng, rows: usize, cols: usize) -> DMatrix<f64> {
    loop {
        let a = DMatrix::from_fn(rows, cols, |_, _| rng.random_range(-1.0..1.0));
        let qr = a.qr();
        if qr.r().diagonal().iter().all(|d: &f64| d.abs() > 1e-3) {
            return qr.q().columns(0, cols).into_owned();
        }
    }
}

/// A 6×N Jacobian whose first `rows` rows restricted to the `columns` bitmask have exactly the
/// singular values `sigmas` (length `rows`, ≤ the number of columns); every other entry is
/// random in [-1, 1] (it must not matter for braked columns).
pub fn jacobian_with_singular_values<const N: usize>(
    rng: &mut impl Rng,
    rows: usize,
    columns: u32,
    sigmas: &[f64],
) -> SMatrix<f64, 6, N> {
    let cols: Vec<usize> = (0..N).filter(|j| columns & (1 << j) != 0).collect();
    assert_eq!(sigmas.len(), rows);
    assert!(cols.len() >= rows);
    let u = random_orthonormal(rng, rows, rows);
    let v = random_orthonormal(rng, cols.len(), rows);
    let s = DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(sigmas));
    let sel = &u * s * v.transpose();
    let mut jac = SMatrix::<f64, 6, N>::from_fn(|_, _| rng.random_range(-1.0..1.0));
    for i in 0..rows {
        for (k, &j) in cols.iter().enumerate() {
            jac[(i, j)] = sel[(i, k)];
        }
    }
    jac
}

/// Random bitmask over N joints with at least `min_count` bits set.
pub fn random_mask(rng: &mut impl Rng, n: usize, min_count: usize) -> u32 {
    loop {
        let mask = rng.random::<u32>() & ((1u32 << n) - 1);
        if mask.count_ones() as usize >= min_count {
            return mask;
        }
    }
}

/// Random unit vector times a magnitude.
pub fn random_vector3(rng: &mut impl Rng, magnitude: f64) -> Vector3<f64> {
    loop {
        let v = Vector3::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let n = v.norm();
        if n > 0.1 && n <= 1.0 {
            return v * (magnitude / n);
        }
    }
}

/// Random vector with a magnitude drawn uniformly in `range`.
pub fn random_request(rng: &mut impl Rng, range: std::ops::Range<f64>) -> Vector3<f64> {
    let magnitude = rng.random_range(range);
    random_vector3(rng, magnitude)
}
