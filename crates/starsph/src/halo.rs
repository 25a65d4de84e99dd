//! The halo of a step: the particles a step needs beside its own, and the one tree over both.
//!
//! A step's sums (h solve, density and velocity gradients, forces) run over the *own* particles
//! and a *halo* of extra particles within reach of them: today the periodic images of
//! [`boundary`](crate::boundary) (ghosts), later copies of other processes' particles. The halo is
//! built once per step ([`Neighbours::build`]): the extended positions (own first, in the caller's
//! order, then the halo), the own particle each halo particle copies ([`Halo::source`]), and one
//! tree over the extended set, which every pass of the step then uses. A per-particle column
//! (mass, h, ρ, P, c, Balsara factor, v, u) is extended by computing its own entries and filling
//! the halo entries from their sources with [`Halo::fill`], in place. Open boundaries have an
//! empty halo and run the same code.
//!
//! ## The margin of a periodic halo
//! The halo holds every image within `margin` of an own particle ([`make_ghosts`](crate::boundary::make_ghosts)). The sums need
//! every pair with r_ij < support · max(h_i, h_j), so `margin ≥ support · max h` (padded by
//! 10⁻⁹ relative) after the h solve; the exact-N_N h solve of a particle near a face needs its
//! N_N + 1 nearest images, so `margin ≥ d_{N+1}` there. [`Neighbours::build`] starts from an
//! estimate ([`MarginStart`]), solves h on the extended tree, and if the margin falls short,
//! rebuilds the halo with the needed margin; one rebuild suffices (the distances measured on a
//! subset of images bound the true ones from above, so the new margin covers the true d_{N+1}, and
//! h can only shrink: see [`periodic_density`](crate::boundary::periodic_density), whose rounds
//! these are). A margin not smaller than a periodic edge is an error naming `box`.
//!
//! The h solve never depends on the margin (it is the exact k-th image distance once the check
//! passes), so h is the same for any start; the sums over the extended set depend on the halo's
//! order and the tree only through the order of additions.
//!
//! Dependencies: [`error`](crate::error), [`math`](crate::math), [`tree`](crate::tree),
//! [`boundary`](crate::boundary), [`smoothing`](crate::smoothing).

use crate::boundary::{first_margin, ghosts_into, padded, PeriodicBox, Smoothing};
use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::smoothing::{
    check_neighbour_number, exact_smoothing_lengths_into, SmoothingWorkspace, Start,
};
use crate::tree::{reserve_for, Tree};

/// Halo builds before [`Neighbours::build`] gives up. One enlargement always suffices (module
/// docs); the bound only guards the loop.
pub(crate) const MAX_ROUNDS: usize = 4;

/// The own particles' positions and the halo's: halo particle g sits at `positions()[own + g]`
/// and copies own particle `source()[g]`. Built by [`Neighbours::build`]; its buffers are reused
/// from step to step.
#[derive(Clone, Debug, Default)]
pub struct Halo {
    own: usize,
    positions: Vec<Vec3>,
    source: Vec<u32>,
    shift: Vec<Vec3>,
    margin: f64,
}

impl Halo {
    /// Number of own particles.
    pub fn own_count(&self) -> usize {
        self.own
    }

    /// Number of halo particles.
    pub fn len(&self) -> usize {
        self.source.len()
    }

    /// True when the halo is empty (open boundaries).
    pub fn is_empty(&self) -> bool {
        self.source.is_empty()
    }

    /// Own and halo particles together.
    pub fn total(&self) -> usize {
        self.own + self.source.len()
    }

    /// Extended positions: the own particles, then the halo.
    pub fn positions(&self) -> &[Vec3] {
        &self.positions
    }

    /// The own particle each halo particle copies.
    pub fn source(&self) -> &[u32] {
        &self.source
    }

    /// Every image within this distance of an own particle is in the halo (0 when empty).
    pub fn margin(&self) -> f64 {
        self.margin
    }

    /// The own particle behind extended index `index` (itself when own).
    pub fn owner(&self, index: usize) -> usize {
        match index.checked_sub(self.own) {
            Some(g) if g < self.source.len() => self.source[g] as usize,
            _ => index,
        }
    }

    /// Resizes an extended column to [`total`](Self::total) entries (reusing its buffer, with
    /// room to spare when it must grow); new entries are `value`.
    pub fn resize<T: Copy>(&self, column: &mut Vec<T>, value: T) {
        reserve_for(column, self.total());
        column.resize(self.total(), value);
    }

