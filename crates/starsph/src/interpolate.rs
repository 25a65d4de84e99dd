//! The SPH fields at arbitrary points: density and the interpolant of any particle column.
//!
//! At a point **r** that need not be a particle, the density is the SPH sum of Rasio & Shapiro
//! (1992, ApJ 401, 226, eq. 3),
//!
//! ρ(**r**) = Σ_j m_j W(|**r** − **r**_j|, h_j),
//!
//! and any other per-particle quantity A is the summation interpolant of SPH (Monaghan 1992,
//! ARA&A 30, 543, §2, "Interpolation"; Price 2012, J. Comput. Phys. 231, 759, §2.1),
//!
//! A(**r**) = Σ_j (m_j / ρ_j) A_j W(|**r** − **r**_j|, h_j),
//!
//! with ρ_j the particles' own densities. Both are *scatter* sums: each particle contributes with
//! its own smoothing length h_j, so the terms at **r** are those of the particles j with
//! |**r** − **r**_j| < support · h_j (2h_j for every kernel of [`kernel`](crate::kernel)). A point
//! outside every particle's support gets exactly 0. The sums are over the particles as given: in a periodic box,
//! images are not added (a point near a face misses the particles across it).
//!
//! [`Interpolator`] finds those particles with the k-d tree of [`tree`](crate::tree), walked with a
//! bound of its own per node: the box holding the support spheres of the node's particles and the
//! largest support radius among them, so that a point far from every particle visits only the
//! root. Each point's sum runs serially over its particles in tree order, so the values do not
//! depend on the number of threads, bit for bit. [`interpolate_brute_force`] is the same sum over
//! every particle, the reference of the tests.
//!
//! The columns are named as in the text tables ([`Column`]); `rho` is the density sum above,
//! every other column the interpolant. [`read_points`] reads a text table of points `x y z`.
//!
//! Symbols: m_j, h_j, ρ_j, A_j the mass, smoothing length, density and quantity of particle j;
//! W(r, h) the kernel ([`Kernel::w`]).

use std::path::Path;

use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::io::limits::{shorten, Limits, LineReader};
use crate::io::text::{parse_field, split_fields, Column};
use crate::kernel::Kernel;
use crate::math::{distance2, Aabb, Vec3};
use crate::particles::Particles;
use crate::tree::Tree;

/// The columns that can be interpolated, in the order they are listed to users: every
/// [`Column`] of the text tables but the coordinates `x y z` (those of the points themselves).
pub const COLUMNS: [Column; 8] = [
    Column::Rho,
    Column::M,
    Column::H,
    Column::U,
    Column::Vx,
    Column::Vy,
    Column::Vz,
    Column::Nn,
];

/// The column named `name` (as [`Column::name`] writes it), when it is one of [`COLUMNS`].
///
/// # Errors
/// [`Error::InvalidParameter`] naming `columns`, with the choices, for any other name
/// (the coordinates `x y z` included: they are the points' own).
pub fn parse_column(name: &str) -> Result<Column> {
    COLUMNS
        .into_iter()
        .find(|c| c.name() == name)
        .ok_or_else(|| {
            let names: Vec<&str> = COLUMNS.iter().map(|c| c.name()).collect();
            let why = if matches!(name, "x" | "y" | "z") {
                " (the coordinates are those of the points)"
            } else {
                ""
            };
            Error::InvalidParameter {
                name: "columns".to_string(),
                message: format!(
                    "unknown column '{}'{why}; choices are: {}",
                    shorten(name),
                    names.join(", ")
                ),
            }
        })
}

/// The value of column `c` for particle `i`.
fn column_value(p: &Particles, c: Column, i: usize) -> f64 {
    match c {
        Column::X => p.position[i][0],
        Column::Y => p.position[i][1],
        Column::Z => p.position[i][2],
        Column::M => p.mass[i],
        Column::H => p.smoothing_length[i],
        Column::Rho => p.density[i],
        Column::Nn => f64::from(p.neighbour_count[i]),
        Column::U => p.internal_energy[i],
        Column::Vx => p.velocity[i][0],
        Column::Vy => p.velocity[i][1],
        Column::Vz => p.velocity[i][2],
    }
}

