//! The interaction loops shared by both solvers: a block of targets (up to a few hundred particles,
//! structure of arrays) against a list of sources, one source at a time in list order, the inner
//! loop running over the targets so that it vectorises without reordering any target's sum.
//!
//! Accumulated are a/G and φ/G: a_i/G += −m_j K_ij (x_i − x_j), φ_i/G += −m_j P_ij
//! (see [`super::softening`]); the caller multiplies by G at the end.

use super::real::Real;
use super::softening::{pair_factors, Softening};
use crate::tree::TreeRange;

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
    let (ax, ay, az, pot) = (
        &mut sums.ax[..n],
        &mut sums.ay[..n],
        &mut sums.az[..n],
        &mut sums.pot[..n],
    );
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
    let (ax, ay, az, pot) = (
        &mut sums.ax[..n],
        &mut sums.ay[..n],
        &mut sums.az[..n],
        &mut sums.pot[..n],
    );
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
    let (ax, ay, az, pot) = (
        &mut sums.ax[..n],
        &mut sums.ay[..n],
        &mut sums.az[..n],
        &mut sums.pot[..n],
    );
    for j in 0..c.len() {
        let (xj, yj, zj, mj) = (c.x[j], c.y[j], c.z[j], c.m[j]);
        let (qxx, qxy, qxz, qyy, qyz, qzz) = (
            c.q[0][j], c.q[1][j], c.q[2][j], c.q[3][j], c.q[4][j], c.q[5][j],
        );
        let q = [qxx, qxy, qxz, qyy, qyz, qzz];
        for i in 0..n {
            let [gx, gy, gz, p] = quadrupole_cell(tx[i] - xj, ty[i] - yj, tz[i] - zj, mj, q);
            ax[i] += gx;
            ay[i] += gy;
            az[i] += gz;
            pot[i] -= p;
        }
    }
}

/// Sources per chunk of [`cells_f32`]: each chunk is summed in f32, then added to the f64 sums, so
/// that the f32 rounding of a sum grows with the chunk, not with the list (≤ 64 · 2⁻²⁴ ≈ 4·10⁻⁶
/// relative in the worst case, ~10⁻⁷ typically).
const F32_CHUNK: usize = 64;

/// Largest ratio of the farthest to the nearest cell distance that [`cells_f32`] accepts: then
/// (r/scale)⁻⁷ ≥ 10⁻³⁵ stays a normal f32 (≥ 1.2·10⁻³⁸).
pub(crate) const F32_RANGE: f64 = 1e5;

/// Lanes of the f32 loops: targets are padded to a multiple of this (one AVX-512 vector of f32),
/// so that every inner loop runs whole vectors, and the near field tests each source against
/// blocks of this many targets.
pub(crate) const LANES: usize = 16;

/// One block of [`LANES`] targets, scaled coordinates.
type Lane = [f32; LANES];