    /// Fills the halo entries of an extended column (own entries first, [`total`](Self::total)
    /// in all) from their sources' own entries, in place.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] when `column` does not have [`total`](Self::total) entries.
    pub fn fill<T: Copy>(&self, column: &mut [T]) -> Result<()> {
        if column.len() != self.total() {
            return Err(Error::LengthMismatch {
                what: "halo column",
                found: column.len(),
                expected: self.total(),
            });
        }
        let (own, halo) = column.split_at_mut(self.own);
        for (h, &s) in halo.iter_mut().zip(&self.source) {
            // Sources are own indices (< own): built so by `ghosts_into`.
            if let Some(v) = own.get(s as usize) {
                *h = *v;
            }
        }
        Ok(())
    }

    /// Makes `column` the extension of `own`: resized to [`total`](Self::total) (reusing its
    /// buffer), the own values copied, the halo filled.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] when `own` does not have [`own_count`](Self::own_count) entries.
    pub fn extend_into<T: Copy + Default>(&self, own: &[T], column: &mut Vec<T>) -> Result<()> {
        if own.len() != self.own {
            return Err(Error::LengthMismatch {
                what: "own column",
                found: own.len(),
                expected: self.own,
            });
        }
        reserve_for(column, self.total());
        column.clear();
        column.extend_from_slice(own);
        column.resize(self.total(), T::default());
        self.fill(column)
    }

    /// The halo of an open boundary: none.
    fn set_open(&mut self, positions: &[Vec3]) {
        self.own = positions.len();
        reserve_for(&mut self.positions, positions.len());
        self.positions.clear();
        self.positions.extend_from_slice(positions);
        self.source.clear();
        self.shift.clear();
        self.margin = 0.0;
    }

    /// The periodic images within `margin` of the own particles ([`make_ghosts`]).
    fn set_periodic(&mut self, positions: &[Vec3], bx: &PeriodicBox, margin: f64) -> Result<()> {
        ghosts_into(positions, bx, margin, &mut self.source, &mut self.shift)?;
        self.own = positions.len();
        self.margin = margin;
        reserve_for(&mut self.positions, self.own + self.source.len());
        self.positions.clear();
        self.positions.extend_from_slice(positions);
        for (&s, d) in self.source.iter().zip(&self.shift) {
            if let Some(p) = positions.get(s as usize) {
                self.positions.push([p[0] + d[0], p[1] + d[1], p[2] + d[2]]);
            }
        }
        Ok(())
    }
}

/// The first margin of a periodic halo with exact-N_N smoothing lengths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MarginStart {
    /// 1.5 times the (N_N + 1)-th neighbour distance at the mean number density (the first
    /// margin of [`periodic_density`](crate::boundary::periodic_density)).
    MeanDensity,
    /// The given largest smoothing length of the previous step: [`MARGIN_GROWTH`] · support · h.
    PreviousMax(f64),
}

/// With [`MarginStart::PreviousMax`] the first margin is this many times the largest support of
/// the previous step, so that h may grow by this much before a second round is needed.
pub const MARGIN_GROWTH: f64 = 1.1;

/// What [`Neighbours::build`] did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HaloSummary {
    /// Margin of the last halo (0 for open boundaries).
    pub margin: f64,
    /// Halo particles.
    pub halo: usize,
    /// Halos built (1, or 2 when the first margin was too small).
    pub rounds: usize,
}

/// The halo, the tree over own + halo particles and the smoothing-length workspace of a step,
/// kept from step to step so that their buffers are reused.
#[derive(Clone, Debug, Default)]
pub struct Neighbours {
    halo: Halo,
    tree: Option<Tree>,
    smoothing: SmoothingWorkspace,
}

/// The result of [`Neighbours::build`]: the halo and the tree over the extended set (built on
/// [`Halo::positions`], so tree original indices are extended indices).
pub struct Built<'a> {
    /// The halo.
    pub halo: &'a Halo,
    /// The tree over own + halo particles.
    pub tree: &'a mut Tree,
    /// What the build did.
    pub summary: HaloSummary,
}

impl Neighbours {
    /// The halo of the last build.
    pub fn halo(&self) -> &Halo {
        &self.halo
    }

