//! Images of a particle set on a pixel grid: column density, slices and density-weighted
//! projections, with the M4 kernel of [`crate::kernel::M4`].
//!
//! # What is computed
//!
//! The particles are first seen along an axis ([`Axis`]) and turned by an angle about the image's
//! vertical axis ([`View`]): each particle gets image coordinates (a, b) and a depth d. Then, for a
//! grid of `nx × ny` pixels over a window `[xmin, xmax] × [ymin, ymax]` of the image plane
//! ([`Grid`]):
//!
//! - **Column density** Σ(a, b) = ∫ ρ dd = Σ_j m_j F(R_j/h_j)/h_j², where R_j is the distance in
//!   the image plane and F the line-of-sight integral of the kernel,
//!   F(R) = ∫ w(√(R² + s²)) ds (w the dimensionless M4 shape, W = w(r/h)/h³, so that
//!   ∫ F(R) 2πR dR = 1). Each pixel holds the **average of Σ over its area**, so that the sum of
//!   the pixels times the pixel area is the mass in the window, however small the particles.
//! - **Slices** through the plane d = z0: ρ(r) = Σ_j m_j W(|r − r_j|, h_j) and, for any other
//!   column A, the SPH interpolant Σ_j (m_j/ρ_j) A_j W(|r − r_j|, h_j), both at the pixel centres.
//! - **Density-weighted projections** of a column A: ∫ρA dd / ∫ρ dd, the ratio of two column
//!   images (Σ_j m_j A_j F̄_j over Σ_j m_j F̄_j, F̄ the pixel-averaged projected kernel as above);
//!   0 where no particle reaches the pixel.
//!
//! # The pixel-averaged projected kernel
//!
//! SPLASH (Price 2007, PASA 24, 159, §3 on rendering) evaluates the projected kernel, tabulated
//! once, at each pixel centre, and treats particles smaller than a pixel separately so that they
//! do not vanish between pixel centres. Petkova, Laibe & Bonnell (2018, J. Comput. Phys. 353, 300)
//! instead integrate the kernel exactly over each cell, which conserves the mass on the grid for
//! any particle size. This module uses the idea of the second paper for small particles and the
//! first for large ones:
//!
//! - F is tabulated once (on first use) by Gauss–Legendre quadrature along the line of sight,
//!   split where the line crosses r = h (where the M4 polynomial changes); the quadrature is
//!   accurate to rounding (|F(0) − 3/(2π)| < 10⁻¹⁴, tested). The table holds F on 4097 nodes
//!   uniform in q² over [0, 4] and is interpolated linearly: error < 5·10⁻⁷ F(0) (measured 4.3·10⁻⁷; tested against
//!   the quadrature itself).
//! - The 2D cumulative G(u, v) = ∫₀ᵘ∫₀ᵛ F(√(x² + y²)) dy dx (x, y in units of h) is tabulated on
//!   257 × 257 nodes over [0, 2]² (4 × 4 Gauss–Legendre points per cell of the F table's
//!   interpolant, summed), then scaled so that G(2, 2) = 1/4 exactly (the scale differed from 1
//!   by less than 10⁻⁷). G is odd in each argument and constant beyond 2.
//! - A particle with h < [`CUMULATIVE_BELOW`] × (the smaller pixel side) deposits into each pixel
//!   the exact integral of its projected kernel over the pixel, from four values of G at the
//!   pixel's corners (bilinear in the table). These telescope: the pixels of a particle add up to
//!   its mass inside the window, to rounding, however much smaller than a pixel the particle is
//!   (its whole mass then lands in the one to four pixels its support overlaps, by area).
//! - A larger particle is sampled at pixel centres with the F table, as SPLASH does. The pixel
//!   spans at most h/4 there, so the centre value differs from the pixel average by at most about
//!   (Δ/h)²/24 · |∇²F|/F ≲ 3·10⁻³ of the local value, and the sum over a particle's pixels, the
//!   midpoint rule of a smooth function with compact support, is its mass to within 10⁻³
//!   (tested with the particles of both kinds).
//!
//! # Determinism and parallelism
//!
//! The grid is split into bands of whole rows, one rayon task each. One pass over the particles
//! first lists, for each band, the particles whose support reaches its rows, in index order; a
//! band then visits its list and adds their terms to the band's own pixels (a sampled particle
//! only to the pixels of each row whose centres can lie within its support: the others would add
//! exact zeros). So each pixel adds the same terms in the same order whatever the number of
//! threads or bands, and the image has the same bits (tested with 1 and 3 threads, and against a
//! scan of every particle's whole bounding box).

use std::fmt;
use std::str::FromStr;
use std::sync::OnceLock;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::kernel::{Kernel, M4};
use crate::math::Vec3;
use crate::particles::Particles;

/// The most pixels (nx · ny) one image may have: 10⁸ (0.8 GB of f64 values).
pub const MAX_PIXELS: usize = 100_000_000;

/// A particle with a smoothing length below this many pixel sides (the smaller side) deposits the
/// exact pixel integrals of its projected kernel; a larger one is sampled at the pixel centres.
pub const CUMULATIVE_BELOW: f64 = 4.0;

/// Intervals of the F table (uniform in q² over [0, 4]).
const F_INTERVALS: usize = 4096;
/// 2⁵²: for an integer 0 ≤ k < 2⁵², the low bits of the f64 k + 2⁵² are k.
const TWO_POW_52: f64 = 4_503_599_627_370_496.0;
/// The bits of an F-table interval index (F_INTERVALS is a power of two).
const INDEX_MASK: u64 = F_INTERVALS as u64 - 1;
/// Intervals per side of the cumulative table G (uniform in u and v over [0, 2]).
const G_INTERVALS: usize = 256;

/// The axis the image looks along.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Axis {
    /// Along x: the image shows (y, z), depth x.
    X,
    /// Along y: the image shows (x, z), depth y.
    Y,
    /// Along z: the image shows (x, y), depth z.
    Z,
}

impl FromStr for Axis {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "x" => Ok(Axis::X),
            "y" => Ok(Axis::Y),
            "z" => Ok(Axis::Z),
            _ => Err(Error::InvalidParameter {
                name: "axis".to_string(),
                message: format!("`{s}` is not one of x, y, z"),
            }),
        }
    }
}

impl Axis {
    /// The names of the image's horizontal and vertical axes and of the depth.
    pub fn labels(self) -> [&'static str; 3] {
        match self {
            Axis::X => ["y", "z", "x"],
            Axis::Y => ["x", "z", "y"],
            Axis::Z => ["x", "y", "z"],
        }
    }
}