/// Multipole cells in single precision: the same formulas as [`cells`], on positions relative to
/// `centre` and divided by `scale` (so that every number stays far from the f32 range limits:
/// the caller takes `scale` ≤ the distance of every cell from every target, and uses [`cells`]
/// instead where the farthest cell is more than [`F32_RANGE`] `scale` away), with partial sums
/// added to the f64 sums every [`F32_CHUNK`] cells. Multipole terms are already approximations
/// at the 10⁻⁴–10⁻³ level for θ ~ 0.5, so f32 costs no accuracy that matters, and it doubles the
/// vector width and speeds up √ and ÷ several-fold. Deterministic like every loop here.
#[inline(never)]
pub(crate) fn cells_f32(
    t: &Targets,
    c: &Cells,
    centre: [f64; 3],
    scale: f64,
    sc: &mut F32Scratch,
    sums: &mut Sums,
) {
    let s_inv = 1.0 / scale;
    sc.load(t, centre, s_inv);
    // Physical a = ã m_scale / s², φ = φ̃ m_scale / s, with masses in units of the largest cell mass.
    let m_scale = c.m.iter().fold(0.0f64, |a, &b| a.max(b));
    if m_scale <= 0.0 {
        return;
    }
    let m_inv = 1.0 / m_scale;
    let q_scale = m_inv * s_inv * s_inv;
    let a_back = m_scale * s_inv * s_inv;
    let p_back = m_scale * s_inv;
    let cs = &mut sc.cells;
    cs.clear();
    for j in 0..c.len() {
        cs.push([
            ((c.x[j] - centre[0]) * s_inv) as f32,
            ((c.y[j] - centre[1]) * s_inv) as f32,
            ((c.z[j] - centre[2]) * s_inv) as f32,
            (c.m[j] * m_inv) as f32,
            (c.q[0][j] * q_scale) as f32,
            (c.q[1][j] * q_scale) as f32,
            (c.q[2][j] * q_scale) as f32,
            (c.q[3][j] * q_scale) as f32,
            (c.q[4][j] * q_scale) as f32,
            (c.q[5][j] * q_scale) as f32,
        ]);
    }
    for l in 0..sc.tx.len() {
        let mut acc = LaneSums::default();
        for chunk in sc.cells.chunks(F32_CHUNK) {
            for cell in chunk {
                cell_lane(&sc.tx[l], &sc.ty[l], &sc.tz[l], cell, &mut acc);
            }
            acc.flush(l, sc.n, a_back, p_back, sums);
        }
    }
}

/// One cell against one lane of targets ([`cells_f32`]).
#[inline(always)]
fn cell_lane(tx: &Lane, ty: &Lane, tz: &Lane, cell: &[f32; 10], acc: &mut LaneSums) {
    let [xj, yj, zj, mj, qxx, qxy, qxz, qyy, qyz, qzz] = *cell;
    let LaneSums {
        ax: bx,
        ay: by,
        az: bz,
        pot: bp,
    } = acc;
    let q = [qxx, qxy, qxz, qyy, qyz, qzz];
    for i in 0..LANES {
        let [gx, gy, gz, p] = quadrupole_cell(tx[i] - xj, ty[i] - yj, tz[i] - zj, mj, q);
        bx[i] += gx;
        by[i] += gy;
        bz[i] += gz;
        bp[i] -= p;
    }
}

/// One multipole cell (mass `m`, traceless quadrupole `q` = Q_xx, Q_xy, Q_xz, Q_yy, Q_yz, Q_zz)
/// seen from a target at d = (dx, dy, dz) from its centre of mass: returns a/G (three components,
/// to be added) and −φ/G (to be subtracted), in f64 or f32 with the same operations in the same
/// order. The quadrupole expansion of the tree codes (Hernquist 1987, ApJS 64, 715, §2; Q
/// traceless): φ/G = −M/r − ½ dᵀQd / r⁵, a/G = −∇(φ/G) = Q d/r⁵ − (M/r³ + (5/2) dᵀQd/r⁷) d.
#[inline(always)]
fn quadrupole_cell<R: Real>(dx: R, dy: R, dz: R, m: R, q: [R; 6]) -> [R; 4] {
    let [qxx, qxy, qxz, qyy, qyz, qzz] = q;
    let r2 = dx * dx + dy * dy + dz * dz;
    let r_inv = R::lit(1.0) / r2.sqrt();
    let r_inv2 = r_inv * r_inv;
    let r_inv3 = r_inv * r_inv2;
    let r_inv5 = r_inv3 * r_inv2;
    // Q d and dᵀQd.
    let qx = qxx * dx + qxy * dy + qxz * dz;
    let qy = qxy * dx + qyy * dy + qyz * dz;
    let qz = qxz * dx + qyz * dy + qzz * dz;
    let dqd = dx * qx + dy * qy + dz * qz;
    // Hernquist (1987) §2: the monopole and quadrupole terms of a and φ.
    let radial = m * r_inv3 + R::lit(2.5) * dqd * r_inv5 * r_inv2;
    [
        qx * r_inv5 - radial * dx,
        qy * r_inv5 - radial * dy,
        qz * r_inv5 - radial * dz,
        m * r_inv + R::lit(0.5) * dqd * r_inv5,
    ]
}

