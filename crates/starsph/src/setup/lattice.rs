//! Regular lattices filling a box: simple cubic (sc), body-centred cubic (bcc), face-centred cubic
//! (fcc) and hexagonal close-packed (hcp), with equal masses and total mass equal to the box volume,
//! so that the density is ρ = 1.
//!
//! ## Cells and spacing
//! The box is tiled by m_x × m_y × m_z whole unit cells, so the lattice is periodic with the box as
//! its period: the nearest image across a face is exactly as far as the nearest neighbour inside.
//! The cell edge along axis k is L_k / m_k. Where the box shape does not match a whole number of
//! ideal cells, the cells are stretched slightly (by less than one cell over the box) and the
//! lattice is then not exactly cubic (or exactly hcp). Boxes whose shape does fit — a cube for sc,
//! bcc and fcc — get the same cell count on every axis and so an exact lattice.
//!
//! | lattice | basis | ideal cell (a = cubic edge or hcp nearest-neighbour distance) | nearest-neighbour distance d | number density n | neighbours at d |
//! |---|---|---|---|---|---|
//! | sc  | 1 | a × a × a | a | 1/a³ = 1/d³ | 6 |
//! | bcc | 2 | a × a × a | a√3/2 | 2/a³ = (3√3/4)/d³ | 8 |
//! | fcc | 4 | a × a × a | a/√2 | 4/a³ = √2/d³ | 12 |
//! | hcp | 4 | a × √3 a × c, c = √(8/3) a | a | √2/a³ = √2/d³ | 12 |
//!
//! So d = C n^{-1/3} with C = 1 (sc), 2^{1/3}√3/2 ≈ 1.1225 (bcc) and 2^{1/6} ≈ 1.1225 (fcc, hcp);
//! [`LatticeKind::nearest_neighbour_distance`] evaluates it. With ρ = 1 and m = V/N the number
//! density is n = N/V = 1/m, so the dimensionless smoothing length of `docs/VALIDATION.md` is
//! η = h n^{1/3} = h (N/V)^{1/3}.
//!
//! The hcp cell is the orthorhombic (rectangular) cell of the hexagonal lattice: layer A at z = 0
//! holds (0, 0) and (a/2, √3a/2); layer B at z = c/2 is shifted by (a/2, √3a/6). Stacking is ABAB
//! along z, and c/2 = √(2/3) a is the ideal layer spacing of close packing.
//!
//! ## Placement
//! Every face of the box lies midway between two lattice planes, so no particle sits on a face and
//! the lattice is symmetric about the box centre: the sc site is the cell centre; bcc and fcc sites
//! sit at fractional coordinates 1/4 and 3/4; hcp sites at x ∈ {1/4, 3/4}, y ∈ {1/6, 1/3, 2/3, 5/6},
//! z ∈ {1/4, 3/4} of the cell.

use std::fmt;
use std::str::FromStr;

use super::{check_addressable, check_particle_count, validate_box};
use super::{Demand, SetUp};
use crate::budget::MemoryBudget;
use crate::error::{Error, Result};
use crate::math::{Aabb, Vec3};
use crate::params::{at_least_one, non_negative, positive_above, RunParameters};
use crate::particles::Particles;
use serde::Deserialize;
use std::path::Path;

/// Which lattice to build.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum LatticeKind {
    /// Simple cubic: one site per cubic cell.
    Sc,
    /// Body-centred cubic: two sites per cubic cell.
    Bcc,
    /// Face-centred cubic (cubic close packing): four sites per cubic cell.
    Fcc,
    /// Hexagonal close packing: four sites per orthorhombic a × √3a × √(8/3)a cell.
    Hcp,
}

/// √3, the y/x aspect of the orthorhombic hcp cell.
const SQRT_3: f64 = 1.732_050_807_568_877_2;
/// √(8/3), the ideal c/a of hcp.
const SQRT_8_3: f64 = 1.632_993_161_855_452;

impl LatticeKind {
    /// Every kind, in the order sc, bcc, fcc, hcp.
    pub const ALL: [LatticeKind; 4] = [
        LatticeKind::Sc,
        LatticeKind::Bcc,
        LatticeKind::Fcc,
        LatticeKind::Hcp,
    ];