/// Checks the particles and the columns, and returns each particle's coefficients (original
/// order, `columns.len()` per particle): m_j for `rho`, (m_j / ρ_j) A_j for any other column A.
///
/// Errors: as [`Particles::validate`] with smoothing lengths; [`Error::InvalidParameter`] naming
/// `columns` when a column other than `rho` is asked for and a particle has no density
/// (ρ_j ≤ 0 or not finite: a snapshot whose densities were never computed); [`Error::InvalidParticle`]
/// naming the column when a value is not finite.
fn coefficients(p: &Particles, columns: &[Column]) -> Result<Vec<f64>> {
    p.validate(true)?;
    for &c in columns {
        if c == Column::Rho {
            continue;
        }
        if let Some(i) = p.density.iter().position(|&r| !(r.is_finite() && r > 0.0)) {
            return Err(Error::InvalidParameter {
                name: "columns".to_string(),
                message: format!(
                    "column {}: its interpolant Σ_j (m_j/ρ_j) A_j W needs every density ρ_j > 0, \
                     but particle {i} (0-based) has rho = {} (the particles have no densities)",
                    c.name(),
                    p.density[i]
                ),
            });
        }
        if let Some(i) = (0..p.len()).find(|&i| !column_value(p, c, i).is_finite()) {
            return Err(Error::InvalidParticle {
                index: i,
                field: c.name(),
                value: column_value(p, c, i),
                reason: "not a finite number",
            });
        }
    }
    let n = columns.len();
    let mut coef = vec![0.0; p.len() * n];
    coef.par_chunks_mut(n.max(1))
        .enumerate()
        .for_each(|(i, row)| {
            for (k, &c) in columns.iter().enumerate() {
                row[k] = if c == Column::Rho {
                    p.mass[i]
                } else {
                    p.mass[i] / p.density[i] * column_value(p, c, i)
                };
            }
        });
    Ok(coef)
}

/// Checks that every point is finite.
fn check_points(points: &[Vec3]) -> Result<()> {
    for (i, q) in points.iter().enumerate() {
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            if !q[k].is_finite() {
                return Err(Error::InvalidParameter {
                    name: "points".to_string(),
                    message: format!("point {i} (0-based): {axis} = {} is not finite", q[k]),
                });
            }
        }
    }
    Ok(())
}

/// The scatter sums of a particle set at arbitrary points, through the k-d tree.
///
/// Built once per particle set and column list ([`Interpolator::new`]); [`Interpolator::evaluate`]
/// then answers any number of points in parallel.
pub struct Interpolator<'k, K: Kernel> {
    kernel: &'k K,
    tree: Tree,
    columns: Vec<Column>,
    /// Coefficients in tree order, `columns.len()` per particle.
    coef: Vec<f64>,
    /// Smoothing lengths in tree order.
    h: Vec<f64>,
    /// Cut radii `support · h · (1 + CUT_MARGIN)` in tree order.
    support: Vec<f64>,
    /// Per node (heap order): the largest cut radius below it.
    reach: Vec<f64>,
    /// Per node (heap order): the box holding the cut spheres of the particles below it
    /// ([`Aabb::EMPTY`] for a node without particles).
    reach_box: Vec<Aabb>,
}