/// Scratch of the f32 loops: scaled targets padded to whole [`LANES`] (the padding repeats the
/// last target; its sums are dropped), per lane the box and largest support of its targets, and
/// the scaled sources of [`near_f32`] and [`cells_f32`].
#[derive(Default)]
pub(crate) struct F32Scratch {
    n: usize,
    th: Vec<Lane>,
    tx: Vec<Lane>,
    ty: Vec<Lane>,
    tz: Vec<Lane>,
    id: Vec<[u32; LANES]>,
    /// Per lane: lo x, y, z, hi x, y, z, and the largest support radius, scaled.
    lane_box: Vec<[f32; 7]>,
    sources: NearSources,
    /// Cells of [`cells_f32`]: x, y, z, m, Q_xx, Q_xy, Q_xz, Q_yy, Q_yz, Q_zz, scaled.
    cells: Vec<[f32; 10]>,
}

impl F32Scratch {
    fn load(&mut self, t: &Targets, centre: [f64; 3], s_inv: f64) {
        let n = t.x.len();
        self.n = n;
        let lanes = n.div_ceil(LANES);
        let pad = |i: usize| i.min(n - 1);
        for (v, (src, c)) in [&mut self.tx, &mut self.ty, &mut self.tz].into_iter().zip([
            (t.x, centre[0]),
            (t.y, centre[1]),
            (t.z, centre[2]),
        ]) {
            v.clear();
            v.extend(
                (0..lanes).map(|b| {
                    std::array::from_fn(|i| ((src[pad(b * LANES + i)] - c) * s_inv) as f32)
                }),
            );
        }
        self.id.clear();
        self.id.extend((0..lanes).map(|b| {
            std::array::from_fn(|i| {
                if b * LANES + i < n {
                    t.id[b * LANES + i]
                } else {
                    u32::MAX
                }
            })
        }));
    }

    /// Loads 1/h × `scale` of the targets and each lane's box and largest support × `support`.
    fn load_near(&mut self, t: &Targets, scale: f64, support: f32) {
        let n = self.n;
        let lanes = self.tx.len();
        self.th.clear();
        self.th.extend((0..lanes).map(|b| {
            std::array::from_fn(|i| (t.h_inv[(b * LANES + i).min(n - 1)] * scale) as f32)
        }));
        self.lane_box.clear();
        for b in 0..lanes {
            let (x, y, z, h) = (&self.tx[b], &self.ty[b], &self.tz[b], &self.th[b]);
            let lo = |v: &Lane| v.iter().fold(f32::INFINITY, |a, &b| a.min(b));
            let hi = |v: &Lane| v.iter().fold(f32::NEG_INFINITY, |a, &b| a.max(b));
            let h_inv_min = lo(h);
            self.lane_box.push([
                lo(x),
                lo(y),
                lo(z),
                hi(x),
                hi(y),
                hi(z),
                support / h_inv_min,
            ]);
        }
    }
}

