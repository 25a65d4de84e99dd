//! The density job: validate particles, build the neighbour tree, solve smoothing lengths for N_N
//! (or keep the given ones), and compute the gather-scatter density, timing each stage.
//!
//! This is what `starsph density` and `starsph bench density` run; the kernel is chosen at run
//! time ([`KernelChoice`]) and dispatched to the generic, statically typed loops.

use crate::density::density;
use crate::error::{Error, Result};
use crate::kernel::{Kernel, KernelChoice, Tabulated, WendlandC4, M4};
use crate::particles::Particles;
use crate::smoothing::{check_neighbour_number, exact_smoothing_lengths};
use crate::tree::{Tree, DEFAULT_LEAF_SIZE};
use std::time::Instant;

/// How to run the density job.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DensityOptions {
    /// Target neighbour number N_N (self included).
    pub neighbours: usize,
    /// Keep the particles' smoothing lengths instead of solving for N_N.
    pub fixed_h: bool,
    /// Smoothing kernel.
    pub kernel: KernelChoice,
    /// Tree leaf size.
    pub leaf_size: usize,
}

impl Default for DensityOptions {
    fn default() -> Self {
        DensityOptions {
            neighbours: 48,
            fixed_h: false,
            kernel: KernelChoice::M4,
            leaf_size: DEFAULT_LEAF_SIZE,
        }
    }
}

/// Wall-clock seconds of each stage.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DensityTimings {
    /// Tree build.
    pub index_seconds: f64,
    /// Smoothing-length solve (0 with fixed h).
    pub h_seconds: f64,
    /// Density sum.
    pub density_seconds: f64,
}

impl DensityTimings {
    /// Sum of the stages.
    pub fn total_seconds(&self) -> f64 {
        self.index_seconds + self.h_seconds + self.density_seconds
    }
}

/// Runs the density job on `particles` in place: with `fixed_h` unset, writes the exact-N_N
/// smoothing lengths (see [`crate::smoothing`]); writes the density and the gather counts N_i.
/// Runs on the current rayon pool; results do not depend on its size.
///
/// Errors: a particle with non-finite position or mass, m ≤ 0, or (with `fixed_h`) h ≤ 0 or
/// non-finite; N_N < 2; fewer than N_N + 1 particles when solving for h.
pub fn compute_density(
    particles: &mut Particles,
    options: &DensityOptions,
) -> Result<DensityTimings> {
    particles.validate(options.fixed_h)?;
    if options.neighbours < 2 {
        return Err(Error::InvalidParameter {
            name: "neighbours".into(),
            message: format!("N_N = {}: must be at least 2", options.neighbours),
        });
    }
    if !options.fixed_h {
        check_neighbour_number(options.neighbours, particles.len())?;
    }
    match options.kernel {
        KernelChoice::M4 => run(&M4, particles, options),
        KernelChoice::M4Table => run(&Tabulated::default_for(M4), particles, options),
        KernelChoice::WendlandC4 => run(&WendlandC4, particles, options),
    }
}

fn run<K: Kernel>(
    kernel: &K,
    p: &mut Particles,
    options: &DensityOptions,
) -> Result<DensityTimings> {
    let mut timings = DensityTimings::default();
    let t0 = Instant::now();
    let mut tree = Tree::build_with_leaf_size(&p.position, options.leaf_size)?;
    timings.index_seconds = t0.elapsed().as_secs_f64();
    if !options.fixed_h {
        let t1 = Instant::now();
        p.smoothing_length = exact_smoothing_lengths(&tree, options.neighbours, kernel.support())?;
        timings.h_seconds = t1.elapsed().as_secs_f64();
    }
    let t2 = Instant::now();
    density(
        kernel,
        &mut tree,
        &p.mass,
        &p.smoothing_length,
        &mut p.density,
        &mut p.neighbour_count,
    )?;
    timings.density_seconds = t2.elapsed().as_secs_f64();
    // A result that is not finite is an error, never an output.
    crate::particles::check_finite(
        "h",
        &p.smoothing_length,
        "the smoothing-length solve overflowed",
    )?;
    crate::particles::check_finite(
        "rho",
        &p.density,
        "the density sum overflowed: masses too large for the smoothing lengths",
    )?;
    Ok(timings)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Aabb;
    use crate::setup::random::uniform_random;

    #[test]
    fn every_kernel_gives_nn_counts_and_positive_density() {
        let b = Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        };
        for kernel in KernelChoice::ALL {
            let mut p = uniform_random(3000, b, 1.0, 4).unwrap();
            let opts = DensityOptions {
                neighbours: 40,
                kernel,
                ..Default::default()
            };
            compute_density(&mut p, &opts).unwrap();
            assert!(p.neighbour_count.iter().all(|&c| c == 40), "{kernel}");
            assert!(
                p.density.iter().all(|&r| r > 0.0 && r.is_finite()),
                "{kernel}"
            );
        }
    }

    #[test]
    fn fixed_h_keeps_h_and_rejects_bad_h() {
        let b = Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        };
        let mut p = uniform_random(500, b, 1.0, 5).unwrap();
        p.smoothing_length.fill(0.1);
        let opts = DensityOptions {
            fixed_h: true,
            ..Default::default()
        };
        compute_density(&mut p, &opts).unwrap();
        assert!(p.smoothing_length.iter().all(|&h| h == 0.1));
        p.smoothing_length[7] = -1.0;
        assert!(matches!(
            compute_density(&mut p, &opts),
            Err(Error::InvalidParticle {
                index: 7,
                field: "h",
                ..
            })
        ));
    }

    #[test]
    fn neighbour_number_is_checked() {
        let b = Aabb {
            lo: [0.0; 3],
            hi: [1.0; 3],
        };
        let mut p = uniform_random(48, b, 1.0, 5).unwrap();
        assert!(matches!(
            compute_density(&mut p, &DensityOptions::default()),
            Err(Error::TooFewParticles { .. })
        ));
        let opts = DensityOptions {
            neighbours: 1,
            ..Default::default()
        };
        assert!(matches!(
            compute_density(&mut p, &opts),
            Err(Error::InvalidParameter { .. })
        ));
    }
}
