//! The grad-h smoothing lengths and densities: h_i and ρ_i solved together, with the Ω_i and ζ_i
//! terms of the variational equations of motion (`hydro`, (G1)–(G2)).
//!
//! # Equations
//! Each particle's smoothing length is tied to its density (Springel & Hernquist 2002, eq. 5;
//! Price & Monaghan 2007, eq. 10; Price 2012, eq. 10),
//!
//! (R1) h_i = η (m_i / ρ_i)^{1/3},
//!
//! (R2) ρ_i = Σ_j m_j W(r_ij, h_i)   (the gather sum, i itself included),
//!
//! so that (4π/3) (support · η)³ is the mean neighbour number; η follows from N_N
//! ([`eta_for_neighbours`]). (R1)–(R2) are one equation in h_i,
//!
//! f(h) = Σ_j m_j W(r_ij, h) − m_i (η/h)³ = 0,   f'(h) = Σ_j m_j ∂W_ij/∂h + 3 m_i η³/h⁴,
//!
//! solved by Newton–Raphson with a bisection safeguard (Price & Monaghan 2007, §2.3; Price 2012,
//! §2.6): f < 0 for small h (only the self term is left, m_i w(0)/h³ < m_i η³/h³) and f > 0 for
//! large h, so each iterate narrows a bracket, and a Newton step leaving it is replaced by the
//! bracket's midpoint. With W = w(q)/h³, q = r/h,
//!
//! (R3) ∂W/∂h = −[3 w(q) + q w'(q)] / h⁴,
//!
//! (R4) Ω_i = 1 − (∂h_i/∂ρ_i) Σ_j m_j ∂W_ij(h_i)/∂h_i,   ∂h_i/∂ρ_i = −h_i/(3 ρ_i)
//!      (Springel & Hernquist 2002, eq. 8; Price 2012, eq. 29),
//!
//! and, for gravity softened by the same kernel and h (φ = −G m P(r, h), [`Softening`]),
//!
//! (R5) ζ_i = (∂h_i/∂ρ_i) Σ_{j≠i} m_j ∂φ_ij(h_i)/∂h_i = −(1/(3 ρ_i)) Σ_{j≠i} m_j [P(r_ij, h_i) −
//!      r_ij² K(r_ij, h_i)]   (Price & Monaghan 2007, eq. 26),
//!
//! where ∂P/∂h = (r² K − P)/h follows from P = p(q)/h and dP/dr = −r K (Gauss's law). The self
//! pair is left out of ζ as it is of the potential (`gravity`), so that the ζ terms are the
//! derivative of the same E_pot the diagnostics report. [`solve`] returns G ζ_i / 2, the factor
//! the forces use.
//!
//! # Implementation
//! The tree's leaves run in parallel; each particle gathers, once, the candidates within
//! [`LIST_GROWTH`] · support · h_start of it (h_start: the previous step's h), in tree order, and
//! iterates on that list; if its h must grow past the list, the list is gathered again 1.5 times
//! larger. The result depends on h_start only through where the iteration stops (within
//! [`TOLERANCE`]), never on the number of threads.
//!
//! Dependencies: [`error`](crate::error), [`kernel`](crate::kernel), [`tree`](crate::tree),
//! [`gravity::softening`](crate::gravity::softening).

use crate::error::{Error, Result};
use crate::gravity::Softening;
use crate::tree::{reserve_for, NeighbourCache, PairRule, Tree, TreeRange};

/// The iteration stops when a Newton step changes h by less than this fraction of h; the
/// convergence being quadratic, the h returned is then exact to about its square.
pub const TOLERANCE: f64 = 1e-7;

/// Iterations before [`solve`] gives up on a particle.
pub const MAX_ITERATIONS: usize = 100;

/// Each particle's candidate list holds the particles within this many times support · h_start.
pub const LIST_GROWTH: f64 = 1.15;

/// η of (R1) giving a mean of `neighbours` particles within support · h in a uniform medium:
/// (4π/3) (support · η)³ = N_N.
pub fn eta_for_neighbours(neighbours: usize, support: f64) -> f64 {
    (3.0 * neighbours as f64 / (4.0 * std::f64::consts::PI)).cbrt() / support
}

