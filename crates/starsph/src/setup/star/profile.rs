//! A spherical stellar profile: ρ(r), P(r) and m(r) on a radius table, in code units (G = 1; for
//! stellar runs mass in M☉ and length in R☉, see [`units`](super::units)).
//!
//! Built from a polytrope ([`StellarProfile::polytrope`]), from columns
//! ([`StellarProfile::from_columns`]), or read from a text table or a MESA profile
//! ([`read_table`](super::read_table), [`read_mesa`](super::read_mesa)).
//!
//! ## Table
//! The radius table starts at r = 0 and ends at the surface r = R; where the given rows start above
//! r = 0 (every MESA profile: its innermost cell centre is off the centre) a centre row is prepended
//! with the innermost row's density and pressure and m = 0. Radii increase strictly; ρ ≥ 0 and
//! P ≥ 0; m does not decrease. Where no mass column is given, m(r) is integrated from ρ taken
//! linear in r between rows (the integral of 4πr²ρ is then exact per interval).
//!
//! ## Interpolation
//! ρ and P are linear in r between rows, m is linear in r³ (exact where ρ is uniform, so m ∝ r³
//! near the centre comes out right); r(m) is its exact inverse.
//! Beyond the surface ρ = P = 0 and m = M; below r = 0 the centre values. The entropy function
//! A = P/ρ^γ (Kippenhahn et al. 2012, eq. 19.1: P = A ρ^γ along an adiabat) is evaluated at the
//! rows and interpolated in ln A (so a polytrope with γ = 1 + 1/n gives A = K exactly); a row with
//! ρ = 0 (the surface of a polytrope) takes the value of its neighbour below.

use std::path::Path;

use super::lane_emden::LaneEmden;
use crate::error::{shown, Error, Result};
use crate::io::{atomic_write, text::format_g17};
use std::f64::consts::PI;
use std::io::Write;

/// A polytrope's constants, kept with a profile built from one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Polytrope {
    /// Index n (P = K ρ^{1 + 1/n}).
    pub n: f64,
    /// Polytropic constant K in code units.
    pub k: f64,
    /// Central density ρ_c.
    pub central_density: f64,
    /// Length scale α = R / ξ₁ (r = α ξ).
    pub alpha: f64,
}

/// A spherical star: ρ, P and m against r (see the module docs).
#[derive(Clone, Debug, PartialEq)]
pub struct StellarProfile {
    radius: Vec<f64>,
    density: Vec<f64>,
    pressure: Vec<f64>,
    mass: Vec<f64>,
    polytrope: Option<Polytrope>,
}

/// Checks columns of a profile table: equal lengths, at least 2 rows, finite values, radius ≥ 0 and
/// strictly increasing, ρ ≥ 0, P ≥ 0, m ≥ 0 and non-decreasing. On failure returns the 0-based row
/// and a message naming the column.
pub(crate) fn check_columns(
    radius: &[f64],
    density: &[f64],
    pressure: &[f64],
    mass: Option<&[f64]>,
) -> std::result::Result<(), (usize, String)> {
    let n = radius.len();
    if density.len() != n || pressure.len() != n || mass.is_some_and(|m| m.len() != n) {
        return Err((0, "columns r, rho, P (and m) have different lengths".into()));
    }
    if n < 2 {
        return Err((0, format!("a profile needs at least 2 rows, got {n}")));
    }
    let columns: [(&str, Option<&[f64]>); 4] = [
        ("r", Some(radius)),
        ("rho", Some(density)),
        ("P", Some(pressure)),
        ("m", mass),
    ];
    for (name, col) in columns {
        let Some(col) = col else { continue };
        for (i, &x) in col.iter().enumerate() {
            if !x.is_finite() {
                return Err((
                    i,
                    format!("column {name}: {} is not a finite number", shown(x)),
                ));
            }
            if x < 0.0 {
                return Err((i, format!("column {name}: {} is negative", shown(x))));
            }
        }
    }
    for i in 1..n {
        if radius[i] <= radius[i - 1] {
            return Err((
                i,
                format!(
                    "column r: radius {} does not increase (previous row {})",
                    shown(radius[i]),
                    shown(radius[i - 1])
                ),
            ));
        }
        if let Some(m) = mass {
            if m[i] < m[i - 1] {
                return Err((
                    i,
                    format!(
                        "column m: enclosed mass {} decreases (previous row {})",
                        shown(m[i]),
                        shown(m[i - 1])
                    ),
                ));
            }
        }
    }
    if radius[n - 1] <= 0.0 {
        return Err((n - 1, "column r: the outer radius must be > 0".into()));
    }
    if density.iter().all(|&d| d == 0.0) {
        return Err((0, "column rho: the density is zero everywhere".into()));
    }
    Ok(())
}