/// How the particles are seen: the axis along which they are projected, then a turn by `angle`
/// (radians) about the image's vertical axis, through the origin of the coordinates.
///
/// With (a, b, d) the coordinates of [`Axis`] (horizontal, vertical, depth), the image coordinates
/// are a' = a cos θ − d sin θ, b' = b and the depth d' = a sin θ + d cos θ.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// The axis seen along.
    pub axis: Axis,
    /// The angle of the turn about the vertical image axis, in radians.
    pub angle: f64,
}

impl View {
    /// Image coordinates (horizontal, vertical) and depth of the point `r`.
    pub fn project(&self, r: &Vec3) -> [f64; 3] {
        let (a, b, d) = match self.axis {
            Axis::X => (r[1], r[2], r[0]),
            Axis::Y => (r[0], r[2], r[1]),
            Axis::Z => (r[0], r[1], r[2]),
        };
        if self.angle == 0.0 {
            return [a, b, d];
        }
        let (s, c) = self.angle.sin_cos();
        [a * c - d * s, b, a * s + d * c]
    }
}

/// The quantity an image shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Quantity {
    /// Column density ∫ρ dz (projections only).
    Column,
    /// Density ρ: the particles' `rho` column, density-weighted in a projection; Σ m W in a slice.
    Density,
    /// Specific internal energy u.
    InternalEnergy,
    /// Velocity component vx (of the data's axes, not the image's).
    Vx,
    /// Velocity component vy.
    Vy,
    /// Velocity component vz.
    Vz,
    /// Speed |v|.
    Speed,
    /// Smoothing length h.
    SmoothingLength,
}

impl Quantity {
    /// Every quantity, in the order of [`Quantity::name`]'s list.
    pub const ALL: [Quantity; 8] = [
        Quantity::Column,
        Quantity::Density,
        Quantity::InternalEnergy,
        Quantity::Vx,
        Quantity::Vy,
        Quantity::Vz,
        Quantity::Speed,
        Quantity::SmoothingLength,
    ];

    /// The name on the command line: `column`, `rho`, `u`, `vx`, `vy`, `vz`, `speed`, `h`.
    pub fn name(self) -> &'static str {
        match self {
            Quantity::Column => "column",
            Quantity::Density => "rho",
            Quantity::InternalEnergy => "u",
            Quantity::Vx => "vx",
            Quantity::Vy => "vy",
            Quantity::Vz => "vz",
            Quantity::Speed => "speed",
            Quantity::SmoothingLength => "h",
        }
    }

    /// The value of the quantity for particle `i` (not defined for [`Quantity::Column`], which is
    /// not a particle column: 1 is returned).
    pub fn value(self, p: &Particles, i: usize) -> f64 {
        let v = &p.velocity[i];
        match self {
            Quantity::Column => 1.0,
            Quantity::Density => p.density[i],
            Quantity::InternalEnergy => p.internal_energy[i],
            Quantity::Vx => v[0],
            Quantity::Vy => v[1],
            Quantity::Vz => v[2],
            Quantity::Speed => (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt(),
            Quantity::SmoothingLength => p.smoothing_length[i],
        }
    }

    /// The field name of the particle column behind the quantity (for error messages).
    fn field(self) -> &'static str {
        match self {
            Quantity::Column | Quantity::Density => "rho",
            Quantity::InternalEnergy => "u",
            Quantity::Vx | Quantity::Speed => "vx",
            Quantity::Vy => "vy",
            Quantity::Vz => "vz",
            Quantity::SmoothingLength => "h",
        }
    }
}

impl FromStr for Quantity {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        Quantity::ALL
            .iter()
            .copied()
            .find(|q| q.name() == s)
            .ok_or_else(|| Error::InvalidParameter {
                name: "quantity".to_string(),
                message: format!(
                    "`{s}` is not one of {}",
                    Quantity::ALL.map(Quantity::name).join(", ")
                ),
            })
    }
}

impl fmt::Display for Quantity {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Projection through the whole depth, or a slice through the plane d' = `z0` (image depth).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    /// Integrated along the line of sight (column density, or density-weighted).
    Projection,
    /// The plane at depth `z0` (after the view's turn).
    Slice {
        /// Depth of the plane.
        z0: f64,
    },
}

/// A pixel grid over the window `[xmin, xmax] × [ymin, ymax]` of the image plane. Pixel (i, j),
/// 0 ≤ i < nx, 0 ≤ j < ny, covers `[xmin + i Δx, xmin + (i+1) Δx] × [ymin + j Δy, ymin + (j+1) Δy]`
/// with Δx = (xmax − xmin)/nx, Δy = (ymax − ymin)/ny; row j = 0 is at the bottom (ymin).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grid {
    /// Left edge.
    pub xmin: f64,
    /// Right edge.
    pub xmax: f64,
    /// Bottom edge.
    pub ymin: f64,
    /// Top edge.
    pub ymax: f64,
    /// Pixels across.
    pub nx: usize,
    /// Pixels up.
    pub ny: usize,
}

impl Grid {
    /// A grid, checked: finite limits with xmin < xmax and ymin < ymax (errors name `xlim` and
    /// `ylim`), at least one pixel each way and at most [`MAX_PIXELS`] in all (`pixels`).
    pub fn new(xlim: [f64; 2], ylim: [f64; 2], nx: usize, ny: usize) -> Result<Grid> {
        for (name, [lo, hi]) in [("xlim", xlim), ("ylim", ylim)] {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(Error::InvalidParameter {
                    name: name.to_string(),
                    message: format!(
                        "{},{}: the limits must be finite numbers A,B with A < B",
                        crate::error::shown(lo),
                        crate::error::shown(hi)
                    ),
                });
            }
        }
        if nx == 0 || ny == 0 {
            return Err(Error::InvalidParameter {
                name: "pixels".to_string(),
                message: format!("{nx} × {ny}: an image needs at least one pixel each way"),
            });
        }
        let within = matches!(nx.checked_mul(ny), Some(n) if n <= MAX_PIXELS);
        if !within {
            return Err(Error::Budget {
                name: "pixels".to_string(),
                value: format!("{nx}×{ny}"),
                message: format!("is more than the limit of {MAX_PIXELS} pixels in one image"),
            });
        }
        Ok(Grid {
            xmin: xlim[0],
            xmax: xlim[1],
            ymin: ylim[0],
            ymax: ylim[1],
            nx,
            ny,
        })
    }

    /// Pixel width Δx.
    pub fn dx(&self) -> f64 {
        (self.xmax - self.xmin) / self.nx as f64
    }

    /// Pixel height Δy.
    pub fn dy(&self) -> f64 {
        (self.ymax - self.ymin) / self.ny as f64
    }
}

