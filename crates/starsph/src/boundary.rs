//! Periodic boundaries by ghost (image) particles, in any subset of x, y, z.
//!
//! A box [lo, hi) is periodic along axis k when a particle leaving through one face re-enters
//! through the opposite one; the particle set is then one period of an infinite tiling, and every
//! SPH sum runs over all images x_j + n·L (n an integer vector, zero on open axes). Rather than teach
//! the tree to wrap distances, this module adds, once per step, a *ghost* for every image that can
//! lie within a distance `margin` of some real particle (ghost particles for SPH boundaries, as
//! reviewed by Price 2012; GADGET-2, Springel 2005, applies the same images inside its tree walk
//! instead). The existing tree, h solve and density then run unchanged on the extended set, real
//! particles first, ghosts after; only the real particles' results are kept. Later sums (the hydro
//! forces) use the same ghosts, with [`Ghosts::extend`] copying velocities and energies.
//!
//! ## Which ghosts
//! A real particle whose distance to a periodic face is below `margin` gets an image on the other
//! side: at x + L_k if x − lo_k < margin, at x − L_k if hi_k − x < margin (both when margin > L_k/2).
//! Near an edge or a corner the combinations along two or three axes are added as well, so a corner
//! particle has up to 7 ghosts (26 when the margin exceeds half of every edge).
//!
//! This is exactly enough: every image within `margin` of a real particle i is present. An image
//! with n_k = +1 on axis k is at distance ≥ x_j + L_k − x_i > x_j − lo_k (as x_i < hi_k), so it can
//! be within `margin` only if x_j − lo_k < margin, which is the rule above (likewise n_k = −1); an
//! image with |n_k| ≥ 2 is farther than L_k, hence farther than `margin`, which [`make_ghosts`]
//! requires to be < L_k. Images farther than `margin` are not needed when every real particle's
//! kernel support (and every pair of the symmetrised sum, `support · max(h_i, h_j)`) fits in
//! `margin`.
//!
//! With `margin` < L_k/2 along every periodic axis (the kernel support below half the box) a particle
//! meets at most one image of each other particle, and the sums equal minimum-image sums (Allen &
//! Tildesley 1987, §1.5), which is what the tests compare with. With L_k/2 ≤ margin < L_k a
//! particle can meet two images of one particle (on either side), and the ghosts then give the full
//! sum over images, which is the correct periodic sum but no longer a minimum-image one.
//!
//! ## Order
//! Ghosts are ordered by source index, then by shift: per axis the choices are 0, +L, −L (those that
//! apply), with x varying fastest, then y, then z; the all-zero shift is the particle itself and is
//! skipped. The order depends only on the positions, the box and the margin, so results stay
//! deterministic (`ARCHITECTURE.md`, Determinism).
//!
//! ## Density
//! [`periodic_density`] picks the margin (from the kernel support and h, or an estimate of the
//! (N_N + 1)-th neighbour distance), builds the ghosts and the tree on the extended set, solves h,
//! verifies that the margin holds every neighbour the h solve and the symmetric sum need (and
//! enlarges it once otherwise), and computes the gather-scatter density with each ghost carrying its
//! source's mass and h.
//!
//! Symbols: L_k = hi_k − lo_k the box edge along axis k; n an integer image vector; d_k the distance
//! to the k-th nearest particle (self included, d_1 = 0); N_N the neighbour number.
//!
//! References: Allen & Tildesley (1987), *Computer Simulation of Liquids*, §1.5 (periodic
//! boundaries, minimum image); Springel (2005, MNRAS 364, 1105), GADGET-2; Price (2012, J. Comput.
//! Phys. 231, 759), SPH and MHD review (boundary and ghost particles).
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`kernel`](crate::kernel),
//! [`tree`](crate::tree), [`smoothing`](crate::smoothing), [`density`](crate::density).

use crate::density::density;
use crate::error::{Error, Result};
use crate::halo::{Built, MarginStart, Neighbours};
use crate::kernel::Kernel;
use crate::math::norm2;
use crate::math::{Aabb, Vec3};

const AXES: [&str; 3] = ["x", "y", "z"];

/// Relative padding of a margin over the radius it must hold, so that an image exactly at that
/// radius is not lost to the rounding of `x ± L`.
const MARGIN_PAD: f64 = 1e-9;