impl<'k, K: Kernel> Interpolator<'k, K> {
    /// Prepares the sums of `columns` over the particles `p` (positions, masses, smoothing
    /// lengths, and densities when a column other than `rho` is asked for) with `kernel`. Runs on
    /// the current rayon pool; the result does not depend on the number of threads.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `particles` when there are none, or naming `columns`
    /// when a column other than `rho` is asked for and a particle has no density (ρ_j ≤ 0);
    /// [`Error::InvalidParticle`] for a position, mass or smoothing length the sums cannot use
    /// (see [`Particles::validate`]) or a column value that is not finite.
    pub fn new(p: &Particles, kernel: &'k K, columns: &[Column]) -> Result<Self> {
        if p.is_empty() {
            return Err(Error::InvalidParameter {
                name: "particles".to_string(),
                message: "no particles to interpolate from".to_string(),
            });
        }
        let coef_original = coefficients(p, columns)?;
        let tree = Tree::build(&p.position)?;
        let n = columns.len();
        let order = tree.order();
        let mut coef = vec![0.0; coef_original.len()];
        coef.par_chunks_mut(n.max(1))
            .zip(order.par_iter())
            .for_each(|(row, &o)| {
                let o = o as usize;
                row.copy_from_slice(&coef_original[o * n..(o + 1) * n]);
            });
        let h = tree.to_tree_order(&p.smoothing_length);
        // The cut of each particle: its support radius widened by CUT_MARGIN, so that rounding in
        // q = r/h, where W may still be (barely) non-zero at r = support · h, loses no term.
        // Between the support and the cut W is exactly 0, as it is for the brute-force sum.
        let support: Vec<f64> = h
            .iter()
            .map(|&h| kernel.support_radius(h) * (1.0 + CUT_MARGIN))
            .collect();

        // Node bounds, leaves first, then every inner node from its two children.
        let nodes = tree.node_count();
        let leaves = tree.leaf_count();
        let first_leaf = leaves - 1;
        let mut reach = vec![0.0f64; nodes];
        let mut reach_box = vec![Aabb::EMPTY; nodes];
        let (x, y, z) = tree.coordinates();
        reach[first_leaf..]
            .par_iter_mut()
            .zip(reach_box[first_leaf..].par_iter_mut())
            .enumerate()
            .for_each(|(leaf, (r, b))| {
                let (s, e) = tree.leaf_range(leaf);
                for t in s as usize..e as usize {
                    let st = support[t];
                    *r = r.max(st);
                    // Widened by a few units of rounding of the coordinate, so that the rounded
                    // box still holds every point within the cut.
                    let c = [x[t], y[t], z[t]];
                    let m: Vec3 = std::array::from_fn(|k| st + 4.0 * f64::EPSILON * c[k].abs());
                    b.grow(&[c[0] - m[0], c[1] - m[1], c[2] - m[2]]);
                    b.grow(&[c[0] + m[0], c[1] + m[1], c[2] + m[2]]);
                }
            });
        for k in (0..first_leaf).rev() {
            reach[k] = reach[2 * k + 1].max(reach[2 * k + 2]);
            reach_box[k] = reach_box[2 * k + 1].union(&reach_box[2 * k + 2]);
        }
        Ok(Interpolator {
            kernel,
            tree,
            columns: columns.to_vec(),
            coef,
            h,
            support,
            reach,
            reach_box,
        })
    }

    /// The columns, in the order of the values of [`Interpolator::evaluate`].
    pub fn columns(&self) -> &[Column] {
        &self.columns
    }

    /// The sums at every point: `columns().len()` values per point, point by point (row-major).
    /// Points are answered in parallel on the current rayon pool; the values do not depend on the
    /// number of threads, bit for bit.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `points` and the first point (0-based) with a coordinate
    /// that is not finite.
    pub fn evaluate(&self, points: &[Vec3]) -> Result<Vec<f64>> {
        check_points(points)?;
        let n = self.columns.len();
        let mut out = vec![0.0; points.len() * n];
        if n == 0 {
            return Ok(out);
        }
        out.par_chunks_mut(n)
            .zip(points.par_iter())
            .with_min_len(64)
            .for_each(|(row, q)| self.point_sums(q, row));
        Ok(out)
    }

    /// The sums at one point into `out` (`columns().len()` values).
    fn point_sums(&self, q: &Vec3, out: &mut [f64]) {
        out.fill(0.0);
        let n = out.len();
        let tree = &self.tree;
        let (x, y, z) = tree.coordinates();
        let first_leaf = tree.leaf_count() - 1;
        // The tree has at most 32 levels, and the walk holds at most one node per level plus one.
        let mut stack = [0usize; 64];
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let k = stack[top];
            // A node can hold a particle reaching q only when q lies in the box of its cut
            // spheres and within its largest cut radius of its particles' box (the box distance
            // is at most the distance to each of its particles, in floating point too: the
            // same operations, each monotone).
            let r = self.reach[k];
            if self.reach_box[k].distance2_to_point(q) > 0.0
                || tree.node_bounds(k).distance2_to_point(q) >= r * r
            {
                continue;
            }
            if k >= first_leaf {
                let (s, e) = tree.leaf_range(k - first_leaf);
                for t in s as usize..e as usize {
                    let d2 = distance2(q, &[x[t], y[t], z[t]]);
                    let st = self.support[t];
                    if d2 < st * st {
                        let w = self.kernel.w(d2.sqrt(), self.h[t]);
                        let coef = &self.coef[t * n..(t + 1) * n];
                        for (o, &c) in out.iter_mut().zip(coef) {
                            *o += c * w;
                        }
                    }
                }
            } else {
                stack[top] = 2 * k + 2;
                stack[top + 1] = 2 * k + 1;
                top += 2;
            }
        }
    }
}