/// What [`solve`] writes, every slice of the tree's length in original order; entries from
/// `solved` on (halo particles) are left as they were, except `h` (kept).
#[derive(Debug)]
pub struct GradHOutput<'a> {
    /// On entry the starting h (> 0), on return the solution of (R1)–(R2).
    pub h: &'a mut [f64],
    /// ρ of (R2).
    pub density: &'a mut [f64],
    /// Ω of (R4).
    pub omega: &'a mut [f64],
    /// G ζ / 2 of (R5), or left empty (no gravity).
    pub gravity: &'a mut [f64],
    /// Particles within support · h, i itself included.
    pub count: &'a mut [u32],
}

/// Tree-order buffers of [`solve`], kept between calls.
#[derive(Clone, Debug, Default)]
pub struct GradHWorkspace {
    m: Vec<f64>,
    h0: Vec<f64>,
    h: Vec<f64>,
    rho: Vec<f64>,
    omega: Vec<f64>,
    zeta: Vec<f64>,
    count: Vec<u32>,
}

/// Per-task scratch of the leaf loop.
#[derive(Default)]
struct Scratch {
    cache: NeighbourCache,
    ranges: Vec<TreeRange>,
    /// The particle's list: distances and masses, tree order.
    r: Vec<f64>,
    m: Vec<f64>,
}

/// One particle's solution.
struct Solved {
    h: f64,
    rho: f64,
    omega: f64,
    zeta: f64,
    count: u32,
}

/// Solves (R1)–(R2) for the first `solved` particles of `tree` (original order; the others are
/// halo copies, filled by the caller), with masses `masses` (original order, every particle of
/// the tree), η = `eta`, and, with `gravitational_constant` = Some(G), the G ζ/2 of (R5).
///
/// # Errors
/// - [`Error::LengthMismatch`] for a slice not of the tree's length, or `solved` larger;
/// - [`Error::InvalidParticle`] naming `h` for a starting h not finite and > 0, or a particle
///   whose iteration does not converge in [`MAX_ITERATIONS`];
/// - [`Error::InvalidParameter`] naming `eta` unless it is finite and > 0.
#[allow(clippy::too_many_arguments)]
pub fn solve<K: Softening>(
    ws: &mut GradHWorkspace,
    kernel: &K,
    tree: &Tree,
    masses: &[f64],
    eta: f64,
    solved: usize,
    gravitational_constant: Option<f64>,
    out: GradHOutput,
) -> Result<()> {
    solve_within(
        ws,
        kernel,
        tree,
        masses,
        eta,
        solved,
        gravitational_constant,
        None,
        out,
    )
}

