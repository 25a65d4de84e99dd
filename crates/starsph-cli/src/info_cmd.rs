//! `starsph info`: what a snapshot holds, at a glance — its header, particle count, mass,
//! energies, extents, ranges of h and ρ, centre of mass and stars — as text or as JSON. For a
//! `.sph` snapshot also the ranges of μ (`meanmolecular`) and of the temperature of the ideal gas
//! plus radiation (`eos::GasRadiation`) over the particles with u > 0, ρ > 0 and μ > 0.

use anyhow::{Context, Result};
use clap::Args;
use starsph::eos::GasRadiation;
use starsph::exact_sum::ExactSum;
use starsph::io::{self, sph, text, Format, SphHeader};
use starsph::point_mass::PointMasses;
use starsph::Particles;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::io::Write;
use std::path::{Path, PathBuf};

/// Arguments of `starsph info`.
#[derive(Args)]
pub(crate) struct InfoArgs {
    /// The snapshot (`.sph`, `.hdf5`/`.h5` with the feature `hdf5`, or a text table: then only
    /// what its columns hold).
    snapshot: PathBuf,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

/// Minimum, median and maximum of some values.
struct Range {
    min: f64,
    median: f64,
    max: f64,
}

/// The range of `values` (none when empty). The median of an even count is the mean of the two
/// middle values.
fn range(values: &[f64]) -> Option<Range> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_unstable_by(f64::total_cmp);
    let n = v.len();
    let median = if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    };
    Some(Range {
        min: v[0],
        median,
        max: v[n - 1],
    })
}

/// The temperatures of a snapshot's gas (ideal gas plus radiation, from ρ, u and μ).
struct Temperature {
    /// Over the particles with u > 0, ρ > 0 and μ > 0 (finite), if any.
    range: Option<Range>,
    /// How many particles that is.
    count: usize,
}

/// T (K) of the ideal gas plus radiation for every particle with u, ρ and μ finite and > 0.
fn temperatures(p: &Particles) -> Temperature {
    let positive = |v: f64| v.is_finite() && v > 0.0;
    let t: Vec<f64> = (0..p.len())
        .filter(|&i| {
            positive(p.internal_energy[i])
                && positive(p.density[i])
                && positive(p.mean_molecular_weight[i])
        })
        .map(|i| {
            GasRadiation::temperature_of(
                p.density[i],
                p.internal_energy[i],
                p.mean_molecular_weight[i],
            )
        })
        .collect();
    Temperature {
        range: range(&t),
        count: t.len(),
    }
}

/// A star of the snapshot: its `cc` tag, particle count and mass.
struct Star {
    tag: i32,
    particles: usize,
    mass: f64,
}

/// What `info` reports.
struct Summary {
    format: &'static str,
    header: Option<(SphHeader, bool)>,
    columns: Option<Vec<String>>,
    particles: usize,
    total_mass: f64,
    kinetic: Option<f64>,
    internal: Option<f64>,
    potential: Option<f64>,
    extent: [(f64, f64); 3],
    h: Option<Range>,
    rho: Option<Range>,
    mu: Option<Range>,
    temperature: Option<Temperature>,
    centre_of_mass: [f64; 3],
    stars: Vec<Star>,
    /// The point masses of a `.sph` file (its records with u = 0), listed apart from the gas.
    point_masses: PointMasses,
}

/// Σ f(i) over the particles, exactly rounded (independent of the order).
fn sum(n: usize, f: impl Fn(usize) -> f64) -> f64 {
    let mut s = ExactSum::new();
    for i in 0..n {
        s.add(f(i));
    }
    s.value()
}

