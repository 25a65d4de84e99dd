//! Stars (`setup::star`): the Lane–Emden table of `docs/VALIDATION.md`, profiles read from text
//! tables and from a MESA-format file (`tests/data/polytrope_n3.data`, an n = 3 polytrope of
//! 1 M☉, 1 R☉ written by `tests/data/make_mesa_polytrope.py`), every bad input the readers must
//! report, and particle placement checked by the SPH density of the placed particles.

use starsph::math::norm;
use std::path::{Path, PathBuf};

use starsph::pipeline::{compute_density, DensityOptions};
use starsph::setup::star::{
    check_star, place_star, read_mesa, read_table, set_smoothing_lengths, LaneEmden, PlacementMode,
    PlacementOptions, StarSpec, StellarProfile,
};
use starsph::Error;

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("starsph-star-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn write(&self, name: &str, text: &str) -> PathBuf {
        let p = self.0.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn mesa_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/polytrope_n3.data")
}

/// Asserts a parse error naming `file` at line `line` whose message contains `needle`.
fn assert_parse_error(
    result: starsph::Result<StellarProfile>,
    file: &Path,
    line: usize,
    needle: &str,
) {
    match result {
        Err(e @ Error::Parse { .. }) => {
            let shown = e.to_string();
            let Error::Parse {
                path,
                line: l,
                message,
            } = e
            else {
                unreachable!()
            };
            assert_eq!(path, file, "{shown}");
            assert_eq!(l, line, "{shown}");
            assert!(message.contains(needle), "expected '{needle}' in: {shown}");
            assert!(shown.contains(&format!("line {line}")), "{shown}");
        }
        other => panic!("expected a parse error at line {line} ({needle}), got {other:?}"),
    }
}

#[test]
fn lane_emden_table_of_validation_md() {
    // docs/VALIDATION.md: n, ξ₁, −ξ₁²θ′(ξ₁), ρ_c/ρ̄.
    let table = [
        (1.0, std::f64::consts::PI, std::f64::consts::PI, 3.28987),
        (1.5, 3.65375, 2.71406, 5.99070),
        (3.0, 6.89685, 2.01824, 54.1825),
    ];
    for (n, xi1, mass, conc) in table {
        let le = LaneEmden::solve(n).unwrap();
        for (got, want, what) in [
            (le.xi1(), xi1, "ξ₁"),
            (le.mass_coefficient(), mass, "−ξ₁²θ′"),
            (le.central_concentration(), conc, "ρc/ρ̄"),
        ] {
            assert!(
                ((got - want) / want).abs() < 1e-5,
                "n = {n}: {what} = {got}, table {want}"
            );
        }
    }
    assert!(
        matches!(LaneEmden::solve(5.0), Err(Error::InvalidParameter { name, .. }) if name == "n")
    );
}

#[test]
fn mesa_file_reads_back_as_the_polytrope() {
    let path = mesa_fixture();
    let mesa = read_mesa(&path).unwrap();
    let poly = StellarProfile::polytrope(3.0, 1.0, 1.0).unwrap();
    // The file stops at 0.999 R (log ρ of the surface would be −∞), holding all but 1.4·10⁻⁵ M.
    assert!(
        (mesa.radius() - 0.999).abs() < 1e-12,
        "R = {}",
        mesa.radius()
    );
    assert!(
        (mesa.total_mass() - 1.0).abs() < 2e-5,
        "M = {}",
        mesa.total_mass()
    );
    let rho_c = poly.density(0.0);
    let p_c = poly.pressure(0.0);
    for k in 1..=95 {
        let r = k as f64 / 100.0;
        // 200 rows, linear interpolation: Δr²ρ″/8 ≲ 10⁻⁴ ρ_c.
        assert!(
            (mesa.density(r) - poly.density(r)).abs() < 2e-4 * rho_c,
            "ρ at r = {r}: {} vs {}",
            mesa.density(r),
            poly.density(r)
        );
        assert!(
            (mesa.pressure(r) - poly.pressure(r)).abs() < 2e-4 * p_c,
            "P at r = {r}"
        );
        assert!(
            (mesa.enclosed_mass(r) - poly.enclosed_mass(r)).abs() < 1e-4,
            "m at r = {r}"
        );
    }
    // Placing particles on it works like on the polytrope.
    let star = place_star(&mesa, &PlacementOptions::new(3000)).unwrap();
    check_star(
        &star.particles,
        mesa.total_mass(),
        mesa.radius(),
        star.outer_tolerance,
    )
    .unwrap();
}