    /// The name used on the command line and by [`Display`](fmt::Display): `sc`, `bcc`, `fcc`, `hcp`.
    pub fn name(self) -> &'static str {
        match self {
            LatticeKind::Sc => "sc",
            LatticeKind::Bcc => "bcc",
            LatticeKind::Fcc => "fcc",
            LatticeKind::Hcp => "hcp",
        }
    }

    /// Sites per unit cell: 1 (sc), 2 (bcc), 4 (fcc, hcp).
    pub fn basis_size(self) -> usize {
        self.basis().len()
    }

    /// Edge lengths of the ideal unit cell in units of its x edge: (1, 1, 1) for the cubic
    /// lattices, (1, √3, √(8/3)) for hcp.
    pub fn cell_aspect(self) -> Vec3 {
        match self {
            LatticeKind::Sc | LatticeKind::Bcc | LatticeKind::Fcc => [1.0, 1.0, 1.0],
            LatticeKind::Hcp => [1.0, SQRT_3, SQRT_8_3],
        }
    }

    /// Number of nearest neighbours of each site: 6 (sc), 8 (bcc), 12 (fcc, hcp).
    pub fn coordination_number(self) -> usize {
        match self {
            LatticeKind::Sc => 6,
            LatticeKind::Bcc => 8,
            LatticeKind::Fcc | LatticeKind::Hcp => 12,
        }
    }

    /// Nearest-neighbour distance of the ideal lattice at number density `number_density`
    /// (sites per unit volume): d = C n^{-1/3}, C = 1 (sc), 2^{1/3}√3/2 (bcc), 2^{1/6} (fcc, hcp).
    pub fn nearest_neighbour_distance(self, number_density: f64) -> f64 {
        let c = match self {
            LatticeKind::Sc => 1.0,
            LatticeKind::Bcc => 2f64.cbrt() * SQRT_3 / 2.0,
            LatticeKind::Fcc | LatticeKind::Hcp => 2f64.powf(1.0 / 6.0),
        };
        c / number_density.cbrt()
    }

    /// Number density of the ideal lattice whose nearest-neighbour distance is `distance`
    /// (inverse of [`nearest_neighbour_distance`](Self::nearest_neighbour_distance)).
    pub fn number_density(self, distance: f64) -> f64 {
        let c = self.nearest_neighbour_distance(1.0);
        (c / distance).powi(3)
    }

    /// Fractional coordinates of the sites in one cell, already offset so that the box faces lie
    /// midway between lattice planes (see the module docs).
    pub(crate) fn basis(self) -> &'static [Vec3] {
        const SC: [Vec3; 1] = [[0.5, 0.5, 0.5]];
        const BCC: [Vec3; 2] = [[0.25, 0.25, 0.25], [0.75, 0.75, 0.75]];
        const FCC: [Vec3; 4] = [
            [0.25, 0.25, 0.25],
            [0.75, 0.75, 0.25],
            [0.75, 0.25, 0.75],
            [0.25, 0.75, 0.75],
        ];
        // Unshifted: A = (0, 0, 0), (1/2, 1/2, 0); B = (1/2, 1/6, 1/2), (0, 2/3, 1/2); shift (1/4, 1/6, 1/4).
        const HCP: [Vec3; 4] = [
            [0.25, 1.0 / 6.0, 0.25],
            [0.75, 2.0 / 3.0, 0.25],
            [0.75, 1.0 / 3.0, 0.75],
            [0.25, 5.0 / 6.0, 0.75],
        ];
        match self {
            LatticeKind::Sc => &SC,
            LatticeKind::Bcc => &BCC,
            LatticeKind::Fcc => &FCC,
            LatticeKind::Hcp => &HCP,
        }
    }
}

impl fmt::Display for LatticeKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for LatticeKind {
    type Err = Error;

    /// Parses `sc`, `bcc`, `fcc` or `hcp` (any case).
    fn from_str(s: &str) -> Result<Self> {
        LatticeKind::ALL
            .into_iter()
            .find(|k| k.name().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| Error::InvalidParameter {
                name: "lattice".into(),
                message: format!("unknown lattice '{s}'; choose one of sc, bcc, fcc, hcp"),
            })
    }
}

/// Total site count basis × m_x × m_y × m_z, or `None` on overflow.
fn site_count(kind: LatticeKind, cells: [usize; 3]) -> Option<usize> {
    kind.basis_size()
        .checked_mul(cells[0])?
        .checked_mul(cells[1])?
        .checked_mul(cells[2])
}