/// A rendered image: `values[j * nx + i]` is pixel (i, j) of [`Grid`] (row 0 at the bottom).
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// The grid.
    pub grid: Grid,
    /// The pixel values, row by row from the bottom.
    pub values: Vec<f64>,
}

impl Image {
    /// The sum of the pixels times the pixel area: for a column density, the mass in the window.
    pub fn integral(&self) -> f64 {
        self.values.iter().sum::<f64>() * self.grid.dx() * self.grid.dy()
    }
}

/// The image window that holds every particle's whole support (a ± 2h, b ± 2h) in the view.
///
/// # Errors
/// [`Error::TooFewParticles`] for an empty set.
pub fn fit_window(p: &Particles, view: &View) -> Result<([f64; 2], [f64; 2])> {
    if p.is_empty() {
        return Err(Error::TooFewParticles {
            particles: 0,
            neighbours: 1,
            needed: 1,
        });
    }
    let mut x = [f64::INFINITY, f64::NEG_INFINITY];
    let mut y = x;
    for i in 0..p.len() {
        let [a, b, _] = view.project(&p.position[i]);
        let r = M4.support_radius(p.smoothing_length[i]);
        x = [x[0].min(a - r), x[1].max(a + r)];
        y = [y[0].min(b - r), y[1].max(b + r)];
    }
    Ok((x, y))
}

/// The densest particle: the largest `rho`, or, when no particle has ρ > 0 (a set whose density
/// was never computed), the largest m/h³; the first of equals.
///
/// # Errors
/// [`Error::TooFewParticles`] for an empty set.
pub fn densest_particle(p: &Particles) -> Result<usize> {
    if p.is_empty() {
        return Err(Error::TooFewParticles {
            particles: 0,
            neighbours: 1,
            needed: 1,
        });
    }
    let key = |i: usize| -> f64 {
        let h = p.smoothing_length[i];
        p.mass[i] / (h * h * h)
    };
    let by = |f: &dyn Fn(usize) -> f64| {
        let mut best = 0;
        for i in 1..p.len() {
            if f(i) > f(best) {
                best = i;
            }
        }
        best
    };
    if p.density.iter().any(|&r| r > 0.0) {
        Ok(by(&|i| p.density[i]))
    } else {
        Ok(by(&key))
    }
}

/// The line-of-sight integral F(q) of the M4 shape by quadrature (the reference for the table):
/// F(q) = 2 ∫₀^√(4−q²) w(√(q² + s²)) ds, split at s = √(1 − q²) for q < 1, each piece by 16
/// intervals of 8-point Gauss–Legendre.
pub fn projected_m4_quadrature(q: f64) -> f64 {
    let q2 = q * q;
    if q2 >= 4.0 {
        return 0.0;
    }
    let smax = (4.0 - q2).sqrt();
    let f = |s: f64| M4.w_q((q2 + s * s).sqrt());
    let mut total = 0.0;
    if q2 < 1.0 {
        let s1 = (1.0 - q2).sqrt();
        total += gauss_legendre(&f, 0.0, s1, 16);
        total += gauss_legendre(&f, s1, smax, 16);
    } else {
        total += gauss_legendre(&f, 0.0, smax, 16);
    }
    2.0 * total
}

/// Nodes and weights of the 8-point Gauss–Legendre rule on [−1, 1] (positive half), as
/// published (their last digits are below f64's resolution).
#[allow(clippy::excessive_precision)]
const GL8: [(f64, f64); 4] = [
    (0.183_434_642_495_649_8, 0.362_683_783_378_362_0),
    (0.525_532_409_916_329_0, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_5),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_3),
];

/// Nodes and weights of the 4-point Gauss–Legendre rule on [−1, 1], as published.
#[allow(clippy::excessive_precision)]
const GL4: [(f64, f64); 4] = [
    (-0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
    (-0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.339_981_043_584_856_3, 0.652_145_154_862_546_1),
    (0.861_136_311_594_052_6, 0.347_854_845_137_453_9),
];

/// ∫ₐᵇ f by `n` equal intervals of 8-point Gauss–Legendre.
fn gauss_legendre(f: &dyn Fn(f64) -> f64, a: f64, b: f64, n: usize) -> f64 {
    let step = (b - a) / n as f64;
    let mut sum = 0.0;
    for k in 0..n {
        let mid = a + (k as f64 + 0.5) * step;
        let half = 0.5 * step;
        for &(x, w) in &GL8 {
            sum += w * half * (f(mid - half * x) + f(mid + half * x));
        }
    }
    sum
}

/// The tabulated projected kernel: F on q² and the 2D cumulative G (see the module doc).
#[derive(Debug)]
pub struct ProjectedKernel {
    /// F at q² = 4k/F_INTERVALS, k = 0..=F_INTERVALS (the last is 0).
    f: Box<[f64; F_INTERVALS + 1]>,
    /// G at (u, v) = (2i/G_INTERVALS, 2j/G_INTERVALS), index i·(G_INTERVALS+1) + j.
    g: Vec<f64>,
}

static PROJECTED: OnceLock<ProjectedKernel> = OnceLock::new();

impl ProjectedKernel {
    /// The table, built once on first use.
    pub fn get() -> &'static ProjectedKernel {
        PROJECTED.get_or_init(ProjectedKernel::build)
    }

    fn build() -> ProjectedKernel {
        let mut f = Box::new([0.0; F_INTERVALS + 1]);
        for (k, v) in f.iter_mut().enumerate().take(F_INTERVALS) {
            *v = projected_m4_quadrature((4.0 * k as f64 / F_INTERVALS as f64).sqrt());
        }
        let mut table = ProjectedKernel { f, g: Vec::new() };
        let n = G_INTERVALS;
        let step = 2.0 / n as f64;
        // Cell integrals of F(√(x² + y²)) by 4 × 4 Gauss–Legendre points, then prefix sums.
        let mut cell = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                let (x0, y0) = (i as f64 * step, j as f64 * step);
                let mut s = 0.0;
                for &(px, wx) in &GL4 {
                    let x = x0 + 0.5 * step * (1.0 + px);
                    for &(py, wy) in &GL4 {
                        let y = y0 + 0.5 * step * (1.0 + py);
                        s += wx * wy * table.f_of_q2(x * x + y * y);
                    }
                }
                cell[i * n + j] = s * 0.25 * step * step;
            }
        }
        let m = n + 1;
        let mut g = vec![0.0; m * m];
        for i in 1..m {
            let mut row = 0.0;
            for j in 1..m {
                row += cell[(i - 1) * n + (j - 1)];
                g[i * m + j] = g[(i - 1) * m + j] + row;
            }
        }
        let scale = 0.25 / g[m * m - 1];
        for v in &mut g {
            *v *= scale;
        }
        table.g = g;
        table
    }

    /// F (dimensionless) at q² = R²/h², linear in the table; 0 from q² = 4 on.
    #[inline]
    pub fn f_of_q2(&self, q2: f64) -> f64 {
        if !(q2 < 4.0) {
            return 0.0;
        }
        self.f_of_q2_branchless(q2)
    }

    /// [`ProjectedKernel::f_of_q2`] for finite q² ≥ 0, without a branch (so that a loop of it
    /// vectorises): q² ≥ 4 lands on the last interval with fraction 1, whose upper node is 0, and
    /// gives a + 1·(0 − a) = 0 exactly; below 4 the arithmetic is that of `f_of_q2`.
    #[inline]
    fn f_of_q2_branchless(&self, q2: f64) -> f64 {
        let t = q2.min(4.0) * (F_INTERVALS as f64 / 4.0);
        // The interval k = min(⌊t⌋, F_INTERVALS − 1), as a float and then as an index read from
        // the bits of k + 2⁵² (whose low bits are k): unlike `as usize`, both steps vectorise.
        let kf = t.trunc().min((F_INTERVALS - 1) as f64);
        let k = ((kf + TWO_POW_52).to_bits() & INDEX_MASK) as usize;
        let frac = t - kf;
        let (a, b) = (self.f[k], self.f[k + 1]);
        a + frac * (b - a)
    }

    /// G(u, v) = ∫₀ᵘ∫₀ᵛ F(√(x² + y²)) dy dx for any signs (odd in each argument), bilinear in the
    /// table; constant beyond |u|, |v| = 2.
    #[inline]
    pub fn cumulative(&self, u: f64, v: f64) -> f64 {
        self.cumulative_at(&Node::new(u), &Node::new(v))
    }

    /// G at the table positions of `u` and `v` (the same value as [`ProjectedKernel::cumulative`]).
    #[inline]
    fn cumulative_at(&self, u: &Node, v: &Node) -> f64 {
        let m = G_INTERVALS + 1;
        let (i, j) = (u.index, v.index);
        let g00 = self.g[i * m + j];
        let g01 = self.g[i * m + j + 1];
        let g10 = self.g[(i + 1) * m + j];
        let g11 = self.g[(i + 1) * m + j + 1];
        let lo = g00 + v.frac * (g01 - g00);
        let hi = g10 + v.frac * (g11 - g10);
        (u.sign * v.sign) * (lo + u.frac * (hi - lo))
    }
}