/// The fixture with only the given data columns kept (header block unchanged).
fn mesa_with_columns(keep: &[&str]) -> String {
    let text = std::fs::read_to_string(mesa_fixture()).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let names: Vec<&str> = lines[5].split_whitespace().collect();
    let idx: Vec<usize> = names
        .iter()
        .enumerate()
        .filter(|(_, n)| keep.contains(n))
        .map(|(k, _)| k)
        .collect();
    let mut out: Vec<String> = lines[..4].iter().map(|s| s.to_string()).collect();
    out.push((1..=idx.len()).map(|k| format!("{k:>40}")).collect());
    for line in &lines[5..] {
        let f: Vec<&str> = line.split_whitespace().collect();
        out.push(idx.iter().map(|&k| format!("{:>40}", f[k])).collect());
    }
    out.join("\n") + "\n"
}

#[test]
fn mesa_log_columns_agree_with_linear_ones() {
    let dir = TempDir::new("mesa-log");
    let linear = read_mesa(&mesa_fixture()).unwrap();
    let logs = read_mesa(&dir.write(
        "log.data",
        &mesa_with_columns(&["zone", "logR", "logRho", "logP"]),
    ))
    .unwrap();
    for k in 1..99 {
        let r = k as f64 / 100.0;
        assert!(
            (logs.density(r) / linear.density(r) - 1.0).abs() < 1e-9,
            "r = {r}"
        );
        assert!(
            (logs.pressure(r) / linear.pressure(r) - 1.0).abs() < 1e-9,
            "r = {r}"
        );
        // No mass column here: m is integrated from ρ (linear in r between 200 rows).
        assert!(
            (logs.enclosed_mass(r) - linear.enclosed_mass(r)).abs() < 2e-3,
            "m at r = {r}"
        );
    }
}

#[test]
fn mesa_bad_inputs_name_file_and_line() {
    let dir = TempDir::new("mesa-bad");
    let good = std::fs::read_to_string(mesa_fixture()).unwrap();
    let lines: Vec<&str> = good.lines().collect();
    let with_line = |k: usize, f: &dyn Fn(&str) -> String| -> String {
        let mut v: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        v[k - 1] = f(lines[k - 1]);
        v.join("\n") + "\n"
    };
    // Fields of data line k: zone mass logR radius logRho rho logP pressure.
    let set_field = |k: usize, field: usize, value: &str| {
        with_line(k, &|l: &str| {
            let mut f: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            f[field] = value.to_string();
            f.iter().map(|x| format!("{x:>40}")).collect()
        })
    };
    // Line 7 is the surface row (zone 1), line 206 the centre (zone 200).
    let p = dir.write("negative_rho.data", &set_field(50, 5, "-1.0E+00"));
    assert_parse_error(read_mesa(&p), &p, 50, "rho");
    let p = dir.write("negative_p.data", &set_field(60, 7, "-3.0E+10"));
    assert_parse_error(read_mesa(&p), &p, 60, "pressure");
    let p = dir.write("nan.data", &set_field(70, 3, "NaN"));
    assert_parse_error(read_mesa(&p), &p, 70, "radius");
    let p = dir.write("not_a_number.data", &set_field(71, 5, "1.2.3"));
    assert_parse_error(read_mesa(&p), &p, 71, "not a number");
    // Radius out of order: row of line 80 given the radius of line 90 (inner, smaller).
    let inner = lines[89].split_whitespace().nth(3).unwrap().to_string();
    let p = dir.write("non_monotonic.data", &set_field(80, 3, &inner));
    let e = read_mesa(&p).unwrap_err().to_string();
    assert!(
        e.contains("non_monotonic.data") && e.contains("radius") && e.contains("does not increase"),
        "{e}"
    );
    // Missing column.
    let p = dir.write(
        "no_pressure.data",
        &mesa_with_columns(&["zone", "mass", "radius", "rho"]),
    );
    assert_parse_error(read_mesa(&p), &p, 6, "no pressure column");
    // Cut short: in the middle of a row, and before the column names.
    let cut = &good[..good.len() - 150];
    let p = dir.write("cut_row.data", cut);
    assert_parse_error(read_mesa(&p), &p, 206, "cut short");
    let p = dir.write("cut_header.data", &(lines[..5].join("\n") + "\n"));
    assert_parse_error(read_mesa(&p), &p, 6, "cut short");
    let p = dir.write(
        "header_mismatch.data",
        &with_line(3, &|l: &str| {
            l.rsplit_once(' ').map_or("", |(a, _)| a).to_string()
        }),
    );
    assert_parse_error(read_mesa(&p), &p, 3, "header values");
    let p = dir.write("empty.data", "");
    assert!(matches!(read_mesa(&p), Err(Error::File { .. })));
    assert!(matches!(
        read_mesa(&dir.0.join("missing.data")),
        Err(Error::Io { .. })
    ));
}