/// [`near`] in single precision over the sources of `ranges`, on coordinates relative to
/// `centre` divided by `scale`, masses divided by `mass_scale` (1/h times `scale`), with partial
/// sums added to the f64 sums every [`F32_CHUNK`] sources. The caller checks that the scaled
/// quantities stay well inside the f32 range ([`near_f32_fits`]).
///
/// Each lane of targets is tested against each source: where the lane's box lies beyond
/// support · max(h_j, largest h of the lane) from the source, every pair of the lane is
/// Newtonian (module docs of [`super`]) and takes the plain m/r³ loop, which gives the same
/// value as the softened formula there (½(K + K) = K exactly); otherwise the softened loop. Most
/// near pairs are Newtonian: a group's near list reaches 2 max h beyond the whole group, a lane's
/// softened region only beyond its 16 targets. Per lane, the sources are first split into the two
/// lists (in list order, without branches), then each list is summed with the lane's sums held in
/// registers: a target's sum runs over its lane's Newtonian sources, then its softened ones.
/// Relative rounding ~10⁻⁷ per pair, far below the tree's truncation error; deterministic like
/// every loop here.
#[inline(never)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn near_f32<S: Softening>(
    kernel: &S,
    t: &Targets,
    s: &Sources,
    ranges: &[TreeRange],
    centre: [f64; 3],
    scale: f64,
    mass_scale: f64,
    sc: &mut F32Scratch,
    sums: &mut Sums,
) -> u64 {
    let s_inv = 1.0 / scale;
    let support = kernel.support() as f32;
    sc.load(t, centre, s_inv);
    sc.load_near(t, scale, support);
    let m_inv = 1.0 / mass_scale;
    let a_back = mass_scale * s_inv * s_inv;
    let p_back = mass_scale * s_inv;
    let src = &mut sc.sources;
    src.clear();
    for &(a, b) in ranges {
        for j in a as usize..b as usize {
            src.x.push(((s.x[j] - centre[0]) * s_inv) as f32);
            src.y.push(((s.y[j] - centre[1]) * s_inv) as f32);
            src.z.push(((s.z[j] - centre[2]) * s_inv) as f32);
            src.m.push((s.m[j] * m_inv) as f32);
            let hj = (s.h_inv[j] * scale) as f32;
            src.h_inv.push(hj);
            src.support.push(support / hj);
            src.id.push(s.first_id + j as u32);
        }
    }
    let ns = src.x.len();
    src.newtonian.resize(ns, 0);
    src.softened.resize(ns, 0);
    // Margin on the squared support: a lane is only taken as Newtonian when it is clearly so
    // (f32 rounding of the box distance is ~10⁻⁷; a softened pair beyond the support is exact).
    const MARGIN: f32 = 1.0 + 1e-4;
    let mut softened = 0u64;
    for l in 0..sc.tx.len() {
        let bb = sc.lane_box[l];
        let (mut n_newton, mut n_soft) = (0, 0);
        for j in 0..ns {
            let (xj, yj, zj) = (src.x[j], src.y[j], src.z[j]);
            let ddx = (bb[0] - xj).max(0.0).max(xj - bb[3]);
            let ddy = (bb[1] - yj).max(0.0).max(yj - bb[4]);
            let ddz = (bb[2] - zj).max(0.0).max(zj - bb[5]);
            let soft = bb[6].max(src.support[j]);
            let newton = ddx * ddx + ddy * ddy + ddz * ddz > soft * soft * MARGIN;
            src.newtonian[n_newton] = j as u32;
            src.softened[n_soft] = j as u32;
            n_newton += newton as usize;
            n_soft += !newton as usize;
        }
        softened += n_soft as u64;
        let (tx, ty, tz, th, tid) = (&sc.tx[l], &sc.ty[l], &sc.tz[l], &sc.th[l], &sc.id[l]);
        let mut acc = LaneSums::default();
        for chunk in src.newtonian[..n_newton].chunks(F32_CHUNK) {
            for &j in chunk {
                let j = j as usize;
                newton_lane(
                    tx,
                    ty,
                    tz,
                    [src.x[j], src.y[j], src.z[j]],
                    src.m[j],
                    &mut acc,
                );
            }
            acc.flush(l, sc.n, a_back, p_back, sums);
        }
        for chunk in src.softened[..n_soft].chunks(F32_CHUNK) {
            for &j in chunk {
                let j = j as usize;
                softened_lane(
                    kernel,
                    (tx, ty, tz, th, tid),
                    [src.x[j], src.y[j], src.z[j]],
                    src.m[j],
                    src.h_inv[j],
                    src.id[j],
                    &mut acc,
                );
            }
            acc.flush(l, sc.n, a_back, p_back, sums);
        }
    }
    softened * LANES as u64
}