/// A coordinate of the cumulative table G: its sign, interval and the fraction within it, found
/// once per pixel corner column or row of a particle and shared by all the corners on it.
#[derive(Clone, Copy, Debug)]
struct Node {
    sign: f64,
    index: usize,
    frac: f64,
}

impl Node {
    #[inline]
    fn new(x: f64) -> Node {
        let sign = x.signum();
        let x = x.abs().min(2.0);
        let t = x * (G_INTERVALS as f64 / 2.0);
        let index = (t as usize).min(G_INTERVALS - 1);
        Node {
            sign,
            index,
            frac: t - index as f64,
        }
    }
}

/// One particle as the band loop sees it.
#[derive(Clone, Copy, Debug)]
struct Splat {
    /// Image coordinates.
    a: f64,
    b: f64,
    /// Smoothing length.
    h: f64,
    /// Squared depth offset from the slice plane (0 for a projection).
    dz2: f64,
    /// Weights of the two accumulated images.
    w: [f64; 2],
}

/// Renders `quantity` of `p` on `grid`.
///
/// A projection of [`Quantity::Column`] is the column density; of any other quantity the
/// density-weighted projection (0 where no particle reaches). A slice of [`Quantity::Density`] (or
/// of `Column`, the same) is Σ m W; of any other quantity the interpolant Σ (m/ρ) A W, which
/// needs ρ > 0 for every particle that reaches the plane.
///
/// # Errors
/// [`Error::InvalidParticle`] for a particle with a non-finite position, a negative or
/// non-finite mass, a non-positive or non-finite h, a non-finite value of the quantity, or (for a
/// slice of another quantity than ρ) ρ ≤ 0 while it reaches the plane.
pub fn render(
    p: &Particles,
    view: &View,
    mode: Mode,
    quantity: Quantity,
    grid: &Grid,
) -> Result<Image> {
    let weighted = quantity != Quantity::Column
        && !(matches!(mode, Mode::Slice { .. }) && quantity == Quantity::Density);
    let mut splats = Vec::new();
    for i in 0..p.len() {
        let r = &p.position[i];
        for (k, &x) in r.iter().enumerate() {
            if !x.is_finite() {
                return Err(invalid(i, ["x", "y", "z"][k], x, "not finite"));
            }
        }
        let (m, h) = (p.mass[i], p.smoothing_length[i]);
        if !(m >= 0.0 && m.is_finite()) {
            return Err(invalid(i, "m", m, "must be finite and ≥ 0"));
        }
        if !(h > 0.0 && h.is_finite()) {
            return Err(invalid(i, "h", h, "must be finite and > 0"));
        }
        let a = if weighted { quantity.value(p, i) } else { 1.0 };
        if !a.is_finite() {
            return Err(invalid(i, quantity.field(), a, "not finite"));
        }
        let [x, y, d] = view.project(r);
        let support = M4.support_radius(h);
        let dz2 = match mode {
            Mode::Projection => 0.0,
            Mode::Slice { z0 } => {
                let dz = d - z0;
                if !(dz.abs() < support) {
                    continue;
                }
                dz * dz
            }
        };
        if x + support < grid.xmin
            || x - support > grid.xmax
            || y + support < grid.ymin
            || y - support > grid.ymax
            || m == 0.0
        {
            continue;
        }
        let w = match mode {
            Mode::Projection => [m * a, m],
            Mode::Slice { .. } => {
                if weighted {
                    let rho = p.density[i];
                    if !(rho > 0.0 && rho.is_finite()) {
                        return Err(invalid(i, "rho", rho, "a slice of another quantity than rho needs ρ > 0 (run `starsph density` first)"));
                    }
                    [m / rho * a, 0.0]
                } else {
                    [m, 0.0]
                }
            }
        };
        splats.push(Splat {
            a: x,
            b: y,
            h,
            dz2,
            w,
        });
    }
    let values = if weighted && mode == Mode::Projection {
        accumulate::<2>(&splats, grid, mode)
            .iter()
            .map(|&[num, den]| if den > 0.0 { num / den } else { 0.0 })
            .collect()
    } else {
        accumulate::<1>(&splats, grid, mode)
            .into_iter()
            .map(|[v]| v)
            .collect()
    };
    Ok(Image {
        grid: *grid,
        values,
    })
}

