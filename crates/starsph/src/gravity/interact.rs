//! The interaction loops shared by both solvers: a block of targets (up to a few hundred particles,
//! structure of arrays) against a list of sources, one source at a time in list order, the inner
//! loop running over the targets so that it vectorises without reordering any target's sum.
//!
//! Accumulated are a/G and φ/G: a_i/G += −m_j K_ij (x_i − x_j), φ_i/G += −m_j P_ij
//! (see [`super::softening`]); the caller multiplies by G at the end.

use super::softening::{pair_factors, Softening};

/// Targets of one block: positions, 1/h, and an identifier per target (its index in the
/// sources' numbering, so that the self-pair can be left out).
pub(crate) struct Targets<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub z: &'a [f64],
    pub h_inv: &'a [f64],
    pub id: &'a [u32],
}

/// Sources: positions, masses and 1/h (structure of arrays); source j has identifier
/// `first_id + j`.
pub(crate) struct Sources<'a> {
    pub x: &'a [f64],
    pub y: &'a [f64],
    pub z: &'a [f64],
    pub m: &'a [f64],
    pub h_inv: &'a [f64],
    pub first_id: u32,
}

impl Sources<'_> {
    /// The sources `start..end`.
    pub fn range(&self, start: usize, end: usize) -> Sources<'_> {
        Sources {
            x: &self.x[start..end],
            y: &self.y[start..end],
            z: &self.z[start..end],
            m: &self.m[start..end],
            h_inv: &self.h_inv[start..end],
            first_id: self.first_id + start as u32,
        }
    }
}

/// Per-target sums of a/G and φ/G.
#[derive(Default)]
pub(crate) struct Sums {
    pub ax: Vec<f64>,
    pub ay: Vec<f64>,
    pub az: Vec<f64>,
    pub pot: Vec<f64>,
}

impl Sums {
    /// Zeroes the sums for `n` targets.
    pub fn reset(&mut self, n: usize) {
        for v in [&mut self.ax, &mut self.ay, &mut self.az, &mut self.pot] {
            v.clear();
            v.resize(n, 0.0);
        }
    }
}

/// Multipole cells (monopole + traceless quadrupole about the centre of mass), structure of arrays.
#[derive(Default)]
pub(crate) struct Cells {
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    pub z: Vec<f64>,
    pub m: Vec<f64>,
    /// Q_xx, Q_xy, Q_xz, Q_yy, Q_yz, Q_zz with Q_ab = Σ m (3 d_a d_b − d² δ_ab).
    pub q: [Vec<f64>; 6],
}

impl Cells {
    pub fn clear(&mut self) {
        for v in [&mut self.x, &mut self.y, &mut self.z, &mut self.m] {
            v.clear();
        }
        for v in self.q.iter_mut() {
            v.clear();
        }
    }

    pub fn push(&mut self, com: [f64; 3], m: f64, q: &[f64; 6]) {
        self.x.push(com[0]);
        self.y.push(com[1]);
        self.z.push(com[2]);
        self.m.push(m);
        for (v, &c) in self.q.iter_mut().zip(q) {
            v.push(c);
        }
    }

    pub fn len(&self) -> usize {
        self.m.len()
    }
}

/// Softened, symmetrised pairs (K_ij = ½[K(r, h_i) + K(r, h_j)], same for P); the pair of a
/// target with itself (same identifier) adds nothing.
#[inline(never)]
pub(crate) fn near<S: Softening>(kernel: &S, t: &Targets, s: &Sources, sums: &mut Sums) {
    let n = t.x.len();
    let (tx, ty, tz, th, tid) = (&t.x[..n], &t.y[..n], &t.z[..n], &t.h_inv[..n], &t.id[..n]);
    let (ax, ay, az, pot) = (&mut sums.ax[..n], &mut sums.ay[..n], &mut sums.az[..n], &mut sums.pot[..n]);
    for j in 0..s.m.len() {
        let (xj, yj, zj, mj, hj) = (s.x[j], s.y[j], s.z[j], s.m[j], s.h_inv[j]);
        let id_j = s.first_id + j as u32;
        for i in 0..n {
            let dx = tx[i] - xj;
            let dy = ty[i] - yj;
            let dz = tz[i] - zj;
            let r2 = dx * dx + dy * dy + dz * dz;
            let r = r2.sqrt();
            let r_inv = 1.0 / r;
            let (k, p) = pair_factors(kernel, r, r_inv, th[i], hj);
            let mk = mj * k;
            let mp = if tid[i] == id_j { 0.0 } else { mj * p };
            ax[i] -= mk * dx;
            ay[i] -= mk * dy;
            az[i] -= mk * dz;
            pot[i] -= mp;
        }
    }
}