/// The cell counts per axis that [`lattice`] uses for about `n_target` sites in `bounds`.
///
/// From the ideal cell edge a, with basis · V / (a³ · aspect_x aspect_y aspect_z) = n_target, each
/// axis may take ⌊L_k/(a aspect_k)⌋ or ⌈L_k/(a aspect_k)⌉ cells (at least 1); of those 8 choices
/// the one whose site count is closest to `n_target` wins, ties going to the least stretched
/// cell. Where the ideal counts are equal on every axis (a cube for sc, bcc and fcc) only equal
/// counts are considered, so the lattice stays exactly cubic; the count may then miss `n_target`
/// by up to about 3/m of it (m cells per axis).
///
/// # Errors
/// [`Error::InvalidParameter`] naming `particles` (`n_target == 0`, or a count too large to
/// represent) or `box`.
pub fn lattice_cell_counts(kind: LatticeKind, n_target: usize, bounds: Aabb) -> Result<[usize; 3]> {
    if n_target == 0 {
        return Err(Error::InvalidParameter {
            name: "particles".into(),
            message: "need at least one particle".into(),
        });
    }
    let extent = validate_box(&bounds)?;
    let aspect = kind.cell_aspect();
    let volume = extent[0] * extent[1] * extent[2];
    let basis = kind.basis_size() as f64;
    let cell_edge = (basis * volume / (n_target as f64 * aspect[0] * aspect[1] * aspect[2])).cbrt();
    let mut ideal: Vec3 = std::array::from_fn(|k| extent[k] / (cell_edge * aspect[k]));
    // An axis thinner than one ideal cell gets one cell; the cell edge is then solved again over
    // the other axes (basis · Π_free L_k / (a aspect_k) = n_target), so that the count stays near
    // n_target instead of keeping every plane of the other axes.
    let mut thin = [false; 3];
    while (0..3).any(|k| !thin[k] && ideal[k] < 1.0) {
        for k in 0..3 {
            thin[k] |= ideal[k] < 1.0;
        }
        let free: Vec<usize> = (0..3).filter(|&k| !thin[k]).collect();
        let area: f64 = free.iter().map(|&k| extent[k] / aspect[k]).product();
        let edge = (basis * area / n_target as f64).powf(1.0 / free.len().max(1) as f64);
        ideal = std::array::from_fn(|k| {
            if thin[k] {
                1.0
            } else {
                extent[k] / (edge * aspect[k])
            }
        });
    }
    let too_many = || {
        Error::InvalidParameter {
        name: "particles".into(),
        message: format!("{n_target} particles in a box of edges {extent:?} need more lattice cells than can be counted"),
    }
    };
    // Cells per axis, rounded down and up; the f64 → usize cast saturates, the check below catches it.
    let mut options = [[0usize; 2]; 3];
    for k in 0..3 {
        if !(ideal[k].is_finite() && ideal[k] < 1e15) {
            return Err(too_many());
        }
        options[k] = [
            (ideal[k].floor() as usize).max(1),
            (ideal[k].ceil() as usize).max(1),
        ];
    }
    let equal_axes = (ideal[1] - ideal[0]).abs() <= 1e-9 * ideal[0]
        && (ideal[2] - ideal[0]).abs() <= 1e-9 * ideal[0];
    let stretch = |cells: [usize; 3]| {
        (0..3)
            .map(|k| (cells[k] as f64 / ideal[k]).ln().abs())
            .fold(0.0, f64::max)
    };

    let mut best: Option<([usize; 3], usize, f64)> = None;
    for pick in 0..8usize {
        let choice = [pick & 1, (pick >> 1) & 1, (pick >> 2) & 1];
        if equal_axes && !(choice[0] == choice[1] && choice[1] == choice[2]) {
            continue;
        }
        let cells: [usize; 3] = std::array::from_fn(|k| options[k][choice[k]]);
        let Some(count) = site_count(kind, cells) else {
            continue;
        };
        let miss = count.abs_diff(n_target);
        let s = stretch(cells);
        let better = match best {
            None => true,
            Some((_, best_miss, best_s)) => miss < best_miss || (miss == best_miss && s < best_s),
        };
        if better {
            best = Some((cells, miss, s));
        }
    }
    best.map(|(cells, _, _)| cells).ok_or_else(too_many)
}