fn invalid(index: usize, field: &'static str, value: f64, reason: &'static str) -> Error {
    Error::InvalidParticle {
        index,
        field,
        value,
        reason,
    }
}

/// The accumulated images (`C` of them: the weighted sum, and the weights' sum for a
/// density-weighted projection), pixel by pixel, in bands of rows (see the module doc).
fn accumulate<const C: usize>(splats: &[Splat], grid: &Grid, mode: Mode) -> Vec<[f64; C]> {
    let (nx, ny) = (grid.nx, grid.ny);
    let mut sums = vec![[0.0; C]; nx * ny];
    let bands = (8 * rayon::current_num_threads()).clamp(1, ny);
    let rows = ny.div_ceil(bands);
    let lists = band_lists(splats, grid, mode, rows, ny.div_ceil(rows));
    let table = ProjectedKernel::get();
    sums.par_chunks_mut(rows * nx)
        .zip(lists.par_iter())
        .enumerate()
        .for_each(|(band, (chunk, list))| {
            let j0 = band * rows;
            let j1 = j0 + chunk.len() / nx;
            let mut scratch = Scratch::default();
            for &k in list {
                let s = &splats[k as usize];
                match mode {
                    Mode::Projection => project_one(s, grid, j0, j1, chunk, table, &mut scratch),
                    Mode::Slice { .. } => slice_one(s, grid, j0, j1, chunk),
                }
            }
        });
    sums
}

/// For each band of `rows` rows, the indices of the splats that reach its pixels, in index order
/// (the same particles, in the same order, that a scan of all of them would add).
fn band_lists(
    splats: &[Splat],
    grid: &Grid,
    mode: Mode,
    rows: usize,
    bands: usize,
) -> Vec<Vec<u32>> {
    let mut lists: Vec<Vec<u32>> = vec![Vec::new(); bands];
    for (k, s) in splats.iter().enumerate() {
        let reach = reach_of(s, mode);
        let (jlo, jhi) = pixel_range(s.b, reach, grid.ymin, grid.dy(), grid.ny);
        let (ilo, ihi) = pixel_range(s.a, reach, grid.xmin, grid.dx(), grid.nx);
        if jlo >= jhi || ilo >= ihi {
            continue;
        }
        for list in &mut lists[jlo / rows..=(jhi - 1) / rows] {
            list.push(k as u32);
        }
    }
    lists
}

/// The radius in the image plane within which `s` adds to pixels.
fn reach_of(s: &Splat, mode: Mode) -> f64 {
    let support = M4.support_radius(s.h);
    match mode {
        Mode::Projection => support,
        Mode::Slice { .. } => (support * support - s.dz2).max(0.0).sqrt(),
    }
}

/// The pixel range [lo, hi) of a grid axis that the interval [c − r, c + r] overlaps, within
/// [0, n).
fn pixel_range(c: f64, r: f64, min: f64, step: f64, n: usize) -> (usize, usize) {
    let lo = ((c - r - min) / step).floor();
    let hi = ((c + r - min) / step).floor() + 1.0;
    let clamp = |v: f64| v.max(0.0).min(n as f64) as usize;
    (clamp(lo), clamp(hi))
}

/// Pixels of a row visited together by a sampled particle (one 256-bit vector of f64 values).
const LANES: usize = 4;

/// The pixels [lo, hi) of a row, within [ilo, ihi), whose centres may lie within `half` of `c`,
/// both in pixel units from the grid's left edge (one pixel of margin each side; the pixels left
/// out are farther than `half`), widened within [ilo, ihi) to a whole number of [`LANES`] where
/// that fits (the pixels added are outside the support and add exact zeros).
fn chord(c: f64, half: f64, ilo: usize, ihi: usize) -> (usize, usize) {
    let lo = (c - half - 1.5).floor();
    let hi = (c + half + 1.5).ceil();
    let clamp = |v: f64| v.max(ilo as f64).min(ihi as f64) as usize;
    let (lo, hi) = (clamp(lo), clamp(hi));
    let padded = (hi - lo).div_ceil(LANES) * LANES;
    let hi = (lo + padded).min(ihi);
    let lo = hi.saturating_sub(padded).max(ilo);
    (lo, hi)
}

/// Per-band work space of [`project_one`].
#[derive(Default)]
struct Scratch {
    columns: Vec<Node>,
    /// (x/h)² of the pixel-centre columns of a sampled particle.
    x2: Vec<f64>,
    below: Vec<f64>,
    above: Vec<f64>,
}

/// Adds the pixel-averaged projected kernel of `s` to rows [j0, j1) (`chunk` holds them).
fn project_one<const C: usize>(
    s: &Splat,
    grid: &Grid,
    j0: usize,
    j1: usize,
    chunk: &mut [[f64; C]],
    t: &ProjectedKernel,
    scratch: &mut Scratch,
) {
    let (dx, dy) = (grid.dx(), grid.dy());
    let support = M4.support_radius(s.h);
    let (jlo, jhi) = pixel_range(s.b, support, grid.ymin, dy, grid.ny);
    let (jlo, jhi) = (jlo.max(j0), jhi.min(j1));
    if jlo >= jhi {
        return;
    }
    let (ilo, ihi) = pixel_range(s.a, support, grid.xmin, dx, grid.nx);
    if ilo >= ihi {
        return;
    }
    let nx = grid.nx;
    let hinv = 1.0 / s.h;
    if s.h < CUMULATIVE_BELOW * dx.min(dy) {
        // Exact pixel integrals from G at the corners, divided by the pixel area. The table
        // position of each corner column is found once.
        let area_inv = 1.0 / (dx * dy);
        let Scratch {
            columns,
            below,
            above,
            ..
        } = scratch;
        columns.clear();
        columns.extend((ilo..=ihi).map(|i| Node::new((grid.xmin + i as f64 * dx - s.a) * hinv)));
        let v = Node::new((grid.ymin + jlo as f64 * dy - s.b) * hinv);
        below.clear();
        below.extend(columns.iter().map(|u| t.cumulative_at(u, &v)));
        above.clear();
        above.resize(columns.len(), 0.0);
        for j in jlo..jhi {
            let v = Node::new((grid.ymin + (j + 1) as f64 * dy - s.b) * hinv);
            for (g, u) in above.iter_mut().zip(columns.iter()) {
                *g = t.cumulative_at(u, &v);
            }
            let row = &mut chunk[(j - j0) * nx + ilo..(j - j0) * nx + ihi];
            for (k, px) in row.iter_mut().enumerate() {
                let frac = (above[k + 1] - above[k] - below[k + 1] + below[k]) * area_inv;
                for (px, w) in px.iter_mut().zip(&s.w) {
                    *px += w * frac;
                }
            }
            std::mem::swap(below, above);
        }
    } else {
        // Pixel centres: only those of each row within the support (the others add 0). The
        // (x/h)² of each column is found once.
        let scale = hinv * hinv;
        let x2 = &mut scratch.x2;
        x2.clear();
        x2.extend((ilo..ihi).map(|i| {
            let x = (grid.xmin + (i as f64 + 0.5) * dx - s.a) * hinv;
            x * x
        }));
        let (centre, h_px) = ((s.a - grid.xmin) / dx, s.h / dx);
        let w: [f64; C] = std::array::from_fn(|c| s.w.get(c).copied().unwrap_or(0.0));
        for j in jlo..jhi {
            let y = (grid.ymin + (j as f64 + 0.5) * dy - s.b) * hinv;
            let y2 = y * y;
            if !(y2 < 4.0) {
                continue;
            }
            let (lo, hi) = chord(centre, (4.0 - y2).sqrt() * h_px, ilo, ihi);
            let row = &mut chunk[(j - j0) * nx + lo..(j - j0) * nx + hi];
            sample_row(row, &x2[lo - ilo..hi - ilo], y2, scale, &w, t);
        }
    }
}