    /// Builds the halo of `positions` (own particles; inside `bx` on its periodic axes) and the
    /// tree over own + halo particles, and the smoothing lengths:
    /// - [`Smoothing::Fixed`]: `h` holds the own smoothing lengths on entry (finite and > 0); the
    ///   margin is `support · max h`, padded;
    /// - [`Smoothing::Neighbours`]: the exact-N_N h of every own particle, counting periodic
    ///   images; with `warm` the own entries of `h` on entry (the previous step's) start the
    ///   search ([`Start::Given`]), which changes the cost only. The first periodic margin comes
    ///   from `start`, then rounds as in the module docs.
    ///
    /// On return `h` holds [`Halo::total`] entries, the halo's filled from their sources.
    ///
    /// # Errors
    /// - [`Error::LengthMismatch`] when `h` does not have one entry per position;
    /// - [`Error::InvalidParticle`] for a position not finite or outside the box on a periodic
    ///   axis, or (fixed) an h not finite and > 0, or N_N + 1 coincident particles;
    /// - [`Error::InvalidParameter`] naming `box` when the needed margin is not smaller than a
    ///   periodic edge; [`Error::InvalidParameter`] / [`Error::TooFewParticles`] for an unusable
    ///   N_N.
    #[allow(clippy::too_many_arguments)]
    pub fn build(
        &mut self,
        bx: Option<&PeriodicBox>,
        positions: &[Vec3],
        smoothing: Smoothing,
        start: MarginStart,
        warm: bool,
        support: f64,
        h: &mut Vec<f64>,
    ) -> Result<Built<'_>> {
        let n = positions.len();
        if h.len() != n {
            return Err(Error::LengthMismatch {
                what: "smoothing_length",
                found: h.len(),
                expected: n,
            });
        }
        let bx = bx.filter(|b| b.any_periodic());
        if let Some(b) = bx {
            b.check_inside(positions)?;
        }
        let shortest = bx.map_or(f64::INFINITY, |b| b.shortest_periodic_length());
        if smoothing == Smoothing::Fixed {
            if let Some(i) = h.iter().position(|&v| !(v.is_finite() && v > 0.0)) {
                return Err(Error::InvalidParticle {
                    index: i,
                    field: "h",
                    value: h[i],
                    reason: "smoothing length must be finite and > 0",
                });
            }
        }
        let mut margin = match (bx, smoothing) {
            (None, _) => 0.0,
            (Some(_), Smoothing::Fixed) => padded(support * max_of(h)),
            (Some(b), Smoothing::Neighbours(neighbours)) => {
                let m = match start {
                    MarginStart::PreviousMax(h_max) if h_max.is_finite() && h_max > 0.0 => {
                        padded(MARGIN_GROWTH * support * h_max)
                    }
                    _ => first_margin(b, positions, neighbours),
                };
                m.min(0.5 * shortest)
            }
        };
        if let Smoothing::Neighbours(neighbours) = smoothing {
            check_neighbour_number(neighbours, n)?;
        }
        let mut rounds = 0;
        // Taken out while building, so that a failed rebuild cannot leave a stale tree behind.
        let mut slot = self.tree.take();
        loop {
            rounds += 1;
            match bx {
                Some(b) => self.halo.set_periodic(positions, b, margin)?,
                None => self.halo.set_open(positions),
            }
            let tree = match slot.take() {
                Some(mut t) => {
                    t.rebuild(&self.halo.positions)?;
                    t
                }
                None => Tree::build_for_reuse(&self.halo.positions)?,
            };
            let tree = slot.insert(tree);
            // Own entries first (the previous or fixed h), the halo's from their sources.
            h.truncate(n);
            reserve_for(h, self.halo.total());
            h.resize(self.halo.total(), 0.0);
            self.halo.fill(h)?;
            let neighbours = match smoothing {
                Smoothing::Fixed => break,
                Smoothing::Neighbours(k) => k,
            };
            let from = if warm { Start::Given } else { Start::Estimate };
            exact_smoothing_lengths_into(
                tree,
                neighbours,
                support,
                from,
                n,
                &mut self.smoothing,
                h,
            )?;
            self.halo.fill(h)?;
            let Some(b) = bx else { break };
            let needed = needed_margin(tree, b, positions, neighbours, support, margin, &h[..n]);
            if needed <= margin {
                break;
            }
            margin = padded(needed);
            if margin >= shortest {
                return Err(Error::InvalidParameter {
                    name: "box".into(),
                    message: format!(
                        "the shortest periodic edge (L = {shortest}) is not larger than the neighbour radius {margin} that \
                         N_N = {neighbours} needs (the kernel support, or the distance to the (N_N + 1)-th nearest image): \
                         one layer of periodic images cannot hold every neighbour; use a larger box or a smaller N_N"
                    ),
                });
            }
            if rounds >= MAX_ROUNDS {
                return Err(Error::InvalidParameter {
                    name: "box".into(),
                    message: format!(
                        "the ghost margin did not settle after {MAX_ROUNDS} rounds (last {margin})"
                    ),
                });
            }
        }
        let summary = HaloSummary {
            margin: self.halo.margin,
            halo: self.halo.len(),
            rounds,
        };
        // Every path above leaves the tree of the last halo in `slot`.
        let tree = match slot {
            Some(t) => t,
            None => Tree::build(&self.halo.positions)?,
        };
        let tree = self.tree.insert(tree);
        Ok(Built {
            halo: &self.halo,
            tree,
            summary,
        })
    }
}