/// ∫ 4π r² ρ dr over [a, b] with ρ linear from ρ_a to ρ_b.
fn shell_mass(a: f64, b: f64, rho_a: f64, rho_b: f64) -> f64 {
    let slope = (rho_b - rho_a) / (b - a);
    // ∫ r² (ρ_a + s (r − a)) dr = (ρ_a − s a)(b³ − a³)/3 + s (b⁴ − a⁴)/4.
    4.0 * PI
        * ((rho_a - slope * a) * (b.powi(3) - a.powi(3)) / 3.0
            + slope * (b.powi(4) - a.powi(4)) / 4.0)
}

/// Index i of the interval [x_i, x_{i+1}] holding `x` in the increasing table `xs` (clamped).
pub(crate) fn interval(xs: &[f64], x: f64) -> usize {
    let k = xs.partition_point(|&v| v <= x);
    k.saturating_sub(1).min(xs.len().saturating_sub(2))
}

/// Linear interpolation of `ys` against increasing `xs` at `x`, clamped to the end values.
fn lerp(xs: &[f64], ys: &[f64], x: f64) -> f64 {
    let (Some(&first), Some(&last)) = (xs.first(), xs.last()) else {
        return f64::NAN;
    };
    if x <= first {
        return ys[0];
    }
    if x >= last {
        return ys[ys.len() - 1];
    }
    let i = interval(xs, x);
    let t = (x - xs[i]) / (xs[i + 1] - xs[i]);
    ys[i] + t * (ys[i + 1] - ys[i])
}

impl StellarProfile {
    /// A polytrope P = K ρ^{1+1/n} of mass `mass` and radius `radius` (G = 1), from the Lane–Emden
    /// solution of index n (one table row per integration point, several thousand).
    ///
    /// With α = R/ξ₁ (r = α ξ): ρ = ρ_c θⁿ, ρ_c = M ξ₁ / (4π R³ (−θ′(ξ₁))) (Kippenhahn et al. 2012,
    /// eq. 19.20), m = 4π α³ ρ_c (−ξ² θ′) (eq. 19.17), K = 4π G α² ρ_c^{1−1/n} / (n + 1) (eq. 19.9),
    /// P = K ρ_c^{1+1/n} θ^{n+1}.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `n` (0 < n < 5), `mass` or `radius` (finite, > 0).
    pub fn polytrope(n: f64, mass: f64, radius: f64) -> Result<StellarProfile> {
        check_positive("mass", mass)?;
        check_positive("radius", radius)?;
        let le = LaneEmden::solve(n)?;
        let xi1 = le.xi1();
        let alpha = radius / xi1;
        let rho_c = mass * xi1 / (4.0 * PI * radius.powi(3) * (-le.dtheta1()));
        let k = 4.0 * PI * alpha * alpha * rho_c.powf(1.0 - 1.0 / n) / (n + 1.0);
        let p_c = k * rho_c.powf(1.0 + 1.0 / n);
        let r: Vec<f64> = le.xi().iter().map(|&x| alpha * x).collect();
        let rho: Vec<f64> = le
            .theta()
            .iter()
            .map(|&t| rho_c * t.max(0.0).powf(n))
            .collect();
        let p: Vec<f64> = le
            .theta()
            .iter()
            .map(|&t| p_c * t.max(0.0).powf(n + 1.0))
            .collect();
        let mut m: Vec<f64> = le
            .xi()
            .iter()
            .zip(le.dtheta())
            .map(|(&x, &dt)| 4.0 * PI * alpha.powi(3) * rho_c * (-x * x * dt).max(0.0))
            .collect();
        // The last row is M up to rounding; make it exact so that Σ m_i = M holds to round-off.
        if let Some(last) = m.last_mut() {
            *last = mass;
        }
        // m = 4πα³ρ_c(−ξ²θ′) is non-decreasing analytically; guard against round-off at the centre.
        for i in 1..m.len() {
            if m[i] < m[i - 1] {
                m[i] = m[i - 1];
            }
        }
        let mut profile = StellarProfile::from_columns(r, rho, p, Some(m))?;
        profile.polytrope = Some(Polytrope {
            n,
            k,
            central_density: rho_c,
            alpha,
        });
        Ok(profile)
    }