fn summarise(
    p: &Particles,
    format: &'static str,
    header: Option<(SphHeader, bool)>,
    columns: Option<Vec<String>>,
) -> Summary {
    let n = p.len();
    let has = |name: &str| columns.as_ref().is_none_or(|c| c.iter().any(|c| c == name));
    let total_mass = sum(n, |i| p.mass[i]);
    let kinetic = (has("vx") && has("vy") && has("vz")).then(|| {
        0.5 * sum(n, |i| {
            let v = p.velocity[i];
            p.mass[i] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        })
    });
    let internal = has("u").then(|| sum(n, |i| p.mass[i] * p.internal_energy[i]));
    // Text tables hold no potential; a `.sph` file holds grpot.
    let potential = header
        .is_some()
        .then(|| 0.5 * sum(n, |i| p.mass[i] * p.potential[i]));
    let extent = std::array::from_fn(|k| {
        p.position
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), x| {
                (lo.min(x[k]), hi.max(x[k]))
            })
    });
    let centre_of_mass =
        std::array::from_fn(|k| sum(n, |i| p.mass[i] * p.position[i][k]) / total_mass);
    let h = if has("h") {
        range(&p.smoothing_length)
    } else {
        None
    };
    let rho = if has("rho") { range(&p.density) } else { None };
    // Only a `.sph` file holds μ (`meanmolecular`).
    let mu = header
        .is_some()
        .then(|| range(&p.mean_molecular_weight))
        .flatten();
    let temperature = header.is_some().then(|| temperatures(p));
    let mut stars = Vec::new();
    if header.is_some() {
        let mut by_tag: BTreeMap<i32, (usize, ExactSum)> = BTreeMap::new();
        for (i, &tag) in p.star.iter().enumerate() {
            let e = by_tag.entry(tag).or_insert_with(|| (0, ExactSum::new()));
            e.0 += 1;
            e.1.add(p.mass[i]);
        }
        stars = by_tag
            .into_iter()
            .map(|(tag, (particles, mass))| Star {
                tag,
                particles,
                mass: mass.value(),
            })
            .collect();
    }
    Summary {
        format,
        header,
        columns,
        particles: n,
        total_mass,
        kinetic,
        internal,
        potential,
        extent,
        h,
        rho,
        mu,
        temperature,
        centre_of_mass,
        stars,
        point_masses: PointMasses::new(),
    }
}

/// A number as Rust writes it shortest (it reads back to the same bits), in exponent form when
/// it is very small or very large; also valid JSON for finite values.
fn num(x: f64) -> String {
    if x == 0.0 || (1e-5..1e16).contains(&x.abs()) {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

/// [`num`] for JSON: `null` for a value that is not finite.
fn jnum(x: f64) -> String {
    if x.is_finite() {
        num(x)
    } else {
        "null".to_string()
    }
}

/// A JSON string literal.
fn jstr(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + 2);
    out.push('"');
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            '\n' => out.push_str("\\n"),
            '\r' => out.push_str("\\r"),
            '\t' => out.push_str("\\t"),
            c if (c as u32) < 0x20 => {
                let _ = write!(out, "\\u{:04x}", c as u32);
            }
            c => out.push(c),
        }
    }
    out.push('"');
    out
}

/// The header fields of a `.sph` file, in the order of the record (`ntot` and `ncooling` as
/// written on output), as (name, value).
fn header_fields(h: &SphHeader, ntot: usize, cooling: bool) -> Vec<(&'static str, String)> {
    let i = |v: i32| v.to_string();
    vec![
        ("ntot", ntot.to_string()),
        ("nnopt", i(h.nnopt)),
        ("hco", num(h.hco)),
        ("hfloor", num(h.hfloor)),
        ("sep0", num(h.sep0)),
        ("tf", num(h.tf)),
        ("dtout", num(h.dtout)),
        ("nout", i(h.nout)),
        ("nit", i(h.nit)),
        ("t", num(h.t)),
        ("nav", i(h.nav)),
        ("alpha", num(h.alpha)),
        ("beta", num(h.beta)),
        ("tjumpahead", num(h.tjumpahead)),
        ("ngr", i(h.ngr)),
        ("nrelax", i(h.nrelax)),
        ("trelax", num(h.trelax)),
        ("dt", num(h.dt)),
        ("omega2", num(h.omega2)),
        ("ncooling", i(i32::from(cooling))),
        ("erad", num(h.erad)),
        ("ndisplace", i(h.ndisplace)),
        ("displacex", num(h.displacex)),
        ("displacey", num(h.displacey)),
        ("displacez", num(h.displacez)),
    ]
}