/// Adds w · F(x² + y²) · `scale` to the pixels of `row`, their x² in `x2`.
#[inline(always)]
fn sample_row<const C: usize>(
    row: &mut [[f64; C]],
    x2: &[f64],
    y2: f64,
    scale: f64,
    w: &[f64; C],
    t: &ProjectedKernel,
) {
    let mut pixels = row.chunks_exact_mut(LANES);
    let mut xs = x2.chunks_exact(LANES);
    for (px, x2) in (&mut pixels).zip(&mut xs) {
        for k in 0..LANES {
            let f = t.f_of_q2_branchless(x2[k] + y2) * scale;
            for c in 0..C {
                px[k][c] += w[c] * f;
            }
        }
    }
    for (px, &x2) in pixels.into_remainder().iter_mut().zip(xs.remainder()) {
        let f = t.f_of_q2_branchless(x2 + y2) * scale;
        for (px, w) in px.iter_mut().zip(w) {
            *px += w * f;
        }
    }
}

/// Adds W(|r − r_s|, h) · weight at the pixel centres of rows [j0, j1) in the slice plane.
fn slice_one<const C: usize>(s: &Splat, grid: &Grid, j0: usize, j1: usize, chunk: &mut [[f64; C]]) {
    let (dx, dy) = (grid.dx(), grid.dy());
    let reach = reach_of(s, Mode::Slice { z0: 0.0 });
    let (jlo, jhi) = pixel_range(s.b, reach, grid.ymin, dy, grid.ny);
    let (jlo, jhi) = (jlo.max(j0), jhi.min(j1));
    let (ilo, ihi) = pixel_range(s.a, reach, grid.xmin, dx, grid.nx);
    let nx = grid.nx;
    let hinv = 1.0 / s.h;
    let scale = hinv * hinv * hinv;
    for j in jlo..jhi {
        let y = grid.ymin + (j as f64 + 0.5) * dy - s.b;
        let yz2 = y * y + s.dz2;
        let row = &mut chunk[(j - j0) * nx..(j - j0 + 1) * nx];
        for (i, px) in row.iter_mut().enumerate().take(ihi).skip(ilo) {
            let x = grid.xmin + (i as f64 + 0.5) * dx - s.a;
            let kernel = M4.w_q((x * x + yz2).sqrt() * hinv) * scale;
            for (px, w) in px.iter_mut().zip(&s.w) {
                *px += w * kernel;
            }
        }
    }
}