    /// A profile from columns r, ρ, P and optionally m (code units), checked and completed as the
    /// module docs say (centre row prepended where r₀ > 0; m integrated when absent).
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `profile` and the 0-based row: different column lengths,
    /// fewer than 2 rows, a non-finite or negative value, radii not strictly increasing, a decreasing
    /// mass, a density that is zero everywhere.
    pub fn from_columns(
        radius: Vec<f64>,
        density: Vec<f64>,
        pressure: Vec<f64>,
        mass: Option<Vec<f64>>,
    ) -> Result<StellarProfile> {
        check_columns(&radius, &density, &pressure, mass.as_deref()).map_err(
            |(row, message)| Error::InvalidParameter {
                name: "profile".into(),
                message: format!("row {row}: {message}"),
            },
        )?;
        let (mut radius, mut density, mut pressure, mut mass) = (radius, density, pressure, mass);
        if radius[0] > 0.0 {
            radius.insert(0, 0.0);
            density.insert(0, density[0]);
            pressure.insert(0, pressure[0]);
            if let Some(m) = mass.as_mut() {
                m.insert(0, 0.0);
            }
        }
        let mass = match mass {
            Some(m) => m,
            None => {
                let mut m = Vec::with_capacity(radius.len());
                m.push(0.0);
                for i in 1..radius.len() {
                    let dm = shell_mass(radius[i - 1], radius[i], density[i - 1], density[i]);
                    m.push(m[i - 1] + dm.max(0.0));
                }
                m
            }
        };
        if !mass.last().is_some_and(|&total| total > 0.0) {
            return Err(Error::InvalidParameter {
                name: "profile".into(),
                message: "the total mass is not > 0".into(),
            });
        }
        Ok(StellarProfile {
            radius,
            density,
            pressure,
            mass,
            polytrope: None,
        })
    }

    /// The same star scaled homologously to mass `mass` and radius `radius`: r → r R/R₀,
    /// m → m M/M₀, ρ → ρ (M/M₀)(R₀/R)³, P → P (M/M₀)²(R₀/R)⁴, which keeps hydrostatic equilibrium
    /// dP/dr = −G m ρ / r² (Kippenhahn et al. 2012, eq. 2.5 and §20.1). A polytrope's K and ρ_c follow.
    ///
    /// # Errors
    /// [`Error::InvalidParameter`] naming `mass` or `radius` (finite, > 0).
    pub fn scaled(&self, mass: f64, radius: f64) -> Result<StellarProfile> {
        check_positive("mass", mass)?;
        check_positive("radius", radius)?;
        let fm = mass / self.total_mass();
        let fr = radius / self.radius();
        let frho = fm / fr.powi(3);
        let fp = fm * fm / fr.powi(4);
        let mut mass_col: Vec<f64> = self.mass.iter().map(|&m| m * fm).collect();
        if let Some(last) = mass_col.last_mut() {
            *last = mass;
        }
        let mut radius_col: Vec<f64> = self.radius.iter().map(|&r| r * fr).collect();
        if let Some(last) = radius_col.last_mut() {
            *last = radius;
        }
        let polytrope = self.polytrope.map(|p| {
            let rho_c = p.central_density * frho;
            Polytrope {
                n: p.n,
                k: fp / frho.powf(1.0 + 1.0 / p.n) * p.k,
                central_density: rho_c,
                alpha: p.alpha * fr,
            }
        });
        Ok(StellarProfile {
            radius: radius_col,
            density: self.density.iter().map(|&d| d * frho).collect(),
            pressure: self.pressure.iter().map(|&p| p * fp).collect(),
            mass: mass_col,
            polytrope,
        })
    }

    /// The outer radius R (last row).
    pub fn radius(&self) -> f64 {
        self.radius.last().copied().unwrap_or(0.0)
    }