/// The sites of a `kind` lattice of `resolution` unit cells per unit length within `radius` of the
/// origin (r ≤ radius), equal masses for ρ = 1, every other field zeroed. The lattice is built in a
/// box [−L, L]³ with the origin at a cell corner, so sc, bcc and fcc spheres are symmetric under
/// x → −x (each axis) and their centre of mass is the origin to round-off.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `initial.resolution` (0, or too many cells) or
/// `initial.radius` (not finite and > 0, or too small to hold a site).
pub fn lattice_sphere(kind: LatticeKind, resolution: usize, radius: f64) -> Result<Particles> {
    let bad = |name: &str, message: String| Error::InvalidParameter {
        name: name.into(),
        message,
    };
    if !(radius.is_finite() && radius > 0.0) {
        return Err(bad(
            "initial.radius",
            format!("must be a finite number > 0, got {radius}"),
        ));
    }
    if resolution == 0 {
        return Err(bad("initial.resolution", "must be at least 1".into()));
    }
    // Half the cells on either side of the origin, one more than the radius needs, so that the
    // origin is a cell corner and every site within the radius has its mirror image in the box.
    let aspect = kind.cell_aspect();
    let edge: [f64; 3] = std::array::from_fn(|k| aspect[k] / resolution as f64);
    let half_cells: [f64; 3] = std::array::from_fn(|k| (radius / edge[k]).ceil() + 1.0);
    if half_cells.iter().any(|&c| !(c.is_finite() && c < 1e6)) {
        return Err(bad(
            "initial.resolution",
            format!("{resolution} cells per unit length over radius {radius} is too many"),
        ));
    }
    // The whole cube of cells is built before the sphere is cut from it.
    MemoryBudget::process()?.check_particles(
        "initial.resolution",
        &resolution,
        lattice_sphere_sites(kind, resolution, radius),
    )?;
    let cells: [usize; 3] = std::array::from_fn(|k| 2 * half_cells[k] as usize);
    let half: [f64; 3] = std::array::from_fn(|k| half_cells[k] * edge[k]);
    let cube = lattice_cells(
        kind,
        cells,
        Aabb {
            lo: half.map(|h| -h),
            hi: half,
        },
    )?;
    let r2_max = radius * radius;
    let (position, mass): (Vec<_>, Vec<_>) = cube
        .position
        .iter()
        .zip(&cube.mass)
        .filter(|(x, _)| x.iter().map(|c| c * c).sum::<f64>() <= r2_max)
        .map(|(x, m)| (*x, *m))
        .unzip();
    if position.is_empty() {
        return Err(bad("initial.radius", format!("the sphere of radius {radius} holds no lattice site; make it larger than the lattice spacing")));
    }
    Particles::from_positions_masses(position, mass)
}

/// The sites of the cube of cells that [`lattice_sphere`] builds before it cuts the sphere:
/// basis × Π 2 (⌈radius / edge_k⌉ + 1), edge_k = aspect_k / resolution (a float: it may exceed
/// every integer type).
pub(crate) fn lattice_sphere_sites(kind: LatticeKind, resolution: usize, radius: f64) -> f64 {
    let aspect = kind.cell_aspect();
    aspect
        .iter()
        .map(|a| 2.0 * ((radius * resolution as f64 / a).ceil() + 1.0))
        .product::<f64>()
        * kind.basis_size() as f64
}

/// A lattice of about `n_target` sites filling `bounds`, ρ = 1: [`lattice_cells`] with the cell
/// counts of [`lattice_cell_counts`]. The exact count is `particles.len()`.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `particles` or `box`; [`Error::Budget`] naming `particles`
/// when they do not fit the process-wide [`MemoryBudget`].
pub fn lattice(kind: LatticeKind, n_target: usize, bounds: Aabb) -> Result<Particles> {
    if n_target > 0 {
        check_particle_count(n_target, "particles")?;
    }
    let cells = lattice_cell_counts(kind, n_target, bounds)?;
    lattice_cells(kind, cells, bounds)
}