/// [`solve`] on a part of a larger set (a rank's particles and halo), whose box has the diagonal
/// `diameter` (`None`: the tree's own): a list reaching that far is the whole set, as in the
/// serial solve on the larger set.
///
/// # Errors
/// As [`solve`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn solve_within<K: Softening>(
    ws: &mut GradHWorkspace,
    kernel: &K,
    tree: &Tree,
    masses: &[f64],
    eta: f64,
    solved: usize,
    gravitational_constant: Option<f64>,
    diameter: Option<f64>,
    out: GradHOutput,
) -> Result<()> {
    let n = tree.len();
    let with_gravity = gravitational_constant.is_some();
    let mut lengths = vec![
        ("masses", masses.len()),
        ("smoothing_length", out.h.len()),
        ("density", out.density.len()),
        ("omega", out.omega.len()),
        ("count", out.count.len()),
    ];
    if with_gravity {
        lengths.push(("zeta", out.gravity.len()));
    }
    crate::error::check_lengths(n, &lengths)?;
    if solved > n {
        return Err(Error::LengthMismatch {
            what: "solved",
            found: solved,
            expected: n,
        });
    }
    if !(eta.is_finite() && eta > 0.0) {
        return Err(Error::InvalidParameter {
            name: "eta".into(),
            message: format!("{eta} given; η must be finite and > 0"),
        });
    }
    if let Some(i) = out.h[..solved]
        .iter()
        .position(|&h| !(h.is_finite() && h > 0.0))
    {
        return Err(Error::InvalidParticle {
            index: i,
            field: "h",
            value: out.h[i],
            reason: "the starting smoothing length must be finite and > 0",
        });
    }
    let order = tree.order();
    let support = kernel.support();
    for (dst, src) in [(&mut ws.m, masses), (&mut ws.h0, &*out.h)] {
        reserve_for(dst, n);
        dst.clear();
        dst.extend(order.iter().map(|&o| src[o as usize]));
    }
    for v in [&mut ws.h, &mut ws.rho, &mut ws.omega, &mut ws.zeta] {
        reserve_for(v, n);
        v.clear();
        v.resize(n, 0.0);
    }
    reserve_for(&mut ws.count, n);
    ws.count.clear();
    ws.count.resize(n, 0);
    let (x, y, z) = tree.coordinates();
    let m_t = &ws.m[..];
    let diameter = diameter.unwrap_or_else(|| crate::math::norm(&tree.bounds().extent()));
    // The first failure (tree index), reported after the loop.
    let failed = std::sync::atomic::AtomicUsize::new(usize::MAX);
    let h_start = &ws.h0[..];
    type Out<'s> = (
        (&'s mut [f64], &'s mut [f64]),
        (&'s mut [f64], (&'s mut [f64], &'s mut [u32])),
    );
    let outputs: Out = (
        (&mut ws.h[..], &mut ws.rho[..]),
        (&mut ws.omega[..], (&mut ws.zeta[..], &mut ws.count[..])),
    );
    tree.par_for_each_leaf(
        outputs,
        &|s: &mut Scratch, leaf, ((h_o, rho_o), (omega_o, (zeta_o, count_o))): Out| {
            let (start, end) = tree.leaf_range(leaf);
            let (start, end) = (start as usize, end as usize);
            let own = |t: usize| (order[t] as usize) < solved;
            let reach = (start..end)
                .filter(|&t| own(t))
                .map(|t| LIST_GROWTH * support * h_start[t])
                .fold(0.0f64, f64::max);
            if reach == 0.0 {
                return;
            }
            let listed = !tree.leaf_is_loose(leaf, reach)
                && tree.leaf_neighbours_within(leaf, reach, reach, &mut s.cache, &mut s.ranges);
            let leaf_ranges = if listed {
                Some(std::mem::take(&mut s.ranges))
            } else {
                None
            };
            for t in start..end {
                if !own(t) {
                    continue;
                }
                let mut radius = LIST_GROWTH * support * h_start[t];
                let result = loop {
                    let complete = radius >= diameter;
                    match &leaf_ranges {
                        Some(r) if radius <= reach => gather(s, r, x, y, z, m_t, t, radius),
                        _ => {
                            let rule =
                                PairRule::Radius(if complete { f64::INFINITY } else { radius });
                            tree.particle_neighbours(t, rule, &mut s.ranges);
                            let r = std::mem::take(&mut s.ranges);
                            gather(s, &r, x, y, z, m_t, t, radius);
                            s.ranges = r;
                        }
                    }
                    let limit = if complete {
                        f64::INFINITY
                    } else {
                        radius / support
                    };
                    match iterate(kernel, s, m_t[t], eta, h_start[t].min(limit), limit) {
                        Iteration::Done(h) => break Some(h),
                        Iteration::Grow => radius *= 1.5,
                        Iteration::Failed => break None,
                    }
                };
                let li = t - start;
                match result {
                    Some(h) => {
                        let r = finish(kernel, s, h, with_gravity);
                        h_o[li] = r.h;
                        rho_o[li] = r.rho;
                        omega_o[li] = r.omega;
                        zeta_o[li] = r.zeta;
                        count_o[li] = r.count;
                    }
                    None => {
                        failed.fetch_min(t, std::sync::atomic::Ordering::Relaxed);
                    }
                }
            }
            if let Some(r) = leaf_ranges {
                s.ranges = r;
            }
        },
    );
    let failed = failed.into_inner();
    if failed != usize::MAX {
        let index = order[failed] as usize;
        return Err(Error::InvalidParticle {
            index,
            field: "h",
            value: h_start[failed],
            reason: "the grad-h iteration for h and ρ did not converge",
        });
    }
    let g_half = 0.5 * gravitational_constant.unwrap_or(0.0);
    for (t, &o) in order.iter().enumerate() {
        let o = o as usize;
        if o >= solved {
            continue;
        }
        out.h[o] = ws.h[t];
        out.density[o] = ws.rho[t];
        out.omega[o] = ws.omega[t];
        out.count[o] = ws.count[t];
        if with_gravity {
            out.gravity[o] = g_half * ws.zeta[t];
        }
    }
    Ok(())
}