fn text_report(path: &Path, s: &Summary) -> String {
    let mut o = String::new();
    let mut line = |key: &str, value: String| {
        let _ = writeln!(o, "{key:<18} {value}");
    };
    line("file", format!("{} ({})", path.display(), s.format));
    if let Some((h, cooling)) = &s.header {
        line("time", format!("t = {}", num(h.t)));
        let fields: Vec<String> = header_fields(h, s.particles + s.point_masses.len(), *cooling)
            .into_iter()
            .map(|(k, v)| format!("{k} = {v}"))
            .collect();
        for chunk in fields.chunks(6) {
            line("header", chunk.join(", "));
        }
    }
    if let Some(c) = &s.columns {
        line("columns", c.join(" "));
    }
    line("particles", s.particles.to_string());
    line("total mass", num(s.total_mass));
    if let Some(k) = s.kinetic {
        line("kinetic energy", format!("{}  (½ Σ m v²)", num(k)));
    }
    if let Some(u) = s.internal {
        line("internal energy", format!("{}  (Σ m u)", num(u)));
    }
    if let Some(w) = s.potential {
        line(
            "potential energy",
            format!("{}  (½ Σ m φ, from the stored grpot column)", num(w)),
        );
    }
    for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
        let (lo, hi) = s.extent[k];
        line(axis, format!("min {}  max {}", num(lo), num(hi)));
    }
    for (name, r) in [("h", &s.h), ("rho", &s.rho), ("mu", &s.mu)] {
        if let Some(r) = r {
            line(
                name,
                format!(
                    "min {}  median {}  max {}",
                    num(r.min),
                    num(r.median),
                    num(r.max)
                ),
            );
        }
    }
    if let Some(t) = &s.temperature {
        let value = match &t.range {
            Some(r) => format!(
                "min {}  median {}  max {}  (K, ideal gas + radiation, {} particles with u, rho, mu > 0)",
                num(r.min),
                num(r.median),
                num(r.max),
                t.count
            ),
            None => "none (no particle has u, rho and mu > 0)".to_string(),
        };
        line("temperature", value);
    }
    let c = s.centre_of_mass;
    line(
        "centre of mass",
        format!("{} {} {}", num(c[0]), num(c[1]), num(c[2])),
    );
    if s.header.is_some() {
        line("stars", s.stars.len().to_string());
        for star in &s.stars {
            line(
                &format!("  cc = {}", star.tag),
                format!("{} particles, mass {}", star.particles, num(star.mass)),
            );
        }
    }
    let pm = &s.point_masses;
    if !pm.is_empty() {
        line(
            "point masses",
            format!(
                "{}  (records with u = 0; not counted in the particles above)",
                pm.len()
            ),
        );
        for k in 0..pm.len() {
            let x = pm.position[k];
            line(
                &format!("  point mass {k}"),
                format!(
                    "mass {}  position {} {} {}  softening {}  accreted mass {}",
                    num(pm.mass[k]),
                    num(x[0]),
                    num(x[1]),
                    num(x[2]),
                    num(pm.softening[k]),
                    ACCRETED_UNKNOWN
                ),
            );
        }
    }
    o
}

/// What `info` says of a point mass's accreted mass: a `.sph` record has no field for it.
const ACCRETED_UNKNOWN: &str = "not stored in .sph files";