/// The first margin of the exact-N_N solve, in units of the (N_N + 1)-th neighbour distance
/// expected at the mean number density.
const MARGIN_ESTIMATE_FACTOR: f64 = 1.5;

/// An axis-aligned box [lo, hi), periodic along the axes where `periodic` is set.
///
/// On open axes `lo` and `hi` only describe the box (its volume, for a density estimate); particles
/// may lie anywhere along them. A box with no periodic axis is an open boundary.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodicBox {
    /// Lower corner.
    pub lo: Vec3,
    /// Upper corner (exclusive on periodic axes).
    pub hi: Vec3,
    /// Which axes (x, y, z) are periodic.
    pub periodic: [bool; 3],
}

impl PeriodicBox {
    /// A box from its corners and periodic axes.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `box` when a corner is not finite or `hi ≤ lo` on some
    /// axis (open axes included).
    pub fn new(lo: Vec3, hi: Vec3, periodic: [bool; 3]) -> Result<Self> {
        for k in 0..3 {
            if !(lo[k].is_finite() && hi[k].is_finite()) {
                return Err(Error::InvalidParameter {
                    name: "box".into(),
                    message: format!("corners must be finite, got lo = {lo:?}, hi = {hi:?}"),
                });
            }
            let length = hi[k] - lo[k];
            if !(length > 0.0 && length.is_finite()) {
                return Err(Error::InvalidParameter {
                    name: "box".into(),
                    message: format!("edge along {} must be finite and > 0, got {length} (lo = {lo:?}, hi = {hi:?})", AXES[k]),
                });
            }
        }
        Ok(PeriodicBox { lo, hi, periodic })
    }

    /// A box from an [`Aabb`] (as the generators in [`setup`](crate::setup) take).
    ///
    /// # Errors
    /// As [`PeriodicBox::new`].
    pub fn from_aabb(bounds: &Aabb, periodic: [bool; 3]) -> Result<Self> {
        PeriodicBox::new(bounds.lo, bounds.hi, periodic)
    }

    /// Edge length L_k = hi_k − lo_k along `axis` (0, 1, 2 for x, y, z).
    #[inline]
    pub fn length(&self, axis: usize) -> f64 {
        self.hi[axis] - self.lo[axis]
    }

    /// True when some axis is periodic.
    pub fn any_periodic(&self) -> bool {
        self.periodic.iter().any(|&p| p)
    }

    /// The shortest periodic edge (∞ when no axis is periodic).
    pub fn shortest_periodic_length(&self) -> f64 {
        (0..3)
            .filter(|&k| self.periodic[k])
            .map(|k| self.length(k))
            .fold(f64::INFINITY, f64::min)
    }

    /// Moves `p` into [lo, hi) along every periodic axis by a whole number of periods; open axes and
    /// coordinates already inside are left untouched (bit for bit). A coordinate that rounds to hi
    /// after the shift is set to lo, its image. Non-finite coordinates are left as they are.
    pub fn wrap(&self, p: &mut Vec3) {
        for k in 0..3 {
            let x = p[k];
            if !self.periodic[k] || !x.is_finite() || (self.lo[k] <= x && x < self.hi[k]) {
                continue;
            }
            let y = self.lo[k] + (x - self.lo[k]).rem_euclid(self.length(k));
            p[k] = if y < self.hi[k] { y } else { self.lo[k] };
        }
    }

    /// The minimum image of a separation `d` (Allen & Tildesley 1987, §1.5): on each periodic axis
    /// `d_k − L_k · round(d_k / L_k)`, so that |d_k| ≤ L_k/2; open axes are unchanged.
    pub fn minimum_image(&self, d: Vec3) -> Vec3 {
        let mut out = d;
        for k in 0..3 {
            if self.periodic[k] {
                let l = self.length(k);
                out[k] = d[k] - l * (d[k] / l).round();
            }
        }
        out
    }

    /// Squared minimum-image distance between `a` and `b`.
    pub fn distance2(&self, a: &Vec3, b: &Vec3) -> f64 {
        let d = self.minimum_image([a[0] - b[0], a[1] - b[1], a[2] - b[2]]);
        norm2(&d)
    }