/// The lattice of exactly `cells[0] × cells[1] × cells[2]` unit cells tiling `bounds`
/// (basis × Π cells sites), cell edge `L_k / cells[k]` along axis k, equal masses V/N (ρ = 1),
/// every other field zeroed. Sites are ordered cell by cell, x fastest, then the basis.
///
/// For an exact hcp lattice give a box whose edges are in the ratio
/// `cells[0] : √3 cells[1] : √(8/3) cells[2]`.
///
/// # Errors
/// [`Error::InvalidParameter`] naming `cells` (a zero count, or a total that overflows) or `box`.
pub fn lattice_cells(kind: LatticeKind, cells: [usize; 3], bounds: Aabb) -> Result<Particles> {
    let extent = validate_box(&bounds)?;
    if cells.contains(&0) {
        return Err(Error::InvalidParameter {
            name: "cells".into(),
            message: format!("every axis needs at least one cell, got {cells:?}"),
        });
    }
    let n = site_count(kind, cells).ok_or_else(|| Error::InvalidParameter {
        name: "cells".into(),
        message: format!(
            "{cells:?} cells of {} sites overflow the particle count",
            kind.basis_size()
        ),
    })?;
    check_addressable(n, "cells")?;
    MemoryBudget::process()?.check_particles("cells", &format!("{cells:?}"), n as f64)?;
    let cell_edge: Vec3 = std::array::from_fn(|k| extent[k] / cells[k] as f64);
    let mut position = Vec::with_capacity(n);
    for iz in 0..cells[2] {
        for iy in 0..cells[1] {
            for ix in 0..cells[0] {
                let index = [ix as f64, iy as f64, iz as f64];
                for site in kind.basis() {
                    position.push(std::array::from_fn(|k| {
                        bounds.lo[k] + (index[k] + site[k]) * cell_edge[k]
                    }));
                }
            }
        }
    }
    let volume = extent[0] * extent[1] * extent[2];
    let mass = vec![volume / n as f64; n];
    Particles::from_positions_masses(position, mass)
}

/// `kind = "lattice"`: a lattice filling the boundary box (`[boundary] lo, hi` required), at rest,
/// uniform density and internal energy.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct LatticeSetup {
    /// sc | bcc | fcc | hcp.
    pub lattice: LatticeKind,
    /// Approximate particle count.
    pub particles: usize,
    /// Density.
    #[serde(default = "one")]
    pub density: f64,
    /// Specific internal energy.
    pub internal_energy: f64,
}

pub(crate) fn one() -> f64 {
    1.0
}

impl SetUp for LatticeSetup {
    fn validate(&self, run: &RunParameters) -> Result<()> {
        at_least_one("initial.particles", self.particles)?;
        positive_above("initial.density", self.density, 0.0)?;
        non_negative("initial.internal_energy", self.internal_energy)?;
        run.boundary_box("a lattice")?;
        Ok(())
    }

    fn demand(&self, _run: &RunParameters) -> Option<Demand> {
        Some(Demand::new(
            "initial.particles",
            self.particles,
            self.particles as f64,
        ))
    }

