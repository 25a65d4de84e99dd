//! Point masses as particle records, StarSmasher's convention for its snapshots: a point mass is
//! a record after the gas with its position, velocity and mass, u = 0, ρ = 0 and h = ε (its
//! softening length; the header's `hco`). [`with_point_mass_records`] writes them so,
//! [`split_point_mass_records`] reads them back.

#[cfg(test)]
use crate::error::Error;
use crate::error::Result;
use crate::particles::Particles;
use crate::point_mass::PointMasses;

/// The gas particles followed by one record per point mass (u = 0, ρ = 0, h = ε, the point
/// mass's `star` tag, zero acceleration).
///
/// # Errors
/// [`Error::LengthMismatch`](crate::error::Error::LengthMismatch) when a column of either store has the wrong length;
/// [`Error::InvalidPointMass`](crate::error::Error::InvalidPointMass) for a bad point mass ([`PointMasses::validate`]).
pub fn with_point_mass_records(gas: &Particles, point_masses: &PointMasses) -> Result<Particles> {
    gas.check_lengths()?;
    point_masses.validate()?;
    let mut records = Particles::zeroed(point_masses.len());
    for i in 0..point_masses.len() {
        records.position[i] = point_masses.position[i];
        records.velocity[i] = point_masses.velocity[i];
        records.mass[i] = point_masses.mass[i];
        records.smoothing_length[i] = point_masses.softening[i];
        records.star[i] = point_masses.star[i];
    }
    let mut all = gas.clone();
    all.append(records);
    Ok(all)
}

/// Splits records with u = 0 and ρ = 0 off as point masses (softening = h), keeping the order of
/// both; the rest is the gas. Gas read from a snapshot always has ρ > 0, so no gas particle is
/// taken for a point mass.
///
/// # Errors
/// [`Error::LengthMismatch`](crate::error::Error::LengthMismatch) when a column has the wrong length; [`Error::InvalidPointMass`](crate::error::Error::InvalidPointMass) when
/// a record taken for a point mass has a mass or softening that is not > 0.
pub fn split_point_mass_records(p: &Particles) -> Result<(Particles, PointMasses)> {
    p.check_lengths()?;
    let is_point = |i: usize| p.internal_energy[i] == 0.0 && p.density[i] == 0.0;
    let mut gas_index = Vec::new();
    let mut pm = PointMasses::new();
    for i in 0..p.len() {
        if is_point(i) {
            pm.push(
                p.position[i],
                p.velocity[i],
                p.mass[i],
                p.smoothing_length[i],
            );
            let k = pm.len() - 1;
            pm.star[k] = p.star[i];
        } else {
            gas_index.push(i);
        }
    }
    pm.validate()?;
    if gas_index.len() == p.len() {
        return Ok((p.clone(), pm));
    }
    Ok((select(p, &gas_index), pm))
}

/// The particles of `p` at `index` (in range), in that order.
fn select(p: &Particles, index: &[usize]) -> Particles {
    Particles {
        position: index.iter().map(|&i| p.position[i]).collect(),
        velocity: index.iter().map(|&i| p.velocity[i]).collect(),
        acceleration: index.iter().map(|&i| p.acceleration[i]).collect(),
        mass: index.iter().map(|&i| p.mass[i]).collect(),
        smoothing_length: index.iter().map(|&i| p.smoothing_length[i]).collect(),
        density: index.iter().map(|&i| p.density[i]).collect(),
        internal_energy: index.iter().map(|&i| p.internal_energy[i]).collect(),
        internal_energy_rate: index.iter().map(|&i| p.internal_energy_rate[i]).collect(),
        potential: index.iter().map(|&i| p.potential[i]).collect(),
        mean_molecular_weight: index.iter().map(|&i| p.mean_molecular_weight[i]).collect(),
        star: index.iter().map(|&i| p.star[i]).collect(),
        velocity_divergence: index.iter().map(|&i| p.velocity_divergence[i]).collect(),
        neighbour_count: index.iter().map(|&i| p.neighbour_count[i]).collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn point_masses_go_after_the_gas_and_come_back() {
        let mut gas = Particles::zeroed(3);
        for i in 0..3 {
            gas.position[i] = [i as f64, 0.0, 0.0];
            gas.mass[i] = 0.1;
            gas.density[i] = 1.0;
            gas.internal_energy[i] = 2.0;
            gas.smoothing_length[i] = 0.3;
        }
        let mut pm = PointMasses::new();
        pm.push([5.0, 1.0, 0.0], [0.0, 2.0, 0.0], 3.0, 0.25);
        pm.star[0] = 4;
        let all = with_point_mass_records(&gas, &pm).unwrap();
        assert_eq!(all.len(), 4);
        assert_eq!(
            (
                all.mass[3],
                all.smoothing_length[3],
                all.internal_energy[3],
                all.density[3]
            ),
            (3.0, 0.25, 0.0, 0.0)
        );
        assert_eq!(all.star[3], 4);
        let (g, p) = split_point_mass_records(&all).unwrap();
        assert_eq!(g, gas);
        assert_eq!(
            (p.position.clone(), p.mass.clone(), p.softening.clone()),
            (pm.position.clone(), pm.mass.clone(), pm.softening.clone())
        );
        pm.softening[0] = 0.0;
        assert!(matches!(
            with_point_mass_records(&gas, &pm),
            Err(Error::InvalidPointMass { field: "h", .. })
        ));
    }
}
