//! Readers of tabulated stellar profiles: a plain text table ([`read_table`]) and a MESA
//! `profile*.data` file ([`read_mesa`]). Both give a [`StellarProfile`] in code units; every error
//! names the file and the line (and the column where one is at fault).
//!
//! Both read within the limits of [`crate::io::limits`]: lines of at most 1 MiB, headers of at most
//! 4096 columns, files of at most 256 MiB. A UTF-8 byte-order mark at the start is skipped, lines
//! end in LF or CRLF, and a carriage return that does not end a line is an error.
//!
//! ## Text table (`docs/FORMATS.md` §3 style)
//! Fields separated by whitespace or commas, `#` starts a comment, the first comment line names the
//! columns; names are matched ignoring case, unknown columns are ignored:
//!
//! | quantity | accepted names | needed |
//! |---|---|---|
//! | radius r | `r`, `radius` | yes |
//! | density ρ | `rho`, `density` | yes |
//! | pressure P | `p`, `pressure` | P or u |
//! | specific internal energy u | `u`, `internal_energy` | P or u (P = (γ − 1) ρ u; P wins when both are given) |
//! | enclosed mass m | `m`, `mass` | no (integrated from ρ when absent) |
//!
//! Values are in code units. Rows go from the centre outwards.
//!
//! ## MESA profile
//! Line 1 numbers the header columns, line 2 names them, line 3 gives their values; after one or
//! more blank lines come a line numbering the data columns, a line naming them, and the data rows,
//! which MESA lists from the surface to the centre (they are reversed here). Columns used (the
//! first found of each group, in this order):
//!
//! | quantity | MESA columns (unit) |
//! |---|---|
//! | radius | `radius` (R☉), `logR` (log₁₀ R☉), `radius_cm` (cm) |
//! | density | `rho` (g cm⁻³), `logRho` (log₁₀ g cm⁻³) |
//! | pressure | `pressure` (dyn cm⁻²), `logP` (log₁₀ dyn cm⁻²) |
//! | enclosed mass (optional) | `mass` (M☉) |
//!
//! cgs values are converted with the constants of [`units`](super::units).

use std::path::Path;

use super::profile::{check_columns, StellarProfile};
use super::units::{DENSITY_CGS, PRESSURE_CGS, SOLAR_RADIUS_CM};
use crate::error::{shown, Error, Result};
use crate::io::limits::{name_list, shorten, too_many_columns, Limits, LineReader, MAX_COLUMNS};
use crate::io::text::{split_fields, split_fields_at_most};

/// The lines of a file as text, 1-based numbers attached, read within
/// [`Limits::PROFILE`] (lines of at most 1 MiB, 256 MiB in all; a UTF-8 byte-order mark skipped,
/// LF or CRLF line endings, CR alone rejected).
fn read_lines(path: &Path) -> Result<Vec<(usize, String)>> {
    let mut reader = LineReader::open(path, Limits::PROFILE)?;
    let mut lines = Vec::new();
    while let Some((number, text)) = reader.next_line()? {
        lines.push((number, text.to_string()));
    }
    if lines.is_empty() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "empty file".into(),
        });
    }
    Ok(lines)
}

/// Parses field `field` of column `name`; the error names line and column, and rejects NaN and ±∞.
fn number(path: &Path, line: usize, name: &str, field: &str) -> Result<f64> {
    let parse_err = |message: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    crate::io::text::parse_field(field, name).map_err(parse_err)
}

/// Builds the profile, mapping a bad row of [`check_columns`] to its line.
fn build(
    path: &Path,
    lines: &[usize],
    r: Vec<f64>,
    rho: Vec<f64>,
    p: Vec<f64>,
    m: Option<Vec<f64>>,
) -> Result<StellarProfile> {
    if let Err((row, message)) = check_columns(&r, &rho, &p, m.as_deref()) {
        let line = lines.get(row).copied().unwrap_or(0);
        return Err(Error::Parse {
            path: path.to_path_buf(),
            line,
            message,
        });
    }
    StellarProfile::from_columns(r, rho, p, m)
}