    /// The total mass M = m(R).
    pub fn total_mass(&self) -> f64 {
        self.mass.last().copied().unwrap_or(0.0)
    }

    /// The polytrope's constants, for a profile made by [`polytrope`](Self::polytrope) (and kept by
    /// [`scaled`](Self::scaled)); `None` for tabulated profiles.
    pub fn polytrope_constants(&self) -> Option<Polytrope> {
        self.polytrope
    }

    /// The polytropic constant K (P = K ρ^{1+1/n}) of a polytrope; `None` for tabulated profiles.
    pub fn polytropic_constant(&self) -> Option<f64> {
        self.polytrope.map(|p| p.k)
    }

    /// The radius table (from 0 to R).
    pub fn radii(&self) -> &[f64] {
        &self.radius
    }

    /// ρ at each row of [`radii`](Self::radii).
    pub fn densities(&self) -> &[f64] {
        &self.density
    }

    /// P at each row.
    pub fn pressures(&self) -> &[f64] {
        &self.pressure
    }

    /// m(r) at each row.
    pub fn masses(&self) -> &[f64] {
        &self.mass
    }

    /// ρ(r), linear between rows; 0 beyond R.
    pub fn density(&self, r: f64) -> f64 {
        if r > self.radius() {
            return 0.0;
        }
        lerp(&self.radius, &self.density, r)
    }

    /// P(r), linear between rows; 0 beyond R.
    pub fn pressure(&self, r: f64) -> f64 {
        if r > self.radius() {
            return 0.0;
        }
        lerp(&self.radius, &self.pressure, r)
    }

    /// m(r), the mass inside r, linear in r³ between rows (exact for uniform density, so accurate
    /// near the centre where m ∝ r³); M beyond R, 0 at and below the centre.
    pub fn enclosed_mass(&self, r: f64) -> f64 {
        let n = self.radius.len();
        if n < 2 || r <= 0.0 {
            return 0.0;
        }
        if r >= self.radius() {
            return self.total_mass();
        }
        let i = interval(&self.radius, r);
        let (a3, b3) = (self.radius[i].powi(3), self.radius[i + 1].powi(3));
        let t = (r.powi(3) - a3) / (b3 - a3);
        self.mass[i] + t * (self.mass[i + 1] - self.mass[i])
    }

    /// r(m), the inverse of [`enclosed_mass`](Self::enclosed_mass): the smallest radius holding
    /// mass `m` (clamped to [0, R]).
    pub fn radius_of_mass(&self, m: f64) -> f64 {
        let n = self.mass.len();
        if n < 2 || m <= 0.0 {
            return 0.0;
        }
        if m >= self.total_mass() {
            // The smallest radius holding all the mass (a zero-density envelope adds none).
            let k = self.mass.partition_point(|&v| v < self.total_mass());
            return self.radius[k.min(n - 1)];
        }
        // First row with mass > m; the interval below it holds m (m is non-decreasing).
        let k = self.mass.partition_point(|&v| v <= m).clamp(1, n - 1);
        let (m0, m1) = (self.mass[k - 1], self.mass[k]);
        let t = if m1 > m0 { (m - m0) / (m1 - m0) } else { 0.0 };
        let (a3, b3) = (self.radius[k - 1].powi(3), self.radius[k].powi(3));
        (a3 + t * (b3 - a3)).cbrt()
    }

    /// The entropy function A(r) = P/ρ^γ, interpolated in ln A between rows (see the module docs).
    /// Relaxation holds
    /// u = A ρ^{γ−1}/(γ − 1) on it.
    pub fn entropy(&self, r: f64, gamma: f64) -> f64 {
        let n = self.radius.len();
        if n < 2 {
            return 0.0;
        }
        let row = |i: usize| {
            (self.density[i] > 0.0).then(|| self.pressure[i] / self.density[i].powf(gamma))
        };
        let x = r.clamp(0.0, self.radius());
        let i = interval(&self.radius, x);
        let t = (x - self.radius[i]) / (self.radius[i + 1] - self.radius[i]);
        match (row(i), row(i + 1)) {
            (Some(a), Some(b)) if a > 0.0 && b > 0.0 => (a.ln() + t * (b.ln() - a.ln())).exp(),
            (Some(a), Some(b)) => a + t * (b - a),
            (Some(a), None) | (None, Some(a)) => a,
            (None, None) => self
                .density
                .iter()
                .rposition(|&d| d > 0.0)
                .and_then(row)
                .unwrap_or(0.0),
        }
    }