/// Newtonian point masses (every pair farther apart than both supports).
#[inline(never)]
pub(crate) fn far(t: &Targets, s: &Sources, sums: &mut Sums) {
    let n = t.x.len();
    let (tx, ty, tz) = (&t.x[..n], &t.y[..n], &t.z[..n]);
    let (ax, ay, az, pot) = (&mut sums.ax[..n], &mut sums.ay[..n], &mut sums.az[..n], &mut sums.pot[..n]);
    for j in 0..s.m.len() {
        let (xj, yj, zj, mj) = (s.x[j], s.y[j], s.z[j], s.m[j]);
        for i in 0..n {
            let dx = tx[i] - xj;
            let dy = ty[i] - yj;
            let dz = tz[i] - zj;
            let r2 = dx * dx + dy * dy + dz * dz;
            let r_inv = 1.0 / r2.sqrt();
            let mr_inv = mj * r_inv;
            let mk = mr_inv * r_inv * r_inv;
            ax[i] -= mk * dx;
            ay[i] -= mk * dy;
            az[i] -= mk * dz;
            pot[i] -= mr_inv;
        }
    }
}

/// Multipole cells, Newtonian: with d = x_i − com, r = |d|, the quadrupole expansion
/// φ/G = −M/r − ½ dᵀQd / r⁵ (the multipole expansion of the tree codes, Hernquist 1987, ApJS 64,
/// 715, §2; Q traceless, so there is no r² tr Q term) and a/G = −∇(φ/G) = −M d/r³ + Q d/r⁵ − (5/2) (dᵀQd) d/r⁷.
#[inline(never)]
pub(crate) fn cells(t: &Targets, c: &Cells, sums: &mut Sums) {
    let n = t.x.len();
    let (tx, ty, tz) = (&t.x[..n], &t.y[..n], &t.z[..n]);
    let (ax, ay, az, pot) = (&mut sums.ax[..n], &mut sums.ay[..n], &mut sums.az[..n], &mut sums.pot[..n]);
    for j in 0..c.len() {
        let (xj, yj, zj, mj) = (c.x[j], c.y[j], c.z[j], c.m[j]);
        let (qxx, qxy, qxz, qyy, qyz, qzz) = (c.q[0][j], c.q[1][j], c.q[2][j], c.q[3][j], c.q[4][j], c.q[5][j]);
        for i in 0..n {
            let dx = tx[i] - xj;
            let dy = ty[i] - yj;
            let dz = tz[i] - zj;
            let r2 = dx * dx + dy * dy + dz * dz;
            let r_inv = 1.0 / r2.sqrt();
            let r_inv2 = r_inv * r_inv;
            let r_inv3 = r_inv * r_inv2;
            let r_inv5 = r_inv3 * r_inv2;
            let qx = qxx * dx + qxy * dy + qxz * dz;
            let qy = qxy * dx + qyy * dy + qyz * dz;
            let qz = qxz * dx + qyz * dy + qzz * dz;
            let dqd = dx * qx + dy * qy + dz * qz;
            let radial = mj * r_inv3 + 2.5 * dqd * r_inv5 * r_inv2;
            ax[i] += qx * r_inv5 - radial * dx;
            ay[i] += qy * r_inv5 - radial * dy;
            az[i] += qz * r_inv5 - radial * dz;
            pot[i] -= mj * r_inv + 0.5 * dqd * r_inv5;
        }
    }
}