/// Loads into `s.r` (distances), `s.m` the candidates of `ranges` within `radius` of tree particle `t`
/// (itself included), in tree order.
#[allow(clippy::too_many_arguments)]
fn gather(
    s: &mut Scratch,
    ranges: &[TreeRange],
    x: &[f64],
    y: &[f64],
    z: &[f64],
    m: &[f64],
    t: usize,
    radius: f64,
) {
    s.r.clear();
    s.m.clear();
    let r2_max = radius * radius;
    let (xi, yi, zi) = (x[t], y[t], z[t]);
    for &(a, b) in ranges {
        for j in a as usize..b as usize {
            let (dx, dy, dz) = (xi - x[j], yi - y[j], zi - z[j]);
            let d2 = dx * dx + dy * dy + dz * dz;
            if d2 <= r2_max {
                s.r.push(d2.sqrt());
                s.m.push(m[j]);
            }
        }
    }
}

enum Iteration {
    /// The solution.
    Done(f64),
    /// h must exceed the list's reach.
    Grow,
    /// No convergence.
    Failed,
}

/// Lanes of the list sums in [`sums`]: independent partial sums the compiler can keep in vector
/// registers, combined in lane order (so the result does not depend on anything but the list).
const SUM_LANES: usize = 4;

/// Σ_j m_j W(r_j, h) and Σ_j m_j ∂W/∂h (R3) over the list.
#[inline]
fn sums<K: Softening>(kernel: &K, s: &Scratch, h: f64) -> (f64, f64) {
    let h_inv = 1.0 / h;
    let h_inv3 = h_inv * h_inv * h_inv;
    let h_inv4 = h_inv3 * h_inv;
    let (mut rho, mut drho) = ([0.0; SUM_LANES], [0.0; SUM_LANES]);
    let mut term = |l: usize, r: f64, m: f64| {
        let q = r * h_inv;
        let w = kernel.w_q(q);
        rho[l] += m * w;
        // (R3): ∂W/∂h = −[3 w(q) + q w'(q)]/h⁴.
        drho[l] -= m * (3.0 * w + q * kernel.dw_q(q));
    };
    let (r_chunks, m_chunks) = (s.r.chunks_exact(SUM_LANES), s.m.chunks_exact(SUM_LANES));
    let (r_rest, m_rest) = (r_chunks.remainder(), m_chunks.remainder());
    for (r, m) in r_chunks.zip(m_chunks) {
        for l in 0..SUM_LANES {
            term(l, r[l], m[l]);
        }
    }
    for (l, (&r, &m)) in r_rest.iter().zip(m_rest).enumerate() {
        term(l, r, m);
    }
    let combine = |v: [f64; SUM_LANES]| (v[0] + v[1]) + (v[2] + v[3]);
    (combine(rho) * h_inv3, combine(drho) * h_inv4)
}

/// Newton–Raphson with bisection on f(h) of the module docs, from `h` in (0, `limit`], the list
/// being complete up to h = `limit`.
fn iterate<K: Softening>(
    kernel: &K,
    s: &Scratch,
    m_i: f64,
    eta: f64,
    mut h: f64,
    limit: f64,
) -> Iteration {
    let eta3 = eta * eta * eta;
    // hi is an upper bound of the root once f(hi) > 0 was seen (`bracketed`); before, it is the
    // list's limit.
    let (mut lo, mut hi, mut bracketed) = (0.0f64, limit, false);
    for _ in 0..MAX_ITERATIONS {
        let (rho, drho) = sums(kernel, s, h);
        let target = m_i * eta3 / (h * h * h);
        let f = rho - target;
        let df = drho + 3.0 * target / h;
        if f == 0.0 {
            return Iteration::Done(h);
        }
        if f < 0.0 {
            if h >= limit {
                return Iteration::Grow;
            }
            lo = h;
        } else {
            hi = h;
            bracketed = true;
        }
        let newton = h - f / df;
        let (next, converging) = if df > 0.0 && newton > lo && newton < hi {
            (newton, true)
        } else if bracketed {
            (0.5 * (lo + hi), true)
        } else if hi.is_finite() {
            // Try the list's limit: f < 0 there means the list must grow.
            (hi, false)
        } else {
            (2.0 * h, false)
        };
        if converging && (next - h).abs() <= TOLERANCE * h {
            return Iteration::Done(next);
        }
        h = next;
    }
    Iteration::Failed
}