/// The f32 sums of one lane of targets (a/G and φ/G, scaled).
#[derive(Default)]
struct LaneSums {
    ax: Lane,
    ay: Lane,
    az: Lane,
    pot: Lane,
}

impl LaneSums {
    /// Adds the sums, times `a_back` and `p_back`, to the f64 sums of lane `lane`'s real targets
    /// (of `n`), and zeroes them.
    #[inline(always)]
    fn flush(&mut self, lane: usize, n: usize, a_back: f64, p_back: f64, sums: &mut Sums) {
        let first = lane * LANES;
        for i in 0..LANES.min(n - first) {
            sums.ax[first + i] += a_back * self.ax[i] as f64;
            sums.ay[first + i] += a_back * self.ay[i] as f64;
            sums.az[first + i] += a_back * self.az[i] as f64;
            sums.pot[first + i] += p_back * self.pot[i] as f64;
        }
        *self = LaneSums::default();
    }
}

/// The near field's sources in scaled f32 ([`near_f32`]) and, per lane, their split.
#[derive(Default)]
pub(crate) struct NearSources {
    x: Vec<f32>,
    y: Vec<f32>,
    z: Vec<f32>,
    m: Vec<f32>,
    h_inv: Vec<f32>,
    support: Vec<f32>,
    id: Vec<u32>,
    newtonian: Vec<u32>,
    softened: Vec<u32>,
}

impl NearSources {
    fn clear(&mut self) {
        for v in [
            &mut self.x,
            &mut self.y,
            &mut self.z,
            &mut self.m,
            &mut self.h_inv,
            &mut self.support,
        ] {
            v.clear();
        }
        self.id.clear();
    }
}

/// One source against one lane of targets, every pair Newtonian ([`near_f32`]).
#[inline(always)]
fn newton_lane(tx: &Lane, ty: &Lane, tz: &Lane, xj: [f32; 3], mj: f32, acc: &mut LaneSums) {
    let LaneSums {
        ax: bx,
        ay: by,
        az: bz,
        pot: bp,
    } = acc;
    for i in 0..LANES {
        let dx = tx[i] - xj[0];
        let dy = ty[i] - xj[1];
        let dz = tz[i] - xj[2];
        let r2 = dx * dx + dy * dy + dz * dz;
        let r_inv = 1.0 / r2.sqrt();
        let mk = mj * (r_inv * r_inv * r_inv);
        bx[i] -= mk * dx;
        by[i] -= mk * dy;
        bz[i] -= mk * dz;
        bp[i] -= mj * r_inv;
    }
}

/// One source against one lane of targets, softened symmetrised pairs ([`near_f32`]).
#[inline(always)]
fn softened_lane<S: Softening>(
    kernel: &S,
    (tx, ty, tz, th, tid): (&Lane, &Lane, &Lane, &Lane, &[u32; LANES]),
    xj: [f32; 3],
    mj: f32,
    hj: f32,
    id_j: u32,
    acc: &mut LaneSums,
) {
    let LaneSums {
        ax: bx,
        ay: by,
        az: bz,
        pot: bp,
    } = acc;
    for i in 0..LANES {
        let dx = tx[i] - xj[0];
        let dy = ty[i] - xj[1];
        let dz = tz[i] - xj[2];
        let r2 = dx * dx + dy * dy + dz * dz;
        let r = r2.sqrt();
        let r_inv = 1.0 / r;
        let (k_i, p_i) = kernel.factors_f32(r, r_inv, th[i]);
        let (k_j, p_j) = kernel.factors_f32(r, r_inv, hj);
        let mk = mj * 0.5 * (k_i + k_j);
        let mp = if tid[i] == id_j {
            0.0
        } else {
            mj * 0.5 * (p_i + p_j)
        };
        bx[i] -= mk * dx;
        by[i] -= mk * dy;
        bz[i] -= mk * dz;
        bp[i] -= mp;
    }
}