/// The radius the margin must hold after an exact solve with `margin`: support · max h for the
/// symmetric sums, and d_{N+1} of every own particle whose N_N + 1 nearest may reach beyond a
/// periodic face and lie beyond the margin (measured on the extended tree).
fn needed_margin(
    tree: &Tree,
    bx: &PeriodicBox,
    positions: &[Vec3],
    neighbours: usize,
    support: f64,
    margin: f64,
    h: &[f64],
) -> f64 {
    let mut needed = support * max_of(h);
    for (i, p) in positions.iter().enumerate() {
        let reach = 2.0 * support * h[i];
        if reach <= margin || face_distance(bx, p) >= reach {
            continue;
        }
        let d_next = tree
            .nearest(p, neighbours + 1)
            .last()
            .map_or(f64::INFINITY, |&(d, _)| d);
        if d_next > margin {
            needed = needed.max(d_next);
        }
    }
    needed
}

fn max_of(values: &[f64]) -> f64 {
    values.iter().copied().fold(0.0, f64::max)
}

/// Distance from `p` to the nearest periodic face (∞ when no axis is periodic).
pub(crate) fn face_distance(bx: &PeriodicBox, p: &Vec3) -> f64 {
    (0..3)
        .filter(|&k| bx.periodic[k])
        .map(|k| (p[k] - bx.lo[k]).min(bx.hi[k] - p[k]))
        .fold(f64::INFINITY, f64::min)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::boundary::make_ghosts;

    #[test]
    fn periodic_halo_is_the_ghost_set_and_fill_copies_sources() {
        let bx = PeriodicBox::new([0.0; 3], [1.0; 3], [true, true, false]).unwrap();
        let mut rng = crate::setup::random::Xoshiro256PlusPlus::seed_from_u64(3);
        let p: Vec<Vec3> = (0..500)
            .map(|_| std::array::from_fn(|_| rng.uniform_f64()))
            .collect();
        let mut nb = Neighbours::default();
        let mut h = vec![0.05; p.len()];
        let built = nb
            .build(
                Some(&bx),
                &p,
                Smoothing::Fixed,
                MarginStart::MeanDensity,
                false,
                2.0,
                &mut h,
            )
            .unwrap();
        let g = make_ghosts(&p, &bx, built.summary.margin).unwrap();
        assert_eq!(built.halo.positions(), &g.extend_positions(&p).unwrap()[..]);
        assert_eq!(built.halo.source(), &g.source[..]);
        assert_eq!(built.tree.len(), built.halo.total());
        let ids: Vec<u32> = (0..p.len() as u32).collect();
        let mut col = Vec::new();
        built.halo.extend_into(&ids, &mut col).unwrap();
        assert_eq!(col, g.extend(&ids).unwrap());
        for (e, &c) in col.iter().enumerate() {
            assert_eq!(built.halo.owner(e), c as usize);
        }
        assert!(built.halo.fill(&mut col[1..]).is_err());
        // Open: empty halo, same positions.
        let mut h = vec![0.05; p.len()];
        let built = nb
            .build(
                None,
                &p,
                Smoothing::Fixed,
                MarginStart::MeanDensity,
                false,
                2.0,
                &mut h,
            )
            .unwrap();
        assert!(built.halo.is_empty());
        assert_eq!(built.halo.positions(), &p[..]);
    }
}