/// ρ, Ω, ζ and the count at the solution h (R2), (R4), (R5).
fn finish<K: Softening>(kernel: &K, s: &Scratch, h: f64, gravity: bool) -> Solved {
    let (rho, drho) = sums(kernel, s, h);
    // (R4): Ω = 1 + h/(3ρ) Σ m_j ∂W/∂h.
    let omega = 1.0 + h / (3.0 * rho) * drho;
    let support = kernel.support();
    let reach = support * h;
    let count = s.r.iter().filter(|&&r| r < reach).count() as u32;
    let zeta = if gravity {
        let h_inv = 1.0 / h;
        let mut sum = 0.0;
        for (&r, &m) in s.r.iter().zip(&s.m) {
            if r > 0.0 && r < reach {
                let (k, p) = kernel.factors(r, 1.0 / r, h_inv);
                sum += m * (p - r * r * k);
            }
        }
        // (R5): ζ = −(1/(3ρ)) Σ_{j≠i} m_j [P − r² K].
        -sum / (3.0 * rho)
    } else {
        0.0
    };
    Solved {
        h,
        rho,
        omega,
        zeta,
        count,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::{Kernel, WendlandC4, M4};
    use crate::setup::Xoshiro256PlusPlus;

    fn random_cloud(n: usize, seed: u64) -> (Vec<[f64; 3]>, Vec<f64>) {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let p: Vec<[f64; 3]> = (0..n)
            .map(|_| {
                // A centrally concentrated cloud: density varies by orders of magnitude.
                let r = rng.uniform_f64().powi(2);
                let a = [
                    rng.uniform_f64() - 0.5,
                    rng.uniform_f64() - 0.5,
                    rng.uniform_f64() - 0.5,
                ];
                let l = crate::math::norm(&a).max(1e-12);
                [a[0] / l * r, a[1] / l * r, a[2] / l * r]
            })
            .collect();
        let m = (0..n).map(|_| 0.5 + rng.uniform_f64()).collect();
        (p, m)
    }

    struct Solution {
        h: Vec<f64>,
        rho: Vec<f64>,
        omega: Vec<f64>,
        zeta: Vec<f64>,
        count: Vec<u32>,
    }

    fn run<K: Softening>(kernel: &K, p: &[[f64; 3]], m: &[f64], eta: f64, h0: f64) -> Solution {
        let n = p.len();
        let tree = Tree::build(p).unwrap();
        let mut s = Solution {
            h: vec![h0; n],
            rho: vec![0.0; n],
            omega: vec![0.0; n],
            zeta: vec![0.0; n],
            count: vec![0; n],
        };
        solve(
            &mut GradHWorkspace::default(),
            kernel,
            &tree,
            m,
            eta,
            n,
            Some(1.0),
            GradHOutput {
                h: &mut s.h,
                density: &mut s.rho,
                omega: &mut s.omega,
                gravity: &mut s.zeta,
                count: &mut s.count,
            },
        )
        .unwrap();
        s
    }

    #[test]
    fn eta_gives_the_mean_neighbour_number() {
        let eta = eta_for_neighbours(48, 2.0);
        assert!((4.0 / 3.0 * std::f64::consts::PI * (2.0 * eta).powi(3) - 48.0).abs() < 1e-12);
    }

    /// (R1)–(R5) against a brute-force evaluation over all particles, for two kernels and two
    /// starting h (far below and far above the solution): h = η (m/ρ)^{1/3} to the tolerance,
    /// ρ, Ω, ζ as the O(N²) sums at that h.
    #[test]
    fn solution_satisfies_the_equations_against_brute_force() {
        let (p, m) = random_cloud(600, 7);
        let eta = eta_for_neighbours(40, 2.0);
        for h0 in [0.01, 0.8] {
            for k in 0..2 {
                let s = if k == 0 {
                    run(&M4, &p, &m, eta, h0)
                } else {
                    run(&WendlandC4, &p, &m, eta, h0)
                };
                for i in 0..p.len() {
                    let h = s.h[i];
                    let (mut rho, mut drho, mut zeta, mut count) = (0.0, 0.0, 0.0, 0u32);
                    for j in 0..p.len() {
                        let r = crate::math::distance2(&p[i], &p[j]).sqrt();
                        let (w, dwh, kp) = if k == 0 {
                            let q = r / h;
                            (
                                M4.w(r, h),
                                -(3.0 * M4.w_q(q) + q * M4.dw_q(q)) / h.powi(4),
                                (M4.force_factor(r, h), M4.potential_factor(r, h)),
                            )
                        } else {
                            let q = r / h;
                            (
                                WendlandC4.w(r, h),
                                -(3.0 * WendlandC4.w_q(q) + q * WendlandC4.dw_q(q)) / h.powi(4),
                                (
                                    WendlandC4.force_factor(r, h),
                                    WendlandC4.potential_factor(r, h),
                                ),
                            )
                        };
                        rho += m[j] * w;
                        drho += m[j] * dwh;
                        if r < 2.0 * h {
                            count += 1;
                            if j != i {
                                zeta += m[j] * (kp.1 - r * r * kp.0);
                            }
                        }
                    }
                    let zeta = -zeta / (3.0 * rho);
                    let omega = 1.0 + h / (3.0 * rho) * drho;
                    let tol = 1e-12;
                    assert!((s.rho[i] - rho).abs() <= tol * rho, "ρ {i}");
                    assert!(
                        (h - eta * (m[i] / rho).cbrt()).abs() <= 1e-9 * h,
                        "h {i}: {h} vs {} (k {k}, h0 {h0}, n {count})",
                        eta * (m[i] / rho).cbrt()
                    );
                    assert!((s.omega[i] - omega).abs() <= 1e-10, "Ω {i}");
                    assert!(
                        (s.zeta[i] - 0.5 * zeta).abs() <= 1e-10 * zeta.abs(),
                        "ζ {i}"
                    );
                    assert_eq!(s.count[i], count, "count {i}");
                }
            }
        }
    }

    /// Ω of (R4) is dρ/dh along the solution curve in disguise: with ρ(h) the sum at h and the
    /// target ρ_h = m (η/h)³, Ω = (dρ_h/dh − dρ/dh)/(dρ_h/dh). Checked by central differences of
    /// the sums (an independent route to Ω).
    #[test]
    fn omega_matches_finite_differences() {
        let (p, m) = random_cloud(300, 3);
        let eta = eta_for_neighbours(48, 2.0);
        let s = run(&M4, &p, &m, eta, 0.2);
        for i in (0..p.len()).step_by(17) {
            let h = s.h[i];
            let rho_at = |hh: f64| -> f64 {
                (0..p.len())
                    .map(|j| m[j] * M4.w(crate::math::distance2(&p[i], &p[j]).sqrt(), hh))
                    .sum()
            };
            let dh = 1e-6 * h;
            let drho_dh = (rho_at(h + dh) - rho_at(h - dh)) / (2.0 * dh);
            let omega = 1.0 + h / (3.0 * s.rho[i]) * drho_dh;
            assert!(
                (omega - s.omega[i]).abs() < 1e-6,
                "{omega} vs {}",
                s.omega[i]
            );
        }
    }

    #[test]
    fn the_same_bits_for_any_thread_count_and_any_start_tolerance() {
        let (p, m) = random_cloud(2000, 11);
        let eta = eta_for_neighbours(48, 2.0);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap()
            .install(|| run(&M4, &p, &m, eta, 0.05));
        let many = rayon::ThreadPoolBuilder::new()
            .num_threads(4)
            .build()
            .unwrap()
            .install(|| run(&M4, &p, &m, eta, 0.05));
        assert_eq!(
            one.h.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            many.h.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        assert_eq!(
            one.zeta.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            many.zeta.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        // Another start converges to the same h within the tolerance.
        let other = run(&M4, &p, &m, eta, 0.5);
        for i in 0..p.len() {
            assert!((other.h[i] - one.h[i]).abs() <= 1e-8 * one.h[i]);
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let (p, m) = random_cloud(100, 5);
        let tree = Tree::build(&p).unwrap();
        let n = p.len();
        let (mut h, mut rho, mut om, mut z, mut c) = (
            vec![0.1; n],
            vec![0.0; n],
            vec![0.0; n],
            vec![0.0; n],
            vec![0u32; n],
        );
        h[7] = f64::NAN;
        let err = solve(
            &mut GradHWorkspace::default(),
            &M4,
            &tree,
            &m,
            1.2,
            n,
            None,
            GradHOutput {
                h: &mut h,
                density: &mut rho,
                omega: &mut om,
                gravity: &mut z,
                count: &mut c,
            },
        )
        .unwrap_err();
        assert!(matches!(
            err,
            Error::InvalidParticle {
                index: 7,
                field: "h",
                ..
            }
        ));
        h[7] = 0.1;
        let err = solve(
            &mut GradHWorkspace::default(),
            &M4,
            &tree,
            &m[..50],
            1.2,
            n,
            None,
            GradHOutput {
                h: &mut h,
                density: &mut rho,
                omega: &mut om,
                gravity: &mut z,
                count: &mut c,
            },
        )
        .unwrap_err();
        assert!(matches!(err, Error::LengthMismatch { what: "masses", .. }));
    }
}