/// [`Interpolator`] in one call: the sums of `columns` over the particles `p` at `points`
/// (`columns.len()` values per point, row-major).
///
/// # Errors
/// As [`Interpolator::new`] and [`Interpolator::evaluate`].
pub fn interpolate<K: Kernel>(
    p: &Particles,
    kernel: &K,
    columns: &[Column],
    points: &[Vec3],
) -> Result<Vec<f64>> {
    check_points(points)?;
    Interpolator::new(p, kernel, columns)?.evaluate(points)
}

/// The same sums as [`interpolate`] by the literal loop over every particle, in input order, for
/// every point (O(N · points), serial): the reference of the tests.
///
/// # Errors
/// As [`interpolate`].
pub fn interpolate_brute_force<K: Kernel>(
    p: &Particles,
    kernel: &K,
    columns: &[Column],
    points: &[Vec3],
) -> Result<Vec<f64>> {
    check_points(points)?;
    if p.is_empty() {
        return Err(Error::InvalidParameter {
            name: "particles".to_string(),
            message: "no particles to interpolate from".to_string(),
        });
    }
    let coef = coefficients(p, columns)?;
    let n = columns.len();
    let mut out = vec![0.0; points.len() * n];
    for (a, q) in points.iter().enumerate() {
        for j in 0..p.len() {
            let r = distance2(q, &p.position[j]).sqrt();
            let w = kernel.w(r, p.smoothing_length[j]);
            for k in 0..n {
                out[a * n + k] += coef[j * n + k] * w;
            }
        }
    }
    Ok(out)
}

/// The points of `nx × ny × nz` cells dividing `bounds`: the centre of each cell, x varying
/// fastest, then y, then z.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `grid` when a count is 0 or the product overflows, or naming
/// `box` when a bound is not finite or an upper bound is not above its lower one.
pub fn grid_points(counts: [usize; 3], bounds: Aabb) -> Result<Vec<Vec3>> {
    for k in 0..3 {
        if !(bounds.lo[k].is_finite() && bounds.hi[k].is_finite() && bounds.hi[k] > bounds.lo[k]) {
            let axis = ["x", "y", "z"][k];
            return Err(Error::InvalidParameter {
                name: "box".to_string(),
                message: format!(
                    "{axis}max must be finite and above {axis}min, got {axis}min = {}, {axis}max = {}",
                    bounds.lo[k], bounds.hi[k]
                ),
            });
        }
    }
    if counts.contains(&0) {
        return Err(Error::InvalidParameter {
            name: "grid".to_string(),
            message: format!(
                "every count must be at least 1, got {},{},{}",
                counts[0], counts[1], counts[2]
            ),
        });
    }
    let total = counts[0]
        .checked_mul(counts[1])
        .and_then(|c| c.checked_mul(counts[2]))
        .filter(|&c| c <= MAX_POINTS)
        .ok_or_else(|| Error::InvalidParameter {
            name: "grid".to_string(),
            message: format!(
                "{} × {} × {} points is more than the {MAX_POINTS} allowed",
                counts[0], counts[1], counts[2]
            ),
        })?;
    let coordinate = |k: usize, i: usize| {
        let f = (i as f64 + 0.5) / counts[k] as f64;
        bounds.lo[k] + f * (bounds.hi[k] - bounds.lo[k])
    };
    let mut points = Vec::with_capacity(total);
    for iz in 0..counts[2] {
        for iy in 0..counts[1] {
            for ix in 0..counts[0] {
                points.push([coordinate(0, ix), coordinate(1, iy), coordinate(2, iz)]);
            }
        }
    }
    Ok(points)
}

/// The relative widening of each particle's support radius in the tree walk (see
/// [`Interpolator::new`]): far above the rounding of r/h, far below any physical scale.
const CUT_MARGIN: f64 = 1e-12;

/// The most points of a grid or a points file (10⁸: 2.4 GB of coordinates).
pub const MAX_POINTS: usize = 100_000_000;