/// Whether [`near_f32`] may run with these scales: the smallest scaled h and the largest scaled
/// distance and mass ratio keep K ~ (h/scale)⁻³, r⁻³ and the masses normal f32 numbers with room
/// to spare (|values| within 10^±25).
pub(crate) fn near_f32_fits(scale: f64, h_min: f64, extent: f64, mass_ratio: f64) -> bool {
    let h = h_min / scale;
    let d = extent / scale;
    h > 1e-8 && d < 1e8 && mass_ratio < 1e20 && scale.is_finite() && scale > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::M4;
    use crate::setup::random::Xoshiro256PlusPlus;

    /// The f32 near field with its per-lane split against the f64 loop over the same pairs: 61
    /// targets in a small cube (4 lanes, the last one padded), sources from inside it to 4
    /// supports away, h varying 2× (so that both Newtonian and softened lanes occur), and two of
    /// the sources being targets themselves (the self-pair adds nothing).
    #[test]
    fn near_f32_matches_the_f64_pairs() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
        let n_t = 61;
        let n = n_t + 900;
        let mut x = Vec::new();
        let mut y = Vec::new();
        let mut z = Vec::new();
        let mut h_inv = Vec::new();
        let mut m = Vec::new();
        for i in 0..n {
            let half = if i < n_t { 0.5 } else { 4.0 };
            x.push(half * (2.0 * rng.uniform_f64() - 1.0));
            y.push(half * (2.0 * rng.uniform_f64() - 1.0));
            z.push(half * (2.0 * rng.uniform_f64() - 1.0));
            h_inv.push(1.0 / (0.25 + 0.25 * rng.uniform_f64()));
            m.push(0.5 + rng.uniform_f64());
        }
        let id: Vec<u32> = (0..n_t as u32).collect();
        let t = Targets {
            x: &x[..n_t],
            y: &y[..n_t],
            z: &z[..n_t],
            h_inv: &h_inv[..n_t],
            id: &id,
        };
        let s = Sources {
            x: &x,
            y: &y,
            z: &z,
            m: &m,
            h_inv: &h_inv,
            first_id: 0,
        };
        // Sources: two targets, then the far ones, in two ranges.
        let ranges: Vec<TreeRange> = vec![(3, 5), (n_t as u32, n as u32)];
        let mut exact = Sums::default();
        exact.reset(n_t);
        for &(a, b) in &ranges {
            near(&M4, &t, &s.range(a as usize, b as usize), &mut exact);
        }
        let mut sums = Sums::default();
        sums.reset(n_t);
        let mut sc = F32Scratch::default();
        let softened = near_f32(&M4, &t, &s, &ranges, [0.0; 3], 1.0, 1.0, &mut sc, &mut sums);
        let pairs = 4 * LANES as u64 * crate::tree::ranges_len(&ranges) as u64;
        assert!(
            softened > 0 && softened < pairs / 2,
            "softened {softened} of {pairs} lane pairs"
        );
        for i in 0..n_t {
            let e = [exact.ax[i], exact.ay[i], exact.az[i]];
            let a = [sums.ax[i], sums.ay[i], sums.az[i]];
            let norm = (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt();
            let d = ((a[0] - e[0]).powi(2) + (a[1] - e[1]).powi(2) + (a[2] - e[2]).powi(2)).sqrt();
            assert!(d <= 1e-5 * norm, "target {i}: |Δa| {d:e} vs |a| {norm:e}");
            assert!(
                (sums.pot[i] - exact.pot[i]).abs() <= 1e-6 * exact.pot[i].abs(),
                "target {i}: φ {} vs {}",
                sums.pot[i],
                exact.pot[i]
            );
        }
    }
}