    fn build(&self, run: &RunParameters, _base: &Path) -> Result<Particles> {
        let mut p = lattice(self.lattice, self.particles, run.boundary_box("a lattice")?)?;
        for m in p.mass.iter_mut() {
            *m *= self.density;
        }
        p.internal_energy.fill(self.internal_energy);
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::distance2;

    fn cube(l: f64) -> Aabb {
        Aabb {
            lo: [-0.3 * l; 3],
            hi: [0.7 * l; 3],
        }
    }

    /// A box holding an exact hcp lattice of `cells` with nearest-neighbour distance `a`.
    fn hcp_box(cells: [usize; 3], a: f64) -> Aabb {
        let aspect = LatticeKind::Hcp.cell_aspect();
        Aabb {
            lo: [1.0, -2.0, 0.5],
            hi: std::array::from_fn(|k| [1.0, -2.0, 0.5][k] + cells[k] as f64 * aspect[k] * a),
        }
    }

    /// Squared minimum-image distance in a periodic box of edges `e`.
    fn periodic_distance2(p: &Vec3, q: &Vec3, e: &Vec3) -> f64 {
        (0..3)
            .map(|k| {
                let d = (p[k] - q[k]).abs();
                let d = d.min(e[k] - d);
                d * d
            })
            .sum()
    }

    /// Smallest pair distance, brute force over all pairs, open or periodic.
    fn min_distance(p: &Particles, periodic: Option<Vec3>) -> f64 {
        let mut best = f64::INFINITY;
        for i in 0..p.len() {
            for j in 0..i {
                let r2 = match periodic {
                    Some(e) => periodic_distance2(&p.position[i], &p.position[j], &e),
                    None => distance2(&p.position[i], &p.position[j]),
                };
                best = best.min(r2);
            }
        }
        best.sqrt()
    }

    /// Number of other sites of `i` at distance `d` (relative tolerance 1e-9), minimum image.
    fn shell_count(p: &Particles, i: usize, d: f64, e: &Vec3) -> usize {
        (0..p.len())
            .filter(|&j| {
                j != i
                    && (periodic_distance2(&p.position[i], &p.position[j], e).sqrt() - d).abs()
                        < 1e-9 * d
            })
            .count()
    }

    /// Small exact lattices of each kind with their theoretical nearest-neighbour distance.
    fn exact_lattices() -> Vec<(LatticeKind, Particles, Aabb, f64)> {
        let l = 2.0;
        let m = 4;
        let a = l / m as f64;
        let hcp_cells = [4, 3, 3];
        let hb = hcp_box(hcp_cells, 0.7);
        vec![
            (
                LatticeKind::Sc,
                lattice_cells(LatticeKind::Sc, [m; 3], cube(l)).unwrap(),
                cube(l),
                a,
            ),
            (
                LatticeKind::Bcc,
                lattice_cells(LatticeKind::Bcc, [m; 3], cube(l)).unwrap(),
                cube(l),
                a * 3f64.sqrt() / 2.0,
            ),
            (
                LatticeKind::Fcc,
                lattice_cells(LatticeKind::Fcc, [m; 3], cube(l)).unwrap(),
                cube(l),
                a / 2f64.sqrt(),
            ),
            (
                LatticeKind::Hcp,
                lattice_cells(LatticeKind::Hcp, hcp_cells, hb).unwrap(),
                hb,
                0.7,
            ),
        ]
    }

    #[test]
    fn names_round_trip_and_bad_name_lists_choices() {
        for k in LatticeKind::ALL {
            assert_eq!(k.to_string().parse::<LatticeKind>().unwrap(), k);
        }
        assert_eq!("FCC".parse::<LatticeKind>().unwrap(), LatticeKind::Fcc);
        match "bbc".parse::<LatticeKind>() {
            Err(Error::InvalidParameter { name, message }) => {
                assert_eq!(name, "lattice");
                for choice in ["sc", "bcc", "fcc", "hcp", "bbc"] {
                    assert!(message.contains(choice), "{message}");
                }
            }
            other => panic!("expected InvalidParameter, got {other:?}"),
        }
    }

    #[test]
    fn counts_are_basis_times_cells() {
        for m in 1..5 {
            let b = cube(1.0);
            assert_eq!(
                lattice_cells(LatticeKind::Sc, [m; 3], b).unwrap().len(),
                m * m * m
            );
            assert_eq!(
                lattice_cells(LatticeKind::Bcc, [m; 3], b).unwrap().len(),
                2 * m * m * m
            );
            assert_eq!(
                lattice_cells(LatticeKind::Fcc, [m; 3], b).unwrap().len(),
                4 * m * m * m
            );
            assert_eq!(
                lattice_cells(LatticeKind::Hcp, [m, m + 1, 2], b)
                    .unwrap()
                    .len(),
                4 * m * (m + 1) * 2
            );
        }
    }

    #[test]
    fn inside_box_mass_is_volume_and_symmetric_about_centre() {
        for (kind, p, b, _) in exact_lattices() {
            p.check_lengths().unwrap();
            let e = b.extent();
            let volume = e[0] * e[1] * e[2];
            let total: f64 = p.mass.iter().sum();
            assert!(
                (total - volume).abs() < 1e-12 * volume,
                "{kind}: mass {total} vs volume {volume}"
            );
            let mut sum = [0.0; 3];
            for x in &p.position {
                for k in 0..3 {
                    assert!(
                        x[k] > b.lo[k] && x[k] < b.hi[k],
                        "{kind}: {x:?} outside {b:?}"
                    );
                    sum[k] += x[k];
                }
            }
            for k in 0..3 {
                let centre = 0.5 * (b.lo[k] + b.hi[k]);
                assert!(
                    (sum[k] / p.len() as f64 - centre).abs() < 1e-12 * e[k],
                    "{kind}: axis {k}"
                );
            }
        }
    }

    #[test]
    fn nearest_neighbour_distance_brute_force_open_and_periodic() {
        for (kind, p, b, d) in exact_lattices() {
            let e = b.extent();
            let open = min_distance(&p, None);
            let periodic = min_distance(&p, Some(e));
            assert!((open - d).abs() < 1e-12 * d, "{kind}: open {open} vs {d}");
            assert!(
                (periodic - d).abs() < 1e-12 * d,
                "{kind}: periodic {periodic} vs {d}"
            );
            let n = p.len() as f64 / (e[0] * e[1] * e[2]);
            assert!(
                (kind.nearest_neighbour_distance(n) - d).abs() < 1e-12 * d,
                "{kind}: formula"
            );
            assert!(
                (kind.number_density(d) - n).abs() < 1e-12 * n,
                "{kind}: inverse formula"
            );
            // With the box as period every site has the full shell of nearest neighbours.
            for i in 0..p.len() {
                assert_eq!(
                    shell_count(&p, i, d, &e),
                    kind.coordination_number(),
                    "{kind}: site {i}"
                );
            }
        }
    }

    #[test]
    fn hcp_is_not_fcc() {
        // In hcp each site has the two sites straight above and below at c = √(8/3) d;
        // fcc has no neighbour at that distance (its shells are d, √2 d, √3 d, 2 d).
        for (kind, p, b, d) in exact_lattices() {
            let c = SQRT_8_3 * d;
            let expected = if kind == LatticeKind::Hcp { 2 } else { 0 };
            if matches!(kind, LatticeKind::Hcp | LatticeKind::Fcc) {
                for i in 0..p.len() {
                    assert_eq!(
                        shell_count(&p, i, c, &b.extent()),
                        expected,
                        "{kind}: site {i}"
                    );
                }
            }
        }
    }

    #[test]
    fn target_count_on_a_cube_keeps_the_lattice_cubic() {
        let b = cube(3.0);
        for kind in [LatticeKind::Sc, LatticeKind::Bcc, LatticeKind::Fcc] {
            let basis = kind.basis_size();
            for m in [3usize, 10, 17] {
                assert_eq!(
                    lattice_cell_counts(kind, basis * m * m * m, b).unwrap(),
                    [m; 3],
                    "{kind} m = {m}"
                );
            }
            for target in [500usize, 900, 1165, 12_345, 99_999] {
                let cells = lattice_cell_counts(kind, target, b).unwrap();
                assert!(
                    cells[0] == cells[1] && cells[1] == cells[2],
                    "{kind}: {cells:?}"
                );
                let m = cells[0];
                let miss = (basis * m * m * m).abs_diff(target);
                // No other cubic lattice is closer to the target.
                for other in [m - 1, m + 1] {
                    assert!(
                        miss <= (basis * other * other * other).abs_diff(target),
                        "{kind}: target {target}, m = {m}"
                    );
                }
            }
        }
    }

    #[test]
    fn target_count_in_other_boxes_is_close_and_nearly_isotropic() {
        let boxes = [
            Aabb {
                lo: [0.0; 3],
                hi: [2.0, 1.0, 1.0],
            },
            Aabb {
                lo: [-1.0, 0.0, 0.0],
                hi: [1.0, 0.3, 0.7],
            },
            cube(1.0),
        ];
        for kind in LatticeKind::ALL {
            for b in boxes {
                if b == cube(1.0) && kind != LatticeKind::Hcp {
                    continue; // exactly cubic there, tested above
                }
                for target in [10_000usize, 100_000] {
                    let p = lattice(kind, target, b).unwrap();
                    let rel = (p.len() as f64 - target as f64).abs() / target as f64;
                    assert!(
                        rel < 0.06,
                        "{kind} in {b:?}: {} sites for {target}",
                        p.len()
                    );
                    let cells = lattice_cell_counts(kind, target, b).unwrap();
                    let e = b.extent();
                    let aspect = kind.cell_aspect();
                    let edges: Vec<f64> =
                        (0..3).map(|k| e[k] / cells[k] as f64 / aspect[k]).collect();
                    let (lo, hi) = edges.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), &x| {
                        (lo.min(x), hi.max(x))
                    });
                    assert!(hi / lo < 1.25, "{kind} in {b:?}: cell edges {edges:?}");
                    let total: f64 = p.mass.iter().sum();
                    assert!((total - e[0] * e[1] * e[2]).abs() < 1e-9);
                }
            }
        }
    }

    #[test]
    fn a_box_thinner_than_the_spacing_gets_about_the_asked_count() {
        // 500 sites in a 1 × 1 × 10⁻⁶ box: one cell across z, the rest spread over x and y
        // (every plane of a 3-d spacing would be about 10⁶ sites).
        let slab = Aabb {
            lo: [0.0; 3],
            hi: [1.0, 1.0, 1e-6],
        };
        let needle = Aabb {
            lo: [0.0; 3],
            hi: [1.0, 1e-6, 1e-6],
        };
        for kind in LatticeKind::ALL {
            for (b, target) in [(slab, 500usize), (needle, 500), (slab, 20_000)] {
                let cells = lattice_cell_counts(kind, target, b).unwrap();
                let n = lattice(kind, target, b).unwrap().len();
                let rel = (n as f64 - target as f64).abs() / target as f64;
                assert!(
                    rel < 0.2,
                    "{kind} in {b:?}: {n} sites ({cells:?}) for {target}"
                );
            }
            // A box thinner than the spacing on every axis: one cell.
            let speck = Aabb {
                lo: [0.0; 3],
                hi: [1e-6; 3],
            };
            assert_eq!(lattice_cell_counts(kind, 1, speck).unwrap(), [1, 1, 1]);
        }
        // A box that fits the spacing keeps its cell counts (the 3-d formula).
        assert_eq!(
            lattice_cell_counts(LatticeKind::Sc, 1000, cube(1.0)).unwrap(),
            [10; 3]
        );
    }

    #[test]
    fn counts_over_the_memory_budget_are_refused_before_allocating() {
        let b = cube(1.0);
        // 10¹² sites: more than the tree can index, refused whatever the memory.
        match lattice(LatticeKind::Fcc, 1_000_000_000_000, b) {
            Err(Error::Budget { name, .. }) => assert_eq!(name, "particles"),
            other => panic!("{other:?}"),
        }
        match lattice_cells(LatticeKind::Fcc, [10_000; 3], b) {
            Err(Error::Budget { name, value, .. }) => {
                assert_eq!(name, "cells");
                assert_eq!(value, "[10000, 10000, 10000]");
            }
            other => panic!("{other:?}"),
        }
        match lattice_sphere(LatticeKind::Fcc, 100_000, 1.0) {
            Err(Error::Budget { name, .. }) => assert_eq!(name, "initial.resolution"),
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn small_targets_still_give_a_lattice() {
        for kind in LatticeKind::ALL {
            let p = lattice(kind, 1, cube(1.0)).unwrap();
            assert_eq!(p.len(), kind.basis_size());
        }
    }

    #[test]
    fn rejects_bad_parameters() {
        let name = |r: Result<Particles>| match r {
            Err(Error::InvalidParameter { name, .. }) => name,
            other => panic!("expected InvalidParameter, got {other:?}"),
        };
        let b = cube(1.0);
        assert_eq!(name(lattice(LatticeKind::Sc, 0, b)), "particles");
        assert_eq!(
            name(lattice(
                LatticeKind::Sc,
                usize::MAX / 2,
                Aabb {
                    lo: [0.0; 3],
                    hi: [1e-300, 1.0, 1.0]
                }
            )),
            "particles"
        );
        assert_eq!(
            name(lattice(
                LatticeKind::Fcc,
                100,
                Aabb {
                    lo: [0.0; 3],
                    hi: [1.0, -1.0, 1.0]
                }
            )),
            "box"
        );
        assert_eq!(
            name(lattice(
                LatticeKind::Fcc,
                100,
                Aabb {
                    lo: [0.0; 3],
                    hi: [1.0, f64::NAN, 1.0]
                }
            )),
            "box"
        );
        assert_eq!(name(lattice_cells(LatticeKind::Bcc, [2, 0, 2], b)), "cells");
        assert_eq!(
            name(lattice_cells(LatticeKind::Bcc, [usize::MAX, 2, 2], b)),
            "cells"
        );
        assert_eq!(
            name(lattice_cells(
                LatticeKind::Sc,
                [1 << 21, 1 << 21, 1 << 21],
                b
            )),
            "cells"
        );
    }
}