#[test]
fn text_table_round_trip_and_u_column() {
    let dir = TempDir::new("table");
    let poly = StellarProfile::polytrope(1.5, 1.0, 1.0).unwrap();
    let path = dir.0.join("n15.txt");
    poly.write_table(&path).unwrap();
    let back = read_table(&path, 5.0 / 3.0).unwrap();
    assert_eq!(back.radii(), poly.radii());
    assert_eq!(back.densities(), poly.densities());
    assert_eq!(back.pressures(), poly.pressures());
    assert_eq!(back.masses(), poly.masses());

    // r rho u (comma-separated, other names), no mass: P = (γ − 1) ρ u, m integrated.
    let mut text = String::from("# radius, density, internal_energy, T\n");
    for k in 0..=100 {
        let r = k as f64 / 100.0;
        let (rho, p) = (poly.density(r), poly.pressure(r));
        let u = if rho > 0.0 {
            p / (rho * 2.0 / 3.0)
        } else {
            0.0
        };
        text.push_str(&format!("{r:e}, {rho:e}, {u:e}, 1e4\n"));
    }
    let t = read_table(&dir.write("u.txt", &text), 5.0 / 3.0).unwrap();
    for r in [0.1, 0.4, 0.8] {
        assert!(
            (t.pressure(r) / poly.pressure(r) - 1.0).abs() < 1e-3,
            "r = {r}"
        );
    }
    assert!(
        (t.total_mass() - 1.0).abs() < 1e-3,
        "M = {}",
        t.total_mass()
    );
}

#[test]
fn text_table_bad_inputs_name_file_and_line() {
    let dir = TempDir::new("table-bad");
    let head = "# r rho P\n";
    let cases: [(&str, String, usize, &str); 9] = [
        (
            "non_monotonic",
            format!("{head}0 1 1\n0.5 0.5 0.5\n0.4 0.2 0.2\n1 0 0\n"),
            4,
            "does not increase",
        ),
        (
            "negative_rho",
            format!("{head}0 1 1\n0.5 -0.5 0.5\n1 0 0\n"),
            3,
            "column rho",
        ),
        (
            "negative_p",
            format!("{head}0 1 1\n0.5 0.5 -0.5\n1 0 0\n"),
            3,
            "column P",
        ),
        (
            "nan",
            format!("{head}0 1 1\n0.5 nan 0.5\n1 0 0\n"),
            3,
            "column rho",
        ),
        (
            "cut_short",
            format!("{head}0 1 1\n0.5 0.5 0.5\n1 0"),
            4,
            "cut short",
        ),
        (
            "no_pressure",
            "# r rho T\n0 1 1\n1 0 0\n".to_string(),
            1,
            "no pressure or internal energy column",
        ),
        (
            "no_radius",
            "# x rho P\n0 1 1\n1 0 0\n".to_string(),
            1,
            "no radius column",
        ),
        ("no_header", "0 1 1\n1 0 0\n".to_string(), 1, "header"),
        (
            "negative_u",
            "# r rho u\n0 1 1\n0.5 1 -1\n1 0 0\n".to_string(),
            3,
            "negative",
        ),
    ];
    for (name, text, line, needle) in cases {
        let p = dir.write(&format!("{name}.txt"), &text);
        assert_parse_error(read_table(&p, 5.0 / 3.0), &p, line, needle);
    }
    let p = dir.write("only_header.txt", head);
    assert!(matches!(read_table(&p, 5.0 / 3.0), Err(Error::File { .. })));
    let p = dir.write("u_gamma.txt", "# r rho u\n0 1 1\n1 0 0\n");
    assert!(
        matches!(read_table(&p, 1.0), Err(Error::InvalidParameter { name, .. }) if name == "gamma")
    );
}

/// Mass-weighted SPH density of the particles in radial bins against the profile.
fn density_ratios(
    profile: &StellarProfile,
    mode: PlacementMode,
    particles: usize,
    bins: &[(f64, f64)],
) -> Vec<f64> {
    let star = place_star(
        profile,
        &PlacementOptions {
            mode,
            ..PlacementOptions::new(particles)
        },
    )
    .unwrap();
    let mut p = star.particles;
    compute_density(
        &mut p,
        &DensityOptions {
            neighbours: 48,
            ..Default::default()
        },
    )
    .unwrap();
    bins.iter()
        .map(|&(lo, hi)| {
            let (mut sph, mut exact, mut w) = (0.0, 0.0, 0.0);
            for i in 0..p.len() {
                let q = p.position[i];
                let r = norm(&q);
                if r >= lo && r < hi {
                    sph += p.mass[i] * p.density[i];
                    exact += p.mass[i] * profile.density(r);
                    w += p.mass[i];
                }
            }
            assert!(w > 0.0, "empty bin {lo}..{hi}");
            sph / exact
        })
        .collect()
}