    /// The specific internal energy u(r) = P / ((γ − 1) ρ) of an ideal gas of index γ; at ρ = 0 the
    /// value at the outermost row with ρ > 0.
    pub fn internal_energy(&self, r: f64, gamma: f64) -> f64 {
        let rho = self.density(r);
        if rho > 0.0 {
            return self.pressure(r) / ((gamma - 1.0) * rho);
        }
        match self.density.iter().rposition(|&d| d > 0.0) {
            Some(i) => self.pressure[i] / ((gamma - 1.0) * self.density[i]),
            None => 0.0,
        }
    }

    /// Writes the profile as a text table `# r rho P m` (code units, `%.17g`), atomically; it reads
    /// back with [`read_table`](super::read_table) to the same rows.
    ///
    /// # Errors
    /// [`Error::Io`] when writing fails.
    pub fn write_table(&self, path: &Path) -> Result<()> {
        atomic_write(path, |w| {
            writeln!(w, "# r rho P m")?;
            writeln!(
                w,
                "# stellar profile, code units (G = 1): M = {}, R = {}",
                format_g17(self.total_mass()),
                format_g17(self.radius())
            )?;
            for i in 0..self.radius.len() {
                writeln!(
                    w,
                    "{} {} {} {}",
                    format_g17(self.radius[i]),
                    format_g17(self.density[i]),
                    format_g17(self.pressure[i]),
                    format_g17(self.mass[i])
                )?;
            }
            Ok(())
        })
    }
}