    /// Checks that every position is finite and inside [lo, hi) on the periodic axes.
    ///
    /// # Errors
    /// [`Error::InvalidParticle`] naming the first offending particle and coordinate.
    pub fn check_inside(&self, positions: &[Vec3]) -> Result<()> {
        for (i, p) in positions.iter().enumerate() {
            for k in 0..3 {
                if !p[k].is_finite() {
                    return Err(Error::InvalidParticle {
                        index: i,
                        field: AXES[k],
                        value: p[k],
                        reason: "not a finite number",
                    });
                }
                if self.periodic[k] && !(self.lo[k] <= p[k] && p[k] < self.hi[k]) {
                    return Err(Error::InvalidParticle {
                        index: i,
                        field: AXES[k],
                        value: p[k],
                        reason: "outside the periodic box [lo, hi) along this axis (wrap it first with PeriodicBox::wrap)",
                    });
                }
            }
        }
        Ok(())
    }
}

/// Ghost (image) particles: ghost g is a copy of real particle `source[g]` displaced by `shift[g]`,
/// a combination of ±L_k along periodic axes (0 on the others). Built by [`make_ghosts`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Ghosts {
    /// The real particle each ghost copies.
    pub source: Vec<u32>,
    /// The displacement of each ghost from its source.
    pub shift: Vec<Vec3>,
    /// Number of real particles the ghosts were built for.
    real: usize,
}

impl Ghosts {
    /// Number of ghosts.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// True when there are no ghosts.
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// Number of real particles the ghosts were built for.
    pub fn real_count(&self) -> usize {
        self.real
    }

    fn check_real<T>(&self, real: &[T], what: &'static str) -> Result<()> {
        if real.len() != self.real || self.shift.len() != self.source.len() {
            return Err(Error::LengthMismatch {
                what,
                found: real.len(),
                expected: self.real,
            });
        }
        Ok(())
    }

    fn source_value<T: Copy>(real: &[T], source: u32, what: &'static str) -> Result<T> {
        real.get(source as usize)
            .copied()
            .ok_or(Error::LengthMismatch {
                what,
                found: real.len(),
                expected: source as usize + 1,
            })
    }

    /// The extended positions: the real ones, then each ghost at `real[source] + shift`.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] when `real` does not have [`real_count`](Self::real_count) entries.
    pub fn extend_positions(&self, real: &[Vec3]) -> Result<Vec<Vec3>> {
        self.check_real(real, "positions")?;
        let mut out = Vec::with_capacity(real.len() + self.len());
        out.extend_from_slice(real);
        for (&s, d) in self.source.iter().zip(&self.shift) {
            let p = Self::source_value(real, s, "positions")?;
            out.push([p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
        }
        Ok(out)
    }

    /// An extended per-particle array: the real values, then each ghost's source value (mass,
    /// smoothing length, velocity, ...).
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] when `real` does not have [`real_count`](Self::real_count) entries.
    pub fn extend<T: Copy>(&self, real: &[T]) -> Result<Vec<T>> {
        self.check_real(real, "per-particle values")?;
        let mut out = Vec::with_capacity(real.len() + self.len());
        out.extend_from_slice(real);
        for &s in &self.source {
            out.push(Self::source_value(real, s, "per-particle values")?);
        }
        Ok(out)
    }
}

/// The ghosts of `positions` in `bx` for a neighbour radius `margin` (see the module docs): every
/// image within `margin` of a real particle, ordered by source, then shift.
///
/// # Errors
/// - [`Error::InvalidParameter`] naming `margin` when it is not finite or < 0;
/// - [`Error::InvalidParameter`] naming `box` when `margin ≥ L_k` on a periodic axis: the box is not
///   larger than the kernel support, so one layer of images cannot hold every neighbour;
/// - [`Error::InvalidParticle`] for a non-finite position or one outside [lo, hi) on a periodic axis
///   (wrap positions with [`PeriodicBox::wrap`] first);
/// - [`Error::InvalidParameter`] naming `particles` when there are more than `u32::MAX`.
pub fn make_ghosts(positions: &[Vec3], bx: &PeriodicBox, margin: f64) -> Result<Ghosts> {
    let mut ghosts = Ghosts {
        source: Vec::new(),
        shift: Vec::new(),
        real: positions.len(),
    };
    ghosts_into(positions, bx, margin, &mut ghosts.source, &mut ghosts.shift)?;
    Ok(ghosts)
}

/// [`make_ghosts`] into reused buffers: `source` and `shift` are cleared and filled.
pub(crate) fn ghosts_into(
    positions: &[Vec3],
    bx: &PeriodicBox,
    margin: f64,
    source: &mut Vec<u32>,
    shift: &mut Vec<Vec3>,
) -> Result<()> {
    source.clear();
    shift.clear();
    if !(margin.is_finite() && margin >= 0.0) {
        return Err(Error::InvalidParameter {
            name: "margin".into(),
            message: format!("must be finite and ≥ 0, got {margin}"),
        });
    }
    for k in 0..3 {
        if bx.periodic[k] && margin >= bx.length(k) {
            return Err(Error::InvalidParameter {
                name: "box".into(),
                message: format!(
                    "the periodic edge along {} (L = {}) is not larger than the neighbour radius {margin} (the kernel support, \
                     2h for M4): one layer of periodic images cannot hold every neighbour; use a larger box or a smaller h",
                    AXES[k],
                    bx.length(k)
                ),
            });
        }
    }
    if u32::try_from(positions.len()).is_err() {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: format!(
                "{} particles are more than ghosts can index (at most {})",
                positions.len(),
                u32::MAX
            ),
        });
    }
    bx.check_inside(positions)?;
    if !bx.any_periodic() {
        return Ok(());
    }
    let lengths: Vec3 = std::array::from_fn(|k| bx.length(k));
    for (i, p) in positions.iter().enumerate() {
        // Per axis the shifts that apply, in the order 0, +L, −L.
        let mut options = [[0.0f64; 3]; 3];
        let mut count = [1usize; 3];
        for k in 0..3 {
            if !bx.periodic[k] {
                continue;
            }
            if p[k] - bx.lo[k] < margin {
                options[k][count[k]] = lengths[k];
                count[k] += 1;
            }
            if bx.hi[k] - p[k] < margin {
                options[k][count[k]] = -lengths[k];
                count[k] += 1;
            }
        }
        if count == [1, 1, 1] {
            continue;
        }
        for iz in 0..count[2] {
            for iy in 0..count[1] {
                for ix in 0..count[0] {
                    if ix == 0 && iy == 0 && iz == 0 {
                        continue;
                    }
                    // `i` fits in u32: checked above.
                    source.push(i as u32);
                    shift.push([options[0][ix], options[1][iy], options[2][iz]]);
                }
            }
        }
    }
    Ok(())
}