/// The range of finite values of `values` (positive ones only with `positive`), or `None` when
/// there is none.
pub fn value_range(values: &[f64], positive: bool) -> Option<[f64; 2]> {
    values
        .iter()
        .filter(|v| v.is_finite() && (!positive || **v > 0.0))
        .fold(None, |r, &v| match r {
            None => Some([v, v]),
            Some([lo, hi]) => Some([lo.min(v), hi.max(v)]),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    fn one(position: Vec3, m: f64, h: f64) -> Particles {
        let mut p = Particles::zeroed(1);
        p.position[0] = position;
        p.mass[0] = m;
        p.smoothing_length[0] = h;
        p.density[0] = 1.0;
        p
    }

    const Z: View = View {
        axis: Axis::Z,
        angle: 0.0,
    };

    #[test]
    fn quadrature_gives_the_analytic_centre_value_and_unit_mass() {
        // F(0) = 2 ∫₀² w(r) dr = 2 (0.6875 + 0.0625)/π = 3/(2π).
        let f0 = projected_m4_quadrature(0.0);
        assert!((f0 - 1.5 / PI).abs() < 1e-14, "{f0}");
        // ∫ F(q) 2πq dq = 1.
        let mass = gauss_legendre(&|q| projected_m4_quadrature(q) * 2.0 * PI * q, 0.0, 2.0, 64);
        assert!((mass - 1.0).abs() < 1e-10, "{mass}");
        assert_eq!(projected_m4_quadrature(2.0), 0.0);
    }

    #[test]
    fn table_is_within_its_stated_error_of_the_quadrature() {
        let t = ProjectedKernel::get();
        let f0 = projected_m4_quadrature(0.0);
        let mut worst: f64 = 0.0;
        for k in 0..20_000 {
            let q = 2.0 * (k as f64 + 0.37) / 20_000.0;
            let d = (t.f_of_q2(q * q) - projected_m4_quadrature(q)).abs();
            worst = worst.max(d);
        }
        assert!(worst < 5e-7 * f0, "worst {worst:e}");
        assert_eq!(t.f_of_q2(4.0), 0.0);
        assert!((t.cumulative(2.5, 3.0) - 0.25).abs() < 1e-16);
        assert!((t.cumulative(-2.5, 3.0) + 0.25).abs() < 1e-16);
        assert_eq!(t.cumulative(0.0, 1.0), 0.0);
    }

    /// The image integral against the mass of particles placed inside the window.
    fn assert_mass(p: &Particles, grid: &Grid) {
        let img = render(p, &Z, Mode::Projection, Quantity::Column, grid).unwrap();
        let mass: f64 = p.mass.iter().sum();
        let got = img.integral();
        assert!(
            ((got - mass) / mass).abs() < 1e-3,
            "image integral {got} vs mass {mass}"
        );
    }

    fn scattered(n: usize, hmin: f64, hmax: f64, seed: u64) -> Particles {
        let mut state = seed;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let mut p = Particles::zeroed(n);
        for i in 0..n {
            let h = hmin * (hmax / hmin).powf(rnd());
            // Keep the support inside [0, 1]².
            let x = 2.0 * h + (1.0 - 4.0 * h) * rnd();
            let y = 2.0 * h + (1.0 - 4.0 * h) * rnd();
            p.position[i] = [x, y, rnd() - 0.5];
            p.mass[i] = 0.5 + rnd();
            p.smoothing_length[i] = h;
            p.density[i] = 1.0 + rnd();
            p.internal_energy[i] = 2.0 + rnd();
        }
        p
    }

    #[test]
    fn image_integral_is_the_mass_for_small_large_and_mixed_particles() {
        let grid = Grid::new([0.0, 1.0], [0.0, 1.0], 64, 48).unwrap();
        // Much smaller than a pixel (1/64 × 1/48).
        assert_mass(&scattered(300, 1e-5, 1e-3, 1), &grid);
        // Around the switch between the two methods.
        assert_mass(&scattered(300, 0.02, 0.2, 2), &grid);
        // Much larger than a pixel.
        assert_mass(&scattered(20, 0.1, 0.24, 3), &grid);
        // A mixture over four decades.
        assert_mass(&scattered(500, 1e-5, 0.24, 4), &grid);
    }

    #[test]
    fn a_particle_partly_outside_the_window_leaves_its_outside_mass_out() {
        // Centred on the left edge: half of its mass is in the window.
        for h in [0.001, 0.05, 0.2] {
            let p = one([0.0, 0.5, 0.0], 2.0, h);
            let grid = Grid::new([0.0, 1.0], [0.0, 1.0], 50, 50).unwrap();
            let img = render(&p, &Z, Mode::Projection, Quantity::Column, &grid).unwrap();
            assert!(
                (img.integral() - 1.0).abs() < 1e-3,
                "h {h}: {}",
                img.integral()
            );
        }
    }

    #[test]
    fn a_single_particle_profile_is_the_integrated_kernel() {
        let (m, h) = (3.0, 0.2);
        let p = one([0.013, -0.021, 0.3], m, h);
        let grid = Grid::new([-0.5, 0.5], [-0.5, 0.5], 200, 200).unwrap();
        let img = render(&p, &Z, Mode::Projection, Quantity::Column, &grid).unwrap();
        let peak = m * 1.5 / PI / (h * h);
        let mut worst: f64 = 0.0;
        for j in 0..200 {
            for i in 0..200 {
                let x = -0.5 + (i as f64 + 0.5) * 0.005 - 0.013;
                let y = -0.5 + (j as f64 + 0.5) * 0.005 + 0.021;
                let expect = m * projected_m4_quadrature((x * x + y * y).sqrt() / h) / (h * h);
                worst = worst.max((img.values[j * 200 + i] - expect).abs());
            }
        }
        assert!(worst < 1e-3 * peak, "worst {worst:e} of peak {peak:e}");
    }

    #[test]
    fn a_small_particle_deposits_the_pixel_averages() {
        // h = 1.5 pixels: each pixel holds the average of m F/h² over its area, checked against
        // a fine midpoint sum of the quadrature over each pixel.
        let (m, h) = (1.0, 0.015);
        let p = one([0.503, 0.497, 0.0], m, h);
        let grid = Grid::new([0.4, 0.6], [0.4, 0.6], 20, 20).unwrap();
        let img = render(&p, &Z, Mode::Projection, Quantity::Column, &grid).unwrap();
        let peak = img.values.iter().cloned().fold(0.0, f64::max);
        let sub = 40;
        for j in 0..20 {
            for i in 0..20 {
                let mut s = 0.0;
                for a in 0..sub {
                    for b in 0..sub {
                        let x = 0.4 + (i as f64 + (a as f64 + 0.5) / sub as f64) * 0.01 - 0.503;
                        let y = 0.4 + (j as f64 + (b as f64 + 0.5) / sub as f64) * 0.01 - 0.497;
                        s += projected_m4_quadrature((x * x + y * y).sqrt() / h);
                    }
                }
                let expect = m * s / (sub * sub) as f64 / (h * h);
                let got = img.values[j * 20 + i];
                assert!(
                    (got - expect).abs() < 2e-3 * peak,
                    "({i},{j}): {got} vs {expect}"
                );
            }
        }
    }

    #[test]
    fn a_slice_of_one_particle_is_m_w_at_the_pixel_centres() {
        let (m, h) = (2.0, 0.3);
        let p = one([0.1, 0.05, 0.2], m, h);
        let grid = Grid::new([-1.0, 1.0], [-1.0, 1.0], 40, 30).unwrap();
        let z0 = 0.35;
        let img = render(&p, &Z, Mode::Slice { z0 }, Quantity::Density, &grid).unwrap();
        for j in 0..30 {
            for i in 0..40 {
                let x = -1.0 + (i as f64 + 0.5) * grid.dx() - 0.1;
                let y = -1.0 + (j as f64 + 0.5) * grid.dy() - 0.05;
                let r = (x * x + y * y + 0.15 * 0.15).sqrt();
                let expect = m * M4.w(r, h);
                let got = img.values[j * 40 + i];
                assert!(
                    (got - expect).abs() <= 1e-12 * m / (h * h * h),
                    "{got} vs {expect}"
                );
            }
        }
        // u through the interpolant: (m/ρ) u W.
        let mut q = p.clone();
        q.density[0] = 4.0;
        q.internal_energy[0] = 3.0;
        let u = render(&q, &Z, Mode::Slice { z0 }, Quantity::InternalEnergy, &grid).unwrap();
        for (a, b) in u.values.iter().zip(&img.values) {
            assert!((a - b * 3.0 / 4.0).abs() <= 1e-12 * b.abs().max(1e-300) + 1e-300);
        }
    }

    #[test]
    fn weighted_projection_of_a_constant_is_that_constant_where_there_is_mass() {
        let mut p = scattered(400, 1e-4, 0.1, 7);
        for u in &mut p.internal_energy {
            *u = 2.5;
        }
        let grid = Grid::new([0.0, 1.0], [0.0, 1.0], 60, 60).unwrap();
        let img = render(&p, &Z, Mode::Projection, Quantity::InternalEnergy, &grid).unwrap();
        let col = render(&p, &Z, Mode::Projection, Quantity::Column, &grid).unwrap();
        let mut covered = 0;
        for (v, c) in img.values.iter().zip(&col.values) {
            if *c > 0.0 {
                covered += 1;
                assert!((v - 2.5).abs() < 1e-13, "{v}");
            } else {
                assert_eq!(*v, 0.0);
            }
        }
        assert!(covered > 1000, "{covered}");
    }

    #[test]
    fn bit_identical_for_one_and_three_threads() {
        let p = scattered(2000, 1e-4, 0.1, 11);
        let grid = Grid::new([0.0, 1.0], [0.0, 1.0], 97, 61).unwrap();
        let run = |threads: usize, quantity: Quantity, mode: Mode| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| render(&p, &Z, mode, quantity, &grid).unwrap())
        };
        for (quantity, mode) in [
            (Quantity::Column, Mode::Projection),
            (Quantity::InternalEnergy, Mode::Projection),
            (Quantity::Density, Mode::Slice { z0: 0.1 }),
            (Quantity::InternalEnergy, Mode::Slice { z0: 0.1 }),
        ] {
            let a = run(1, quantity, mode);
            let b = run(3, quantity, mode);
            assert!(a.values.iter().any(|&v| v != 0.0));
            let same = a
                .values
                .iter()
                .zip(&b.values)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "{quantity} {mode:?}");
        }
    }

    /// Column density the plain way: every particle visits every row of its support, every
    /// pixel of its bounding box, with the public table functions.
    fn column_by_scanning(p: &Particles, grid: &Grid) -> Vec<f64> {
        let t = ProjectedKernel::get();
        let (nx, ny, dx, dy) = (grid.nx, grid.ny, grid.dx(), grid.dy());
        let mut out = vec![0.0; nx * ny];
        for k in 0..p.len() {
            let (m, h) = (p.mass[k], p.smoothing_length[k]);
            let [a, b, _] = Z.project(&p.position[k]);
            let support = M4.support_radius(h);
            let (jlo, jhi) = pixel_range(b, support, grid.ymin, dy, ny);
            let (ilo, ihi) = pixel_range(a, support, grid.xmin, dx, nx);
            let hinv = 1.0 / h;
            for j in jlo..jhi {
                for i in ilo..ihi {
                    let v = if h < CUMULATIVE_BELOW * dx.min(dy) {
                        let u0 = (grid.xmin + i as f64 * dx - a) * hinv;
                        let u1 = (grid.xmin + (i + 1) as f64 * dx - a) * hinv;
                        let v0 = (grid.ymin + j as f64 * dy - b) * hinv;
                        let v1 = (grid.ymin + (j + 1) as f64 * dy - b) * hinv;
                        (t.cumulative(u1, v1) - t.cumulative(u0, v1) - t.cumulative(u1, v0)
                            + t.cumulative(u0, v0))
                            * (1.0 / (dx * dy))
                    } else {
                        let x = (grid.xmin + (i as f64 + 0.5) * dx - a) * hinv;
                        let y = (grid.ymin + (j as f64 + 0.5) * dy - b) * hinv;
                        t.f_of_q2(x * x + y * y) * (hinv * hinv)
                    };
                    out[j * nx + i] += m * v;
                }
            }
        }
        out
    }

    #[test]
    fn band_lists_and_row_chords_give_the_bits_of_a_full_scan() {
        // Particles of both kinds, some reaching over the window's edges, on a grid whose rows do
        // not divide evenly into bands.
        let mut p = scattered(600, 1e-4, 0.15, 21);
        for k in 0..40 {
            p.position[k][0] -= 0.3;
            p.position[k + 40][1] += 0.4;
        }
        let grid = Grid::new([0.0, 1.0], [0.0, 1.0], 83, 71).unwrap();
        let expect = column_by_scanning(&p, &grid);
        for threads in [1, 2, 5] {
            let img = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| render(&p, &Z, Mode::Projection, Quantity::Column, &grid).unwrap());
            let same = img
                .values
                .iter()
                .zip(&expect)
                .all(|(x, y)| x.to_bits() == y.to_bits());
            assert!(same, "{threads} threads");
        }
        assert!(expect.iter().filter(|&&v| v > 0.0).count() > 3000);
    }

    #[test]
    fn views_turn_and_windows_fit() {
        let v = View {
            axis: Axis::X,
            angle: 0.0,
        };
        assert_eq!(v.project(&[1.0, 2.0, 3.0]), [2.0, 3.0, 1.0]);
        let v = View {
            axis: Axis::Z,
            angle: PI / 2.0,
        };
        let [a, b, d] = v.project(&[1.0, 2.0, 3.0]);
        assert!((a + 3.0).abs() < 1e-15 && b == 2.0 && (d - 1.0).abs() < 1e-15);
        let p = one([1.0, 2.0, 3.0], 1.0, 0.5);
        let (x, y) = fit_window(&p, &Z).unwrap();
        assert_eq!((x, y), ([0.0, 2.0], [1.0, 3.0]));
        // The whole mass is on a fitted grid.
        let grid = Grid::new(x, y, 30, 30).unwrap();
        let img = render(&p, &Z, Mode::Projection, Quantity::Column, &grid).unwrap();
        assert!((img.integral() - 1.0).abs() < 1e-6);
    }

    #[test]
    fn bad_grids_and_particles_are_refused_by_name() {
        let e = Grid::new([1.0, 1.0], [0.0, 1.0], 4, 4).unwrap_err();
        assert!(e.to_string().contains("xlim"), "{e}");
        let e = Grid::new([0.0, 1.0], [0.0, f64::NAN], 4, 4).unwrap_err();
        assert!(e.to_string().contains("ylim"), "{e}");
        let e = Grid::new([0.0, 1.0], [0.0, 1.0], 0, 4).unwrap_err();
        assert!(e.to_string().contains("pixels"), "{e}");
        let e = Grid::new([0.0, 1.0], [0.0, 1.0], 100_000, 100_000).unwrap_err();
        assert!(e.to_string().contains("100000000"), "{e}");
        let grid = Grid::new([0.0, 1.0], [0.0, 1.0], 4, 4).unwrap();
        let mut p = one([0.5, 0.5, 0.0], 1.0, 0.0);
        let e = render(&p, &Z, Mode::Projection, Quantity::Column, &grid).unwrap_err();
        assert!(
            matches!(
                e,
                Error::InvalidParticle {
                    index: 0,
                    field: "h",
                    ..
                }
            ),
            "{e}"
        );
        p.smoothing_length[0] = 0.1;
        p.density[0] = 0.0;
        let e = render(&p, &Z, Mode::Slice { z0: 0.0 }, Quantity::Vx, &grid).unwrap_err();
        assert!(
            matches!(e, Error::InvalidParticle { field: "rho", .. }),
            "{e}"
        );
        assert!("temperature"
            .parse::<Quantity>()
            .unwrap_err()
            .to_string()
            .contains("column, rho"));
        assert_eq!(densest_particle(&p).unwrap(), 0);
    }
}