/// Reads a text profile table (see the module docs); `gamma` converts a `u` column to P = (γ − 1)ρu
/// and is not used otherwise.
///
/// # Errors
/// [`Error::Io`] (cannot read), [`Error::File`] (empty, larger than 256 MiB, no header, no data
/// rows), [`Error::Parse`] naming the line: a line longer than 1 MiB, a carriage return that does
/// not end a line, text that is not UTF-8, a data line before the header, a header of more than
/// 4096 columns, a header without a radius,
/// density or pressure/energy column or repeating one, a row with the wrong number of fields (a file
/// cut short), a field that is not a number, NaN or ±∞, a negative ρ, P, u or m, radii not strictly
/// increasing, a decreasing mass. [`Error::InvalidParameter`] naming `gamma` when a `u` column needs
/// γ > 1 and γ is not.
pub fn read_table(path: &Path, gamma: f64) -> Result<StellarProfile> {
    let parse_err = |line: usize, message: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    let mut header: Option<(usize, Vec<String>)> = None;
    let mut rows: Vec<(usize, Vec<f64>)> = Vec::new();
    let mut ncols = 0;
    for (line_no, line) in read_lines(path)? {
        let (data, comment) = match line.find('#') {
            Some(at) => (&line[..at], Some(&line[at + 1..])),
            None => (&line[..], None),
        };
        let data = data.trim();
        if header.is_none() {
            if !data.is_empty() {
                return Err(parse_err(
                    line_no,
                    "data line before the header comment that names the columns (e.g. `# r rho P`)"
                        .into(),
                ));
            }
            if let Some(c) = comment {
                let names: Vec<String> = split_fields_at_most(c.trim(), MAX_COLUMNS)
                    .ok_or_else(|| too_many_columns(path, line_no))?
                    .into_iter()
                    .map(str::to_string)
                    .collect();
                ncols = names.len();
                header = Some((line_no, names));
            }
            continue;
        }
        if data.is_empty() {
            continue;
        }
        let fields = split_fields(data);
        if fields.len() != ncols {
            return Err(parse_err(
                line_no,
                format!(
                    "expected {ncols} fields, found {} (a row cut short?)",
                    fields.len()
                ),
            ));
        }
        let names = header.as_ref().map(|h| &h.1);
        let mut values = Vec::with_capacity(ncols);
        for (k, field) in fields.iter().enumerate() {
            let name = names.and_then(|n| n.get(k)).map_or("?", String::as_str);
            values.push(number(path, line_no, name, field)?);
        }
        rows.push((line_no, values));
    }
    let Some((header_line, names)) = header else {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "no header comment line naming the columns (e.g. `# r rho P`)".into(),
        });
    };
    let find = |aliases: &[&str], what: &str| -> Result<Option<usize>> {
        let hits: Vec<usize> = names
            .iter()
            .enumerate()
            .filter(|(_, n)| aliases.iter().any(|a| n.eq_ignore_ascii_case(a)))
            .map(|(k, _)| k)
            .collect();
        match hits.as_slice() {
            [] => Ok(None),
            [k] => Ok(Some(*k)),
            _ => Err(parse_err(
                header_line,
                format!(
                    "the {what} column is named more than once ({})",
                    aliases.join(", ")
                ),
            )),
        }
    };
    let missing = |what: &str, aliases: &str| {
        parse_err(
            header_line,
            format!(
                "no {what} column: name one {aliases} (header: {})",
                name_list(&names)
            ),
        )
    };
    let col_r =
        find(&["r", "radius"], "radius")?.ok_or_else(|| missing("radius", "r or radius"))?;
    let col_rho = find(&["rho", "density"], "density")?
        .ok_or_else(|| missing("density", "rho or density"))?;
    let col_p = find(&["p", "pressure"], "pressure")?;
    let col_u = find(&["u", "internal_energy"], "internal energy")?;
    let col_m = find(&["m", "mass"], "mass")?;
    if col_p.is_none() && col_u.is_none() {
        return Err(missing(
            "pressure or internal energy",
            "P, pressure, u or internal_energy",
        ));
    }
    if rows.is_empty() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "no data rows after the header".into(),
        });
    }
    let lines: Vec<usize> = rows.iter().map(|(l, _)| *l).collect();
    let column = |k: usize| -> Vec<f64> { rows.iter().map(|(_, v)| v[k]).collect() };
    let r = column(col_r);
    let rho = column(col_rho);
    let p = match (col_p, col_u) {
        (Some(k), _) => column(k),
        (None, Some(k)) => {
            if !(gamma.is_finite() && gamma > 1.0) {
                return Err(Error::InvalidParameter {
                    name: "gamma".into(),
                    message: format!("γ = {}: converting u to P needs γ > 1", shown(gamma)),
                });
            }
            let u = column(k);
            if let Some(i) = u.iter().position(|&x| x < 0.0) {
                return Err(parse_err(
                    lines[i],
                    format!("column {}: {} is negative", shorten(&names[k]), u[i]),
                ));
            }
            u.iter()
                .zip(&rho)
                .map(|(&u, &d)| (gamma - 1.0) * d * u)
                .collect()
        }
        (None, None) => return Err(missing("pressure or internal energy", "P or u")),
    };
    let m = col_m.map(column);
    build(path, &lines, r, rho, p, m)
}