/// How [`periodic_density`] gets the smoothing lengths.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Smoothing {
    /// Keep the smoothing lengths given.
    Fixed,
    /// Solve the exact smoothing lengths for this neighbour number N_N (see
    /// [`smoothing`](crate::smoothing)), counting periodic images.
    Neighbours(usize),
}

/// What [`periodic_density`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PeriodicSummary {
    /// The margin of the last ghost set: every image within this distance of a real particle was
    /// present.
    pub margin: f64,
    /// Ghosts in the last ghost set.
    pub ghosts: usize,
    /// Ghost sets built (1, or 2 when the first margin was too small for the h solve).
    pub rounds: usize,
}

/// The gather-scatter density (Faber 2003, eq. 4, as [`density::density`](crate::density::density))
/// of particles in a periodic box, with the gather counts N_i; with [`Smoothing::Neighbours`] also
/// the exact smoothing lengths counting periodic images. All arrays are in the caller's order and
/// hold only the real particles: `smoothing_length` is read with [`Smoothing::Fixed`] and written
/// otherwise.
///
/// Steps:
/// 1. The margin. Fixed h: `support · max h` (padded by 10⁻⁹ relative). Exact N_N: 1.5 times the
///    (N_N + 1)-th neighbour distance at the mean number density n, `(3 (N_N + 1) / (4π n))^{1/3}`
///    (n from the box volume, with the particles' extent on open axes), at most half the shortest
///    periodic edge.
/// 2. Ghosts ([`make_ghosts`]) and the tree on the extended set (real particles first).
/// 3. Exact N_N only: [`exact_smoothing_lengths`](crate::smoothing::exact_smoothing_lengths) on the extended tree, then each ghost takes its
///    source's h. A real particle's h is exact when its N_N + 1 nearest images are all present,
///    which holds when d_{N+1} ≤ margin (every image within the margin is present, and the extended
///    set can only overestimate distances). Since `support · h = ½ (d_N + d_{N+1})`, d_{N+1} ≤
///    `2 support h`; particles farther than that from every periodic face, or with `2 support h ≤
///    margin`, pass at once, the others have d_{N+1} measured by a nearest-neighbour query. If some
///    d_{N+1} exceeds the margin the margin is set to the largest (padded) and everything is redone.
///    One redo suffices: the distances measured on a subset of images bound the true ones from
///    above, so the new margin covers the true d_{N+1}, and h can only shrink.
/// 4. The symmetric sum needs every pair with r_ij < `support · max(h_i, h_j)`, so the margin must
///    be at least `support · max h` over the real particles; step 3 enlarges it to that as well.
/// 5. [`density::density`](crate::density::density) on the extended set with extended masses and
///    h (each ghost carries its source's h, so that both halves of every pair are right), keeping
///    the real particles' values.
///
/// Deterministic and independent of the number of threads, as the steps it calls.
///
/// # Errors
/// - [`Error::LengthMismatch`] for arrays of different lengths;
/// - [`Error::InvalidParticle`] for a position outside the box or not finite (see [`make_ghosts`]),
///   a mass not finite and > 0, or (fixed h) an h not finite and > 0;
/// - [`Error::InvalidParameter`] naming `box` when the needed margin is not smaller than a periodic
///   edge (the box is not larger than the kernel support);
/// - [`Error::InvalidParameter`] / [`Error::TooFewParticles`] for an unusable N_N (as
///   [`check_neighbour_number`](crate::smoothing::check_neighbour_number)).
#[allow(clippy::too_many_arguments)]
pub fn periodic_density<K: Kernel>(
    kernel: &K,
    bx: &PeriodicBox,
    smoothing: Smoothing,
    positions: &[Vec3],
    masses: &[f64],
    smoothing_length: &mut [f64],
    density_out: &mut [f64],
    neighbour_count: &mut [u32],
) -> Result<PeriodicSummary> {
    let n = positions.len();
    crate::error::check_lengths(
        n,
        &[
            ("masses", masses.len()),
            ("smoothing_length", smoothing_length.len()),
            ("density", density_out.len()),
            ("neighbour_count", neighbour_count.len()),
        ],
    )?;
    bx.check_inside(positions)?;
    if let Some(i) = masses.iter().position(|&m| !(m.is_finite() && m > 0.0)) {
        return Err(Error::InvalidParticle {
            index: i,
            field: "m",
            value: masses[i],
            reason: "mass must be finite and > 0",
        });
    }
    let support = kernel.support();
    let mut neighbours = Neighbours::default();
    let mut h = smoothing_length.to_vec();
    let Built {
        halo,
        tree,
        summary,
    } = neighbours.build(
        Some(bx),
        positions,
        smoothing,
        MarginStart::MeanDensity,
        false,
        support,
        &mut h,
    )?;
    smoothing_length.copy_from_slice(&h[..n]);
    let mut masses_ext = Vec::new();
    halo.extend_into(masses, &mut masses_ext)?;
    let total = halo.total();
    let mut rho = vec![0.0; total];
    let mut counts = vec![0u32; total];
    density(kernel, tree, &masses_ext, &h, &mut rho, &mut counts)?;
    density_out.copy_from_slice(&rho[..n]);
    neighbour_count.copy_from_slice(&counts[..n]);
    Ok(PeriodicSummary {
        margin: summary.margin,
        ghosts: summary.halo,
        rounds: summary.rounds,
    })
}