/// ~20k particles, N_N = 48, n = 1.5: in 0.1 R ≤ r ≤ 0.8 R the binned SPH density follows the
/// profile to a few per cent (measured: stretch 0.992–1.022, equal spacing 0.983–0.998). Not beyond:
/// near the centre the kernel averages over the peak (the smoothing bias 0.3 h² ∇²ρ is negative
/// there, −0.8 % in the central bin) and a bin holds few particles; near the surface ρ falls to 0
/// within a kernel width, so the kernel average takes in the denser gas inside (ρ_SPH/ρ = 1.08 and
/// 1.46 in the outer two bins with stretch, 1.02 and 1.10 with equal spacing, whose h stays small
/// there), only partly offset by the empty half of the neighbourhood beyond the last particles.
#[test]
fn placed_particles_have_the_profile_density() {
    let profile = StellarProfile::polytrope(1.5, 1.0, 1.0).unwrap();
    let bins: Vec<(f64, f64)> = (0..10)
        .map(|k| (k as f64 * 0.1, (k + 1) as f64 * 0.1))
        .collect();
    for mode in [PlacementMode::Stretch, PlacementMode::EqualSpacing] {
        let ratios = density_ratios(&profile, mode, 20_000, &bins);
        let shown: Vec<String> = ratios.iter().map(|r| format!("{r:.4}")).collect();
        eprintln!(
            "{mode}: ρ_SPH/ρ in bins of 0.1 R from the centre: {}",
            shown.join(" ")
        );
        for k in 1..8 {
            assert!(
                (ratios[k] - 1.0).abs() < 0.04,
                "{mode}: bin {:?}: ρ_SPH/ρ = {}",
                bins[k],
                ratios[k]
            );
        }
    }
}

#[test]
fn placement_mass_radius_modes_and_h_helper() {
    let profile = StellarProfile::polytrope(3.0, 2.0, 0.5).unwrap();
    for mode in [PlacementMode::Stretch, PlacementMode::EqualSpacing] {
        let star = place_star(
            &profile,
            &PlacementOptions {
                mode,
                gamma: 1.4,
                star_id: 2,
                ..PlacementOptions::new(5000)
            },
        )
        .unwrap();
        let p = &star.particles;
        assert!(p.len().abs_diff(5000) < 50, "{mode}: N = {}", p.len());
        check_star(p, 2.0, 0.5, star.outer_tolerance).unwrap();
        assert!((p.mass.iter().sum::<f64>() - 2.0).abs() < 1e-12);
        assert!(p.star.iter().all(|&s| s == 2));
        assert!(p.velocity.iter().all(|v| *v == [0.0; 3]));
        // u = P/((γ − 1)ρ) at each particle.
        for i in (0..p.len()).step_by(97) {
            let q = p.position[i];
            let r = norm(&q);
            let u = profile.pressure(r) / (0.4 * profile.density(r));
            assert!((p.internal_energy[i] / u - 1.0).abs() < 1e-12);
        }
        match mode {
            PlacementMode::Stretch => assert!(p.mass.iter().all(|&m| m == p.mass[0])),
            PlacementMode::EqualSpacing => {
                // m_i ∝ ρ(r_i): the central particle outweighs the outermost.
                let (min, max) = p
                    .mass
                    .iter()
                    .fold((f64::INFINITY, 0.0f64), |(a, b), &m| (a.min(m), b.max(m)));
                assert!(max / min > 100.0, "{max} / {min}");
            }
        }
        let mut p = star.particles.clone();
        set_smoothing_lengths(&mut p, 48).unwrap();
        assert!(p.smoothing_length.iter().all(|&h| h > 0.0 && h.is_finite()));
    }
}

#[test]
fn spec_builds_a_star_from_a_mesa_file_scaled() {
    let text = format!(
        "particles = 2000\nmass = 2.0\nmode = \"equal-spacing\"\nprofile = {{ kind = \"mesa\", path = \"{}\" }}\n",
        "polytrope_n3.data"
    );
    let spec: StarSpec = toml::from_str(&text).unwrap();
    let base = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let star = spec.build(&base, "initial").unwrap();
    assert_eq!(star.profile.total_mass(), 2.0);
    assert!((star.profile.radius() - 0.999).abs() < 1e-12);
    let mut missing = spec.clone();
    missing.profile = starsph::setup::star::ProfileSource::Table {
        path: "nope.txt".into(),
    };
    assert!(matches!(
        missing.build(&base, "initial"),
        Err(Error::Io { .. })
    ));
}