/// Reads a text table of points: one point `x y z` per line, fields separated by whitespace or
/// commas, `#` starting a comment (a header line such as `# x y z` is a comment), blank lines
/// ignored. Lines are read within [`Limits::TABLE`].
///
/// # Errors
/// [`Error::Io`] when the file cannot be read; [`Error::Parse`] naming the file and the 1-based
/// line for a line without exactly three fields, a field that is not a number or is not finite
/// (NaN, inf), or the line beyond [`MAX_POINTS`]; [`Error::File`] when the file holds no point.
pub fn read_points(path: &Path) -> Result<Vec<Vec3>> {
    let mut reader = LineReader::open(path, Limits::TABLE)?;
    let mut points = Vec::new();
    while let Some((line_no, line)) = reader.next_line()? {
        let data = line.find('#').map_or(line, |at| &line[..at]).trim();
        if data.is_empty() {
            continue;
        }
        let parse_err = |message: String| Error::Parse {
            path: path.to_path_buf(),
            line: line_no,
            message,
        };
        let fields = split_fields(data);
        if fields.len() != 3 {
            return Err(parse_err(format!(
                "expected 3 fields (x y z), found {}",
                fields.len()
            )));
        }
        if points.len() == MAX_POINTS {
            return Err(parse_err(format!("more than {MAX_POINTS} points")));
        }
        let mut q = [0.0; 3];
        for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
            q[k] = parse_field(fields[k], axis).map_err(parse_err)?;
        }
        points.push(q);
    }
    if points.is_empty() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "no points (expected lines `x y z`)".to_string(),
        });
    }
    Ok(points)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::M4;

    /// A small generator of uniform numbers in [0, 1) (a linear congruential generator's top bits).
    struct Lcg(u64);

    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// `n` random particles in the unit cube with h varying by a factor 10 and every column set.
    fn random_particles(n: usize, seed: u64) -> Particles {
        let mut g = Lcg(seed);
        let mut p = Particles::zeroed(n);
        for i in 0..n {
            p.position[i] = [g.next(), g.next(), g.next()];
            p.mass[i] = 0.5 + g.next();
            p.smoothing_length[i] = 0.02 * 10f64.powf(g.next());
            p.density[i] = 0.5 + 2.0 * g.next();
            p.internal_energy[i] = 1.0 + g.next();
            p.velocity[i] = [g.next() - 0.5, g.next() - 0.5, g.next() - 0.5];
            p.neighbour_count[i] = 40 + (i % 17) as u32;
        }
        p
    }

    fn random_points(n: usize, seed: u64) -> Vec<Vec3> {
        let mut g = Lcg(seed);
        // Some points outside the cube too, where only a few particles reach.
        (0..n)
            .map(|_| {
                [
                    1.4 * g.next() - 0.2,
                    1.4 * g.next() - 0.2,
                    1.4 * g.next() - 0.2,
                ]
            })
            .collect()
    }

    #[test]
    fn tree_sums_match_brute_force() {
        let p = random_particles(3000, 7);
        let points = random_points(500, 11);
        let columns = COLUMNS;
        let fast = interpolate(&p, &M4, &columns, &points).unwrap();
        let slow = interpolate_brute_force(&p, &M4, &columns, &points).unwrap();
        assert_eq!(fast.len(), slow.len());
        let n = columns.len();
        // The scale of each column: the largest |value| over the points, so that the sign changes
        // of the velocities do not make a relative test meaningless where their sum is near 0.
        let scale: Vec<f64> = (0..n)
            .map(|k| (0..points.len()).fold(0.0f64, |a, i| a.max(slow[i * n + k].abs())))
            .collect();
        let mut nonzero = 0;
        for i in 0..points.len() {
            for k in 0..n {
                let (a, b) = (fast[i * n + k], slow[i * n + k]);
                if b != 0.0 {
                    nonzero += 1;
                }
                let tol = 1e-12 * if k < 4 { b.abs() } else { scale[k] };
                assert!(
                    (a - b).abs() <= tol,
                    "point {i}, column {}: tree {a:e}, brute force {b:e}",
                    columns[k].name()
                );
                // No particle is missed: both are zero or neither.
                assert_eq!(
                    a == 0.0,
                    b == 0.0,
                    "point {i}, column {}",
                    columns[k].name()
                );
            }
        }
        assert!(nonzero > points.len() * n / 2, "too few points inside");
    }

    #[test]
    fn single_particle_profile_is_m_w_exactly() {
        let mut p = Particles::zeroed(1);
        p.position[0] = [0.3, -0.2, 0.1];
        p.mass[0] = 2.5;
        p.smoothing_length[0] = 0.7;
        let points: Vec<Vec3> = (0..200)
            .map(|i| [0.3 + 0.0075 * i as f64, -0.2, 0.1])
            .collect();
        let rho = interpolate(&p, &M4, &[Column::Rho], &points).unwrap();
        for (q, &v) in points.iter().zip(&rho) {
            let r = distance2(q, &p.position[0]).sqrt();
            let want = 2.5 * M4.w(r, 0.7);
            assert_eq!(v.to_bits(), want.to_bits(), "r = {r}");
        }
        // The profile reaches 0 at r = 2h and stays there.
        assert!(rho[0] > 0.0);
        assert_eq!(rho[199], 0.0);
    }

    #[test]
    fn lattice_interior_density_is_the_lattice_density() {
        // A simple cubic lattice of spacing a = 1 and unit masses: density 1. h = 1.3 a puts
        // (4/3)π(2.6)³ ≈ 74 sites within 2h.
        let side = 16;
        let mut position = Vec::new();
        for i in 0..side {
            for j in 0..side {
                for k in 0..side {
                    position.push([i as f64, j as f64, k as f64]);
                }
            }
        }
        let n = position.len();
        let mut p = Particles::from_positions_masses(position, vec![1.0; n]).unwrap();
        p.smoothing_length = vec![1.3; n];
        // Points at least 2h = 2.6 from the lattice's faces: an 11³ grid over one unit cell
        // (sites, edge and face centres and the cell centre among them) and random places.
        let mut g = Lcg(3);
        let mut points = Vec::new();
        for i in 0..11 {
            for j in 0..11 {
                for k in 0..11 {
                    points.push([
                        7.0 + 0.1 * i as f64,
                        7.0 + 0.1 * j as f64,
                        7.0 + 0.1 * k as f64,
                    ]);
                }
            }
        }
        for _ in 0..200 {
            points.push([
                3.0 + 9.0 * g.next(),
                3.0 + 9.0 * g.next(),
                3.0 + 9.0 * g.next(),
            ]);
        }
        let rho = interpolate(&p, &M4, &[Column::Rho], &points).unwrap();
        let worst = rho.iter().fold(0.0f64, |a, &r| a.max((r - 1.0).abs()));
        // The M4 kernel's sum over a simple cubic lattice at h = 1.3a departs from the lattice
        // density by a fixed pattern over the unit cell (measured here: −2.74e-3 at a site,
        // +4.35e-3 at the cell centre, the extremes of the 11³ sample). The tolerance allows
        // 6e-3, a margin of 38 %, and stays far below what one missed nearest neighbour would
        // cost (m W(a, 1.3a) ≈ 0.066).
        assert!(worst < 6e-3, "largest |ρ − 1| = {worst:e}");
    }

    #[test]
    fn far_point_gives_exactly_zero() {
        let p = random_particles(500, 5);
        let points = [[10.0, 0.5, 0.5], [-3.0, -3.0, -3.0], [0.5, 0.5, 1e6]];
        let v = interpolate(&p, &M4, &COLUMNS, &points).unwrap();
        assert!(v.iter().all(|&x| x.to_bits() == 0), "{v:?}");
    }

    #[test]
    fn interpolant_of_a_constant_is_the_shepard_sum() {
        let mut p = random_particles(2000, 9);
        let points = random_points(300, 13);
        // u = c for every particle: the interpolant is c Σ_j (m_j/ρ_j) W_j, the normalisation
        // (Shepard) sum, computed here on its own from the particles.
        let c = 3.25;
        p.internal_energy.iter_mut().for_each(|u| *u = c);
        let u = interpolate(&p, &M4, &[Column::U], &points).unwrap();
        for (q, &v) in points.iter().zip(&u) {
            let shepard: f64 = (0..p.len())
                .map(|j| {
                    let r = distance2(q, &p.position[j]).sqrt();
                    p.mass[j] / p.density[j] * M4.w(r, p.smoothing_length[j])
                })
                .sum();
            let want = c * shepard;
            assert!((v - want).abs() <= 1e-12 * want.abs(), "{v:e} vs {want:e}");
        }
    }

    #[test]
    fn threads_give_identical_bits() {
        let p = random_particles(4000, 17);
        let points = random_points(2000, 19);
        let run = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| interpolate(&p, &M4, &COLUMNS, &points).unwrap())
        };
        let one = run(1);
        for threads in [2, 3, 8] {
            let many = run(threads);
            assert!(
                one.iter()
                    .zip(&many)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{threads} threads differ from 1"
            );
        }
    }

    #[test]
    fn other_columns_need_densities() {
        let mut p = random_particles(50, 1);
        p.density[7] = 0.0;
        // rho itself needs none.
        assert!(interpolate(&p, &M4, &[Column::Rho], &[[0.5; 3]]).is_ok());
        let e = interpolate(&p, &M4, &[Column::Rho, Column::Vx], &[[0.5; 3]]).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, Error::InvalidParameter { .. }), "{msg}");
        assert!(
            msg.contains("column vx") && msg.contains("particle 7"),
            "{msg}"
        );
    }

    #[test]
    fn bad_points_and_particles_are_refused() {
        let p = random_particles(50, 1);
        let e = interpolate(&p, &M4, &[Column::Rho], &[[0.5; 3], [0.1, f64::NAN, 0.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("point 1") && e.contains("y = NaN"), "{e}");
        let mut q = p.clone();
        q.smoothing_length[3] = 0.0;
        let e = interpolate(&q, &M4, &[Column::Rho], &[[0.5; 3]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("particle 3") && e.contains("h = 0"), "{e}");
        let e = interpolate(&Particles::new(), &M4, &[Column::Rho], &[[0.5; 3]]).unwrap_err();
        assert!(e.to_string().contains("no particles"), "{e}");
    }

    #[test]
    fn column_names() {
        assert_eq!(parse_column("rho").unwrap(), Column::Rho);
        assert_eq!(parse_column("vz").unwrap(), Column::Vz);
        let e = parse_column("foo").unwrap_err().to_string();
        assert!(e.contains("'foo'") && e.contains("rho, m, h, u"), "{e}");
        let e = parse_column("x").unwrap_err().to_string();
        assert!(e.contains("coordinates"), "{e}");
    }

    #[test]
    fn grid_is_cell_centres_x_fastest() {
        let b = Aabb {
            lo: [0.0, 0.0, -1.0],
            hi: [2.0, 1.0, 1.0],
        };
        let g = grid_points([2, 1, 2], b).unwrap();
        assert_eq!(
            g,
            vec![
                [0.5, 0.5, -0.5],
                [1.5, 0.5, -0.5],
                [0.5, 0.5, 0.5],
                [1.5, 0.5, 0.5]
            ]
        );
        let e = grid_points([2, 0, 2], b).unwrap_err().to_string();
        assert!(e.contains("parameter grid"), "{e}");
        let e = grid_points([usize::MAX, 2, 2], b).unwrap_err().to_string();
        assert!(e.contains("more than"), "{e}");
        let flat = Aabb {
            lo: [0.0, 1.0, 0.0],
            hi: [1.0, 1.0, 1.0],
        };
        let e = grid_points([2, 2, 2], flat).unwrap_err().to_string();
        assert!(e.contains("parameter box") && e.contains("ymax"), "{e}");
    }

    #[test]
    fn points_file_errors_name_file_and_line() {
        let dir = std::env::temp_dir().join(format!("starsph-points-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.txt");
        std::fs::write(&good, "# x y z\n0 0 0\n\n1, 2, 3 # a comment\n4e-1 5 6\n").unwrap();
        assert_eq!(
            read_points(&good).unwrap(),
            vec![[0.0; 3], [1.0, 2.0, 3.0], [0.4, 5.0, 6.0]]
        );
        for (text, line, needle) in [
            ("# x y z\n0 0 0\n1 2\n", 3, "expected 3 fields"),
            ("0 0 0\n1 nan 2\n", 2, "column y: value nan is not finite"),
            ("0 0 abc\n", 1, "column z: `abc` is not a number"),
        ] {
            let f = dir.join("bad.txt");
            std::fs::write(&f, text).unwrap();
            let e = read_points(&f).unwrap_err();
            assert!(
                matches!(e, Error::Parse { line: l, .. } if l == line),
                "{e}"
            );
            let msg = e.to_string();
            assert!(msg.contains("bad.txt") && msg.contains(needle), "{msg}");
        }
        let f = dir.join("empty.txt");
        std::fs::write(&f, "# x y z\n").unwrap();
        assert!(read_points(&f)
            .unwrap_err()
            .to_string()
            .contains("no points"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