/// Checks that `value` is finite and > 0; the error names `name`.
pub(crate) fn check_positive(name: &str, value: f64) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name: name.into(),
            message: format!("{}: must be finite and > 0", shown(value)),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// n = 1, M = R = G = 1: ρ = ρ_c sin(πr)/(πr), ρ_c = π/4, K = 2/π (docs/VALIDATION.md).
    #[test]
    fn n1_matches_the_analytic_profile() {
        let p = StellarProfile::polytrope(1.0, 1.0, 1.0).unwrap();
        let k = p.polytropic_constant().unwrap();
        assert!((k - 2.0 / PI).abs() < 1e-10, "K = {k}");
        assert!((p.density(0.0) - PI / 4.0).abs() < 1e-12);
        for i in 1..1000 {
            let r = i as f64 / 1000.0;
            let exact = PI / 4.0 * (PI * r).sin() / (PI * r);
            assert!(
                (p.density(r) - exact).abs() < 1e-7 * p.density(0.0),
                "r = {r}: {} vs {exact}",
                p.density(r)
            );
            assert!((p.pressure(r) - k * exact * exact).abs() < 1e-7, "r = {r}");
            // m(r) = (sin πr − πr cos πr)/π for this star.
            let m = ((PI * r).sin() - PI * r * (PI * r).cos()) / PI;
            assert!(
                (p.enclosed_mass(r) - m).abs() < 1e-7,
                "r = {r}: {} vs {m}",
                p.enclosed_mass(r)
            );
            // r(m) is ill-conditioned where ρ → 0 (δr = δm / 4πr²ρ); near the centre it is exact to
            // the table's accuracy thanks to the r³ interpolation.
            let tolerance = if r < 0.1 { 1e-6 * r } else { 1e-5 };
            assert!(
                (p.radius_of_mass(m) - r).abs() < tolerance,
                "r(m) at r = {r}: {}",
                p.radius_of_mass(m)
            );
            // A = P/ρ² = K for γ = 2 = 1 + 1/n.
            assert!(
                (p.entropy(r, 2.0) / k - 1.0).abs() < 1e-12,
                "A({r}) = {}",
                p.entropy(r, 2.0)
            );
        }
        assert_eq!(p.total_mass(), 1.0);
        assert_eq!(p.radius(), 1.0);
        assert_eq!(p.density(1.5), 0.0);
        assert!((p.entropy(1.0, 2.0) / k - 1.0).abs() < 1e-9);
    }

    #[test]
    fn mass_integrates_to_the_total() {
        for n in [1.0, 1.5, 3.0] {
            let p = StellarProfile::polytrope(n, 2.0, 3.0).unwrap();
            let integrated = StellarProfile::from_columns(
                p.radii().to_vec(),
                p.densities().to_vec(),
                p.pressures().to_vec(),
                None,
            )
            .unwrap();
            let rel = (integrated.total_mass() - 2.0).abs() / 2.0;
            assert!(
                rel < 1e-6,
                "n = {n}: ∫4πr²ρ dr = {}",
                integrated.total_mass()
            );
        }
    }

    /// dP/dr = −G m ρ / r² (Kippenhahn et al. 2012, eq. 2.5), by central differences on the table.
    #[test]
    fn hydrostatic_equilibrium() {
        for n in [1.0, 1.5, 3.0] {
            let p = StellarProfile::polytrope(n, 1.0, 1.0).unwrap();
            let (r, pr, rho, m) = (p.radii(), p.pressures(), p.densities(), p.masses());
            let scale = p.polytrope_constants().unwrap();
            let g_scale = scale.central_density * scale.central_density * scale.alpha; // ~ max |dP/dr|
            let mut worst = 0.0f64;
            let mut at = 0;
            for i in 2..r.len() - 1 {
                // Three-point derivative on an uneven grid (second order for any h₁, h₂).
                let (h1, h2) = (r[i] - r[i - 1], r[i + 1] - r[i]);
                let dpdr = (h1 * h1 * pr[i + 1] - h2 * h2 * pr[i - 1]
                    + (h2 * h2 - h1 * h1) * pr[i])
                    / (h1 * h2 * (h1 + h2));
                let rhs = -m[i] * rho[i] / (r[i] * r[i]);
                if (dpdr - rhs).abs() / g_scale > worst {
                    worst = (dpdr - rhs).abs() / g_scale;
                    at = i;
                }
            }
            assert!(
                worst < 1e-5,
                "n = {n}: worst |dP/dr + Gmρ/r²| = {worst:e} of ρ_c² α at row {at} of {}",
                r.len()
            );
        }
    }

    #[test]
    fn scaling_keeps_equilibrium_and_constants() {
        let p = StellarProfile::polytrope(1.5, 1.0, 1.0).unwrap();
        let q = p.scaled(3.0, 0.5).unwrap();
        let direct = StellarProfile::polytrope(1.5, 3.0, 0.5).unwrap();
        assert_eq!(q.total_mass(), 3.0);
        assert_eq!(q.radius(), 0.5);
        for r in [0.05, 0.2, 0.4] {
            assert!((q.density(r) / direct.density(r) - 1.0).abs() < 1e-9);
            assert!((q.pressure(r) / direct.pressure(r) - 1.0).abs() < 1e-9);
        }
        let (k1, k2) = (
            q.polytropic_constant().unwrap(),
            direct.polytropic_constant().unwrap(),
        );
        assert!((k1 / k2 - 1.0).abs() < 1e-9, "{k1} vs {k2}");
    }

    #[test]
    fn bad_columns_are_rejected_with_the_row() {
        let r = vec![0.0, 0.5, 1.0];
        let ok =
            StellarProfile::from_columns(r.clone(), vec![1.0, 0.5, 0.0], vec![1.0, 0.5, 0.0], None);
        assert!(ok.is_ok());
        let cases = [
            (
                vec![0.0, 0.5, 0.5],
                vec![1.0, 0.5, 0.0],
                vec![1.0, 0.5, 0.0],
                "row 2",
            ),
            (
                r.clone(),
                vec![1.0, -0.5, 0.0],
                vec![1.0, 0.5, 0.0],
                "row 1",
            ),
            (
                r.clone(),
                vec![1.0, 0.5, 0.0],
                vec![1.0, f64::NAN, 0.0],
                "row 1",
            ),
            (r.clone(), vec![0.0, 0.0, 0.0], vec![1.0, 0.5, 0.0], "row 0"),
        ];
        for (r, rho, p, row) in cases {
            match StellarProfile::from_columns(r, rho, p, None) {
                Err(Error::InvalidParameter { name, message }) => {
                    assert!(name == "profile" && message.contains(row), "{message}")
                }
                other => panic!("{other:?}"),
            }
        }
    }
}