/// Reads a MESA `profile*.data` file (see the module docs) into code units.
///
/// # Errors
/// [`Error::Io`] (cannot read), [`Error::File`] (empty, larger than 256 MiB, no data rows),
/// [`Error::Parse`] naming the line: a line longer than 1 MiB, a carriage return that does not end
/// a line, text that is not UTF-8, more than 4096 header or column names, header names and values
/// that do not pair up, a file that ends before the column names (cut
/// short), no radius, density or pressure column, a row with the wrong number of fields (cut short),
/// a field that is not a number, NaN or ±∞, a negative density or pressure, radii not monotonic, a
/// mass that does not follow the radius.
pub fn read_mesa(path: &Path) -> Result<StellarProfile> {
    let parse_err = |line: usize, message: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };
    let lines = read_lines(path)?;
    let last_line = lines.last().map_or(0, |l| l.0);
    let mut it = lines.iter().filter(|(_, t)| !t.trim().is_empty());
    let cut_short =
        |what: &str| parse_err(last_line, format!("file ends before {what} (cut short?)"));
    // Header: numbers, names, values; the column block: numbers, names.
    let (_, _header_numbers) = it
        .next()
        .ok_or_else(|| cut_short("the header column numbers"))?;
    let (header_names_line, header_names) =
        it.next().ok_or_else(|| cut_short("the header names"))?;
    let (values_line, header_values) = it.next().ok_or_else(|| cut_short("the header values"))?;
    let (names_line_no, values_line_no) = (*header_names_line, *values_line);
    let (nh, nv) = (
        count_at_most(header_names, MAX_COLUMNS)
            .ok_or_else(|| too_many_columns(path, names_line_no))?,
        count_at_most(header_values, MAX_COLUMNS)
            .ok_or_else(|| too_many_columns(path, values_line_no))?,
    );
    if nh != nv {
        return Err(parse_err(
            *values_line,
            format!("{nh} header names on the line above but {nv} header values"),
        ));
    }
    let (_, _column_numbers) = it
        .next()
        .ok_or_else(|| cut_short("the data column numbers"))?;
    let (names_line, names) = it
        .next()
        .ok_or_else(|| cut_short("the data column names"))?;
    let names: Vec<&str> = names.split_whitespace().take(MAX_COLUMNS + 1).collect();
    if names.len() > MAX_COLUMNS {
        return Err(too_many_columns(path, *names_line));
    }
    let find = |aliases: &[&str]| -> Option<(usize, &'static str)> {
        aliases
            .iter()
            .find_map(|a| names.iter().position(|n| n == a).map(|k| (k, *a)))
            .map(|(k, a)| (k, static_name(a)))
    };
    let missing = |what: &str, aliases: &str| {
        parse_err(
            *names_line,
            format!("no {what} column: need one of {aliases}"),
        )
    };
    let radius_col = find(&["radius", "logR", "radius_cm"])
        .ok_or_else(|| missing("radius", "radius, logR, radius_cm"))?;
    let rho_col = find(&["rho", "logRho"]).ok_or_else(|| missing("density", "rho, logRho"))?;
    let p_col = find(&["pressure", "logP"]).ok_or_else(|| missing("pressure", "pressure, logP"))?;
    let m_col = find(&["mass"]);

    let mut rows: Vec<usize> = Vec::new();
    let (mut r, mut rho, mut p, mut m) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for (line_no, text) in it {
        let fields: Vec<&str> = text.split_whitespace().collect();
        if fields.len() != names.len() {
            return Err(parse_err(
                *line_no,
                format!(
                    "expected {} fields, found {} (file cut short?)",
                    names.len(),
                    fields.len()
                ),
            ));
        }
        let get = |(k, name): (usize, &str)| number(path, *line_no, name, fields[k]);
        let radius = match radius_col.1 {
            "logR" => 10f64.powf(get(radius_col)?),
            "radius_cm" => get(radius_col)? / SOLAR_RADIUS_CM,
            _ => get(radius_col)?,
        };
        let density = match rho_col.1 {
            "logRho" => 10f64.powf(get(rho_col)?),
            _ => get(rho_col)?,
        } / DENSITY_CGS;
        let pressure = match p_col.1 {
            "logP" => 10f64.powf(get(p_col)?),
            _ => get(p_col)?,
        } / PRESSURE_CGS;
        for (value, (_, name)) in [(radius, radius_col), (density, rho_col), (pressure, p_col)] {
            if !value.is_finite() {
                return Err(parse_err(
                    *line_no,
                    format!("column {name}: the value overflows"),
                ));
            }
        }
        if let Some(mc) = m_col {
            m.push(get(mc)?);
        }
        rows.push(*line_no);
        r.push(radius);
        rho.push(density);
        p.push(pressure);
    }
    if rows.is_empty() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "no data rows after the column names".into(),
        });
    }
    // MESA lists zones from the surface inwards.
    if r.len() >= 2 && r[0] > r[r.len() - 1] {
        rows.reverse();
        r.reverse();
        rho.reverse();
        p.reverse();
        m.reverse();
    }
    let name_of = |message: String| {
        message
            .replace("column r:", &format!("column {}:", radius_col.1))
            .replace("column rho:", &format!("column {}:", rho_col.1))
            .replace("column P:", &format!("column {}:", p_col.1))
            .replace("column m:", "column mass:")
    };
    let mass = if m_col.is_some() { Some(m) } else { None };
    if let Err((row, message)) = check_columns(&r, &rho, &p, mass.as_deref()) {
        let line = rows.get(row).copied().unwrap_or(0);
        return Err(parse_err(line, name_of(message)));
    }
    build(path, &rows, r, rho, p, mass)
}

/// The number of whitespace-separated fields of `line`, `None` when there are more than `max`.
fn count_at_most(line: &str, max: usize) -> Option<usize> {
    let count = line.split_whitespace().take(max + 1).count();
    (count <= max).then_some(count)
}

/// The `'static` spelling of a MESA column name that [`read_mesa`] looks for.
fn static_name(name: &str) -> &'static str {
    const NAMES: [&str; 8] = [
        "radius",
        "logR",
        "radius_cm",
        "rho",
        "logRho",
        "pressure",
        "logP",
        "mass",
    ];
    NAMES.into_iter().find(|n| *n == name).unwrap_or("?")
}