fn json_report(path: &Path, s: &Summary) -> String {
    let mut f: Vec<String> = Vec::new();
    f.push(format!("\"file\": {}", jstr(&path.display().to_string())));
    f.push(format!("\"format\": {}", jstr(s.format)));
    if let Some((h, cooling)) = &s.header {
        let fields: Vec<String> = header_fields(h, s.particles + s.point_masses.len(), *cooling)
            .into_iter()
            .map(|(k, v)| {
                // Header reals may be any f64 the file held: NaN and inf become null.
                let v = if v.parse::<f64>().is_ok_and(|x| !x.is_finite()) {
                    "null".to_string()
                } else {
                    v
                };
                format!("{}: {v}", jstr(k))
            })
            .collect();
        f.push(format!("\"header\": {{{}}}", fields.join(", ")));
    }
    if let Some(c) = &s.columns {
        let names: Vec<String> = c.iter().map(|c| jstr(c)).collect();
        f.push(format!("\"columns\": [{}]", names.join(", ")));
    }
    f.push(format!("\"particles\": {}", s.particles));
    f.push(format!("\"total_mass\": {}", jnum(s.total_mass)));
    if let Some(k) = s.kinetic {
        f.push(format!("\"kinetic_energy\": {}", jnum(k)));
    }
    if let Some(u) = s.internal {
        f.push(format!("\"internal_energy\": {}", jnum(u)));
    }
    if let Some(w) = s.potential {
        f.push(format!("\"potential_energy\": {}", jnum(w)));
        f.push(
            "\"potential_energy_from\": \"half the sum of m grpot (the stored grpot column)\""
                .into(),
        );
    }
    let ext: Vec<String> = ["x", "y", "z"]
        .into_iter()
        .enumerate()
        .map(|(k, axis)| {
            let (lo, hi) = s.extent[k];
            format!("\"{axis}\": [{}, {}]", jnum(lo), jnum(hi))
        })
        .collect();
    f.push(format!("\"extent\": {{{}}}", ext.join(", ")));
    for (name, r) in [("h", &s.h), ("rho", &s.rho), ("mu", &s.mu)] {
        if let Some(r) = r {
            f.push(format!(
                "\"{name}\": {{\"min\": {}, \"median\": {}, \"max\": {}}}",
                jnum(r.min),
                jnum(r.median),
                jnum(r.max)
            ));
        }
    }
    if let Some(t) = &s.temperature {
        let range = match &t.range {
            Some(r) => format!(
                "\"min\": {}, \"median\": {}, \"max\": {}, ",
                jnum(r.min),
                jnum(r.median),
                jnum(r.max)
            ),
            None => String::new(),
        };
        f.push(format!(
            "\"temperature\": {{{range}\"particles\": {}, \"unit\": \"K\", \"eos\": \"gas-radiation\"}}",
            t.count
        ));
    }
    let c = s.centre_of_mass;
    f.push(format!(
        "\"centre_of_mass\": [{}, {}, {}]",
        jnum(c[0]),
        jnum(c[1]),
        jnum(c[2])
    ));
    if s.header.is_some() {
        let stars: Vec<String> = s
            .stars
            .iter()
            .map(|st| {
                format!(
                    "{{\"cc\": {}, \"particles\": {}, \"mass\": {}}}",
                    st.tag,
                    st.particles,
                    jnum(st.mass)
                )
            })
            .collect();
        f.push(format!("\"stars\": [{}]", stars.join(", ")));
    }
    let pm = &s.point_masses;
    if !pm.is_empty() {
        let list: Vec<String> = (0..pm.len())
            .map(|k| {
                let x = pm.position[k];
                format!(
                    "{{\"mass\": {}, \"position\": [{}, {}, {}], \"softening\": {}, \
                     \"accreted_mass\": null}}",
                    jnum(pm.mass[k]),
                    jnum(x[0]),
                    jnum(x[1]),
                    jnum(x[2]),
                    jnum(pm.softening[k])
                )
            })
            .collect();
        f.push(format!("\"point_masses\": [{}]", list.join(", ")));
    }
    format!("{{\n  {}\n}}\n", f.join(",\n  "))
}

/// Runs `starsph info`.
pub(crate) fn run(a: InfoArgs) -> Result<()> {
    super::stdio::check_stdout()?;
    let path = &a.snapshot;
    let context = || format!("cannot read {}", path.display());
    let summary = if io::is_hdf5(path) {
        let snap = io::read_snapshot(path).with_context(context)?;
        let header = Some((snap.header, snap.cooling.is_some()));
        summarise(&snap.particles, "HDF5 snapshot", header, None)
    } else {
        match Format::from_path(path) {
            Format::Sph => {
                let (snap, pm) = sph::read_with_point_masses(path).with_context(context)?;
                let header = Some((snap.header, snap.cooling.is_some()));
                let mut s = summarise(&snap.particles, "StarSmasher .sph snapshot", header, None);
                s.point_masses = pm;
                s
            }
            Format::Text => {
                let table = text::read(path).with_context(context)?;
                summarise(&table.particles, "text table", None, Some(table.columns))
            }
        }
    };
    let report = if a.json {
        json_report(path, &summary)
    } else {
        text_report(path, &summary)
    };
    super::stdio::write_stdout(|w| w.write_all(report.as_bytes()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranges_and_numbers() {
        let r = range(&[3.0, 1.0, 2.0, 10.0]).unwrap();
        assert_eq!((r.min, r.median, r.max), (1.0, 2.5, 10.0));
        let r = range(&[5.0, -1.0, 2.0]).unwrap();
        assert_eq!((r.min, r.median, r.max), (-1.0, 2.0, 5.0));
        assert!(range(&[]).is_none());
        assert_eq!(num(2.0), "2");
        assert_eq!(num(0.125), "0.125");
        assert_eq!(num(1e30), "1e30");
        assert_eq!(num(-2.5e-9), "-2.5e-9");
        assert_eq!(jnum(f64::NAN), "null");
        assert_eq!(jstr("a\"b\\c\n"), "\"a\\\"b\\\\c\\n\"");
    }
}