/// `r` padded by [`MARGIN_PAD`].
pub(crate) fn padded(r: f64) -> f64 {
    r * (1.0 + MARGIN_PAD)
}

/// [`MARGIN_ESTIMATE_FACTOR`] times the (N_N + 1)-th neighbour distance at the mean number density,
/// `(3 (N_N + 1) / (4π n))^{1/3}`; the volume uses the box edges on periodic axes and the particles'
/// extent on open ones. Half the shortest periodic edge when that volume is degenerate.
pub(crate) fn first_margin(bx: &PeriodicBox, positions: &[Vec3], neighbours: usize) -> f64 {
    let mut extent = Aabb::EMPTY;
    for p in positions {
        extent.grow(p);
    }
    first_margin_of(bx, &extent, positions.len(), neighbours)
}

/// [`first_margin`] of `count` particles whose box is `extent`.
pub(crate) fn first_margin_of(
    bx: &PeriodicBox,
    extent: &Aabb,
    count: usize,
    neighbours: usize,
) -> f64 {
    let e = extent.extent();
    let volume: f64 = (0..3)
        .map(|k| if bx.periodic[k] { bx.length(k) } else { e[k] })
        .product();
    let number_density = count as f64 / volume;
    let d = (3.0 * (neighbours + 1) as f64 / (4.0 * std::f64::consts::PI * number_density)).cbrt();
    let margin = MARGIN_ESTIMATE_FACTOR * d;
    if margin.is_finite() && margin > 0.0 {
        margin
    } else {
        0.5 * bx.shortest_periodic_length()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(periodic: [bool; 3]) -> PeriodicBox {
        PeriodicBox::new([0.0; 3], [1.0; 3], periodic).unwrap()
    }

    #[test]
    fn bad_boxes_are_rejected_naming_box() {
        for (lo, hi) in [
            ([0.0; 3], [1.0, 0.0, 1.0]),
            ([0.0; 3], [1.0, -1.0, 1.0]),
            ([f64::NAN, 0.0, 0.0], [1.0; 3]),
            ([0.0; 3], [1.0, 1.0, f64::INFINITY]),
        ] {
            match PeriodicBox::new(lo, hi, [true; 3]) {
                Err(Error::InvalidParameter { name, .. }) => assert_eq!(name, "box"),
                other => panic!("{lo:?} {hi:?}: {other:?}"),
            }
        }
    }

    #[test]
    fn wrap_moves_into_the_box_and_keeps_inside_points() {
        let bx = PeriodicBox::new([-1.0, 0.0, 2.0], [1.0, 3.0, 2.5], [true, true, false]).unwrap();
        let mut p = [3.5, -0.5, 7.0];
        bx.wrap(&mut p);
        assert_eq!(p, [-0.5, 2.5, 7.0]);
        // Exactly on hi is the image of lo.
        let mut q = [1.0, 3.0, 0.0];
        bx.wrap(&mut q);
        assert_eq!(q, [-1.0, 0.0, 0.0]);
        // A tiny negative offset rounds to hi after the shift and must come back as lo.
        let mut r = [-1.0 - 1e-300, 0.1, 0.0];
        bx.wrap(&mut r);
        assert!(r[0] >= -1.0 && r[0] < 1.0, "{r:?}");
        let inside = [0.123456789, 2.999999, 9.0];
        let mut s = inside;
        bx.wrap(&mut s);
        assert_eq!(s, inside);
    }

    #[test]
    fn minimum_image_is_at_most_half_a_period() {
        let bx = PeriodicBox::new([0.0; 3], [2.0, 4.0, 1.0], [true, true, false]).unwrap();
        assert_eq!(bx.minimum_image([1.5, -3.0, 0.9]), [-0.5, 1.0, 0.9]);
        assert_eq!(bx.minimum_image([0.25, 0.5, -5.0]), [0.25, 0.5, -5.0]);
        assert!((bx.distance2(&[0.1, 0.1, 0.0], &[1.9, 3.9, 0.0]) - 0.08).abs() < 1e-15);
    }

    #[test]
    fn ghost_counts_faces_edges_corners() {
        let bx = unit([true; 3]);
        // Interior, face, edge, corner; margin 0.2.
        let p = [
            [0.5, 0.5, 0.5],
            [0.1, 0.5, 0.5],
            [0.1, 0.95, 0.5],
            [0.05, 0.05, 0.99],
        ];
        let g = make_ghosts(&p, &bx, 0.2).unwrap();
        let count = |i: u32| g.source.iter().filter(|&&s| s == i).count();
        assert_eq!([count(0), count(1), count(2), count(3)], [0, 1, 3, 7]);
        assert_eq!(g.len(), 11);
        // Order: by source, then x fastest with per-axis order 0, +L, −L.
        assert_eq!(g.source, vec![1, 2, 2, 2, 3, 3, 3, 3, 3, 3, 3]);
        assert_eq!(
            g.shift[1..4],
            [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [1.0, -1.0, 0.0]]
        );
        assert_eq!(g.shift[4], [1.0, 0.0, 0.0]);
        assert_eq!(g.shift[10], [1.0, 1.0, -1.0]);
        // A margin above half the box gives images on both sides: 3³ − 1 = 26 for the centre.
        let g = make_ghosts(&p[..1], &bx, 0.6).unwrap();
        assert_eq!(g.len(), 26);
        // Only periodic axes get ghosts.
        let g = make_ghosts(&p, &unit([false, true, false]), 0.2).unwrap();
        assert_eq!(g.source, vec![2, 3]);
        assert_eq!(g.shift, vec![[0.0, -1.0, 0.0], [0.0, 1.0, 0.0]]);
        assert!(make_ghosts(&p, &unit([false; 3]), 0.2).unwrap().is_empty());
    }

    #[test]
    fn every_image_within_the_margin_is_present() {
        // Brute force over all 27 images of a random set: those within `margin` of some real
        // particle must be exactly the ghosts that are within `margin` of one (the others are extra
        // but harmless), and none may be missing.
        let bx = PeriodicBox::new([-0.5, 0.0, 1.0], [0.5, 2.0, 1.7], [true, true, true]).unwrap();
        let mut rng = crate::setup::random::Xoshiro256PlusPlus::seed_from_u64(5);
        let p: Vec<Vec3> = (0..300)
            .map(|_| std::array::from_fn(|k| bx.lo[k] + rng.uniform_f64() * bx.length(k)))
            .collect();
        for margin in [0.1, 0.4, 0.69] {
            let g = make_ghosts(&p, &bx, margin).unwrap();
            let ext = g.extend_positions(&p).unwrap();
            let present: std::collections::HashSet<[u64; 3]> =
                ext.iter().map(|q| q.map(f64::to_bits)).collect();
            for j in 0..p.len() {
                for n in 0..27 {
                    let m = [n % 3, (n / 3) % 3, n / 9].map(|c| c as f64 - 1.0);
                    if m == [0.0; 3] {
                        continue;
                    }
                    let img: Vec3 = std::array::from_fn(|k| p[j][k] + m[k] * bx.length(k));
                    let near = p
                        .iter()
                        .any(|q| crate::math::distance2(q, &img) < margin * margin);
                    if near {
                        // The ghost's shift adds exactly ±L or 0, as here.
                        assert!(
                            present.contains(&img.map(f64::to_bits)),
                            "margin {margin}: image {m:?} of {j} missing"
                        );
                    }
                }
            }
        }
    }

    #[test]
    fn extend_copies_the_source_values() {
        let bx = unit([true, false, false]);
        let p = [[0.05, 0.0, 0.0], [0.5, 0.0, 0.0], [0.97, 3.0, 0.0]];
        let g = make_ghosts(&p, &bx, 0.1).unwrap();
        assert_eq!(
            g.extend_positions(&p).unwrap(),
            vec![p[0], p[1], p[2], [1.05, 0.0, 0.0], [0.97 - 1.0, 3.0, 0.0]]
        );
        assert_eq!(g.extend(&[10, 20, 30]).unwrap(), vec![10, 20, 30, 10, 30]);
        assert!(matches!(
            g.extend(&[1.0, 2.0]),
            Err(Error::LengthMismatch {
                found: 2,
                expected: 3,
                ..
            })
        ));
    }

    #[test]
    fn margin_not_smaller_than_the_box_is_rejected() {
        let bx = PeriodicBox::new([0.0; 3], [1.0, 0.5, 1.0], [true, true, true]).unwrap();
        match make_ghosts(&[[0.2, 0.2, 0.2]], &bx, 0.5) {
            Err(Error::InvalidParameter { name, message }) => {
                assert_eq!(name, "box");
                assert!(
                    message.contains("along y") && message.contains("not larger"),
                    "{message}"
                );
            }
            other => panic!("{other:?}"),
        }
        // The same margin is fine when y is open.
        let open_y = PeriodicBox {
            periodic: [true, false, true],
            ..bx
        };
        assert!(make_ghosts(&[[0.2, 0.2, 0.2]], &open_y, 0.5).is_ok());
        assert!(
            matches!(make_ghosts(&[[0.2; 3]], &bx, f64::NAN), Err(Error::InvalidParameter { ref name, .. }) if name == "margin")
        );
    }

    #[test]
    fn particles_outside_the_box_are_named() {
        let bx = unit([true, true, false]);
        let p = [[0.5; 3], [0.5, 0.5, 7.0], [0.5, 1.0, 0.5]];
        match make_ghosts(&p, &bx, 0.1) {
            Err(Error::InvalidParticle {
                index: 2,
                field: "y",
                value,
                ..
            }) => assert_eq!(value, 1.0),
            other => panic!("{other:?}"),
        }
        let q = [[0.5; 3], [f64::NAN, 0.5, 0.5]];
        assert!(matches!(
            make_ghosts(&q, &bx, 0.1),
            Err(Error::InvalidParticle {
                index: 1,
                field: "x",
                ..
            })
        ));
    }
}
