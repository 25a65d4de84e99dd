//! Plain text particle tables (`docs/FORMATS.md` §3): one particle per line, fields separated by
//! whitespace or commas, `#` starts a comment, and the *first* comment line names the columns
//! (`# x y z m h rho`). This is what SPLASH's ascii reader and numpy's `loadtxt` understand.
//!
//! [`read`] needs the columns `x y z m` in any order; `h`, `rho`, `vx vy vz` and `u` are read when
//! present, every other column is ignored. [`write_density_table`] writes
//! `# x y z m h rho nn` with every real formatted like C's `printf("%.17g")` ([`format_g17`]), so
//! that the values read back bit for bit.

use std::fmt::Write as _;
use std::io::Write;
use std::path::Path;

use super::atomic_write;
use super::limits::{name_list, shorten, too_many_columns, Limits, LineReader, MAX_COLUMNS};
use crate::error::{Error, Result};
use crate::particles::Particles;

/// A table read by [`read`].
#[derive(Clone, Debug, PartialEq)]
pub struct TextTable {
    /// The particles: positions and masses always, the optional columns where present, every other
    /// field zeroed.
    pub particles: Particles,
    /// True when the table has an `h` column.
    pub has_h: bool,
    /// Column names as the header comment line gives them.
    pub columns: Vec<String>,
    /// The 1-based line number of each particle, so that an error found later about particle i
    /// can name its line.
    pub lines: Vec<usize>,
}

/// The columns [`read`] stores, and where.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Target {
    Position(usize),
    Mass,
    SmoothingLength,
    Density,
    Velocity(usize),
    InternalEnergy,
}

impl Target {
    fn from_name(name: &str) -> Option<Target> {
        Some(match name {
            "x" => Target::Position(0),
            "y" => Target::Position(1),
            "z" => Target::Position(2),
            "m" => Target::Mass,
            "h" => Target::SmoothingLength,
            "rho" => Target::Density,
            "vx" => Target::Velocity(0),
            "vy" => Target::Velocity(1),
            "vz" => Target::Velocity(2),
            "u" => Target::InternalEnergy,
            _ => return None,
        })
    }
}

/// Splits a header or data line into fields: on commas when the line has any (each field trimmed,
/// so `1, 2,3` works and an empty field stays visible as `""`), otherwise on whitespace. Shared by
/// the particle tables here and the stellar profiles of [`crate::setup::star`].
pub(crate) fn split_fields(line: &str) -> Vec<&str> {
    if line.contains(',') {
        line.split(',').map(str::trim).collect()
    } else {
        line.split_whitespace().collect()
    }
}

/// [`split_fields`] of a header line, `None` when it has more than `max` fields (found without
/// splitting the rest of the line).
pub(crate) fn split_fields_at_most(line: &str, max: usize) -> Option<Vec<&str>> {
    let fields: Vec<&str> = if line.contains(',') {
        line.split(',').map(str::trim).take(max + 1).collect()
    } else {
        line.split_whitespace().take(max + 1).collect()
    };
    (fields.len() <= max).then_some(fields)
}

/// Parses `field` of column `column` as a finite number (Fortran's `D` exponent accepted): the one
/// number parser of the particle tables and the stellar profiles. The error is the message of an
/// [`Error::Parse`], naming the column: ``column m: `abc` is not a number`` or
/// `column m: value NaN is not finite`; a long field or column name is quoted
/// [`shorten`]ed.
pub(crate) fn parse_field(field: &str, column: &str) -> std::result::Result<f64, String> {
    let column = shorten(column);
    let x = parse_number(field)
        .ok_or_else(|| format!("column {column}: `{}` is not a number", shorten(field)))?;
    if x.is_finite() {
        Ok(x)
    } else {
        Err(format!(
            "column {column}: value {} is not finite",
            shorten(field)
        ))
    }
}

/// Parses one number; accepts Fortran's `D` exponent (`1.0D+00`) as well as `e`.
fn parse_number(field: &str) -> Option<f64> {
    if let Ok(x) = field.parse::<f64>() {
        return Some(x);
    }
    if field.contains(['d', 'D']) {
        let fixed: String = field
            .chars()
            .map(|c| if c == 'd' || c == 'D' { 'e' } else { c })
            .collect();
        return fixed.parse::<f64>().ok();
    }
    None
}

/// Reads a text table.
///
/// The file is read line by line within [`Limits::TABLE`](super::limits::Limits::TABLE): a UTF-8
/// byte-order mark at its start is skipped, lines end in LF or CRLF, and a device or pipe is read
/// with the same limits as a file.
///
/// Errors: [`Error::Io`] when the file cannot be read; [`Error::File`] when it is empty or has no
/// data lines; [`Error::Parse`] (1-based line) for a line longer than
/// [`MAX_LINE_BYTES`](super::limits::MAX_LINE_BYTES), a carriage return that does not end a line
/// (CR-only line endings), text that is not UTF-8, a data line before the header comment, a header
/// that names more than [`MAX_COLUMNS`] columns, lacks `x`, `y`, `z` or
/// `m` or repeats a column name, a data line with the wrong number of fields, a field that is not a
/// number, or a NaN or infinite value. Masses ≤ 0 are left to [`Particles::validate`].
pub fn read(path: &Path) -> Result<TextTable> {
    let mut reader = LineReader::open(path, Limits::TABLE)?;
    let parse_err = |line: usize, message: String| Error::Parse {
        path: path.to_path_buf(),
        line,
        message,
    };

    let mut columns: Option<Vec<String>> = None;
    let mut targets: Vec<Option<Target>> = Vec::new();
    let mut has = [false; 10];
    let mut p = Particles::new();
    let mut values: Vec<f64> = Vec::new();
    let mut lines: Vec<usize> = Vec::new();
    let mut empty = true;

    while let Some((line_no, line)) = reader.next_line()? {
        empty = false;
        let (data, comment) = match line.find('#') {
            Some(at) => (&line[..at], Some(&line[at + 1..])),
            None => (line, None),
        };
        let data = data.trim();

        if columns.is_none() {
            if !data.is_empty() {
                return Err(parse_err(
                    line_no,
                    "data line before the header comment line that names the columns (e.g. `# x y z m h rho`)"
                        .to_string(),
                ));
            }
            if let Some(comment) = comment {
                let names: Vec<String> = split_fields_at_most(comment.trim(), MAX_COLUMNS)
                    .ok_or_else(|| too_many_columns(path, line_no))?
                    .into_iter()
                    .map(str::to_string)
                    .collect();
                targets = check_header(&names).map_err(|m| parse_err(line_no, m))?;
                for t in targets.iter().flatten() {
                    has[slot(*t)] = true;
                }
                columns = Some(names);
            }
            continue;
        }
        if data.is_empty() {
            continue;
        }

        let fields = split_fields(data);
        let expected = targets.len();
        if fields.len() != expected {
            return Err(parse_err(
                line_no,
                format!("expected {expected} fields, found {}", fields.len()),
            ));
        }
        values.clear();
        for (k, field) in fields.iter().enumerate() {
            if targets[k].is_none() {
                values.push(0.0);
                continue;
            }
            let column = columns.as_ref().map_or("", |c| c[k].as_str());
            let x = parse_field(field, column).map_err(|m| parse_err(line_no, m))?;
            values.push(x);
        }
        push_particle(&mut p, &targets, &values);
        lines.push(line_no);
    }

    if empty {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "empty file".to_string(),
        });
    }
    let Some(columns) = columns else {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "no header comment line naming the columns (e.g. `# x y z m h rho`)"
                .to_string(),
        });
    };
    if p.is_empty() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "no data lines".to_string(),
        });
    }
    Ok(TextTable {
        particles: p,
        has_h: has[slot(Target::SmoothingLength)],
        columns,
        lines,
    })
}

/// Index of a target in the `has` array.
fn slot(t: Target) -> usize {
    match t {
        Target::Position(k) => k,
        Target::Mass => 3,
        Target::SmoothingLength => 4,
        Target::Density => 5,
        Target::Velocity(k) => 6 + k,
        Target::InternalEnergy => 9,
    }
}

/// Checks the column names and maps each to what it fills.
fn check_header(names: &[String]) -> std::result::Result<Vec<Option<Target>>, String> {
    if names.iter().all(|n| n.is_empty()) {
        return Err(
            "the header comment line names no columns (expected e.g. `# x y z m h rho`)"
                .to_string(),
        );
    }
    if let Some(k) = names.iter().position(String::is_empty) {
        return Err(format!("header column {} has an empty name", k + 1));
    }
    let mut seen = std::collections::HashSet::with_capacity(names.len());
    if let Some(name) = names.iter().find(|n| !seen.insert(n.as_str())) {
        return Err(format!(
            "duplicate column name `{}` in the header",
            shorten(name)
        ));
    }
    let missing: Vec<&str> = ["x", "y", "z", "m"]
        .into_iter()
        .filter(|c| !names.iter().any(|n| n == c))
        .collect();
    if !missing.is_empty() {
        return Err(format!(
            "header lacks column{} {} (found: {})",
            if missing.len() > 1 { "s" } else { "" },
            missing.join(" "),
            name_list(names)
        ));
    }
    Ok(names.iter().map(|n| Target::from_name(n)).collect())
}

/// Appends one particle; fields without a column are zero.
fn push_particle(p: &mut Particles, targets: &[Option<Target>], values: &[f64]) {
    let mut position = [0.0; 3];
    let mut velocity = [0.0; 3];
    let (mut mass, mut h, mut rho, mut u) = (0.0, 0.0, 0.0, 0.0);
    for (t, &x) in targets.iter().zip(values) {
        match t {
            Some(Target::Position(k)) => position[*k] = x,
            Some(Target::Mass) => mass = x,
            Some(Target::SmoothingLength) => h = x,
            Some(Target::Density) => rho = x,
            Some(Target::Velocity(k)) => velocity[*k] = x,
            Some(Target::InternalEnergy) => u = x,
            None => {}
        }
    }
    p.position.push(position);
    p.velocity.push(velocity);
    p.acceleration.push([0.0; 3]);
    p.mass.push(mass);
    p.smoothing_length.push(h);
    p.density.push(rho);
    p.internal_energy.push(u);
    p.internal_energy_rate.push(0.0);
    p.potential.push(0.0);
    p.mean_molecular_weight.push(0.0);
    p.star.push(0);
    p.velocity_divergence.push(0.0);
    p.neighbour_count.push(0);
}

/// Formats `x` exactly as C's `printf("%.17g", x)`: 17 significant digits, exponent form
/// `d.ddde±XX` (at least two exponent digits) when the decimal exponent is < −4 or ≥ 17, fixed
/// notation otherwise, trailing zeros and a trailing `.` removed. 17 digits identify every `f64`,
/// so the text reads back to the same bits.
pub fn format_g17(x: f64) -> String {
    let mut out = String::with_capacity(24);
    let mut scratch = String::with_capacity(32);
    push_g17(&mut out, &mut scratch, x);
    out
}

/// Appends `%.17g` of `x` to `out`, using `scratch` as working space (no allocation once both
/// have grown).
fn push_g17(out: &mut String, scratch: &mut String, x: f64) {
    const P: i32 = 17;
    if !x.is_finite() {
        out.push_str(if x.is_nan() {
            if x.is_sign_negative() {
                "-nan"
            } else {
                "nan"
            }
        } else if x > 0.0 {
            "inf"
        } else {
            "-inf"
        });
        return;
    }
    scratch.clear();
    // Rust's `{:.16e}` rounds exactly (ties to even), as glibc's printf does in the default rounding
    // mode; its exponent is the X of the C standard's %g rule.
    let _ = write!(scratch, "{:.*e}", (P - 1) as usize, x);
    let Some(e_at) = scratch.find('e') else {
        out.push_str(scratch);
        return;
    };
    let exponent: i32 = scratch[e_at + 1..].parse().unwrap_or(0);
    let (sign, mantissa) = match scratch[..e_at].strip_prefix('-') {
        Some(m) => ("-", m),
        None => ("", &scratch[..e_at]),
    };
    if (-4..P).contains(&exponent) {
        // Fixed notation with P − 1 − X decimals has the same P rounded digits as the exponent
        // form, so they are laid out again instead of formatting a second time.
        let (lead, rest) = mantissa.split_once('.').unwrap_or((mantissa, ""));
        out.push_str(sign);
        if exponent >= 0 {
            let split = (exponent as usize).min(rest.len());
            out.push_str(lead);
            out.push_str(&rest[..split]);
            let fraction = rest[split..].trim_end_matches('0');
            if !fraction.is_empty() {
                out.push('.');
                out.push_str(fraction);
            }
        } else {
            out.push_str("0.");
            for _ in 0..(-exponent - 1) {
                out.push('0');
            }
            out.push_str(lead);
            out.push_str(rest.trim_end_matches('0'));
        }
    } else {
        let mantissa = strip_fraction_zeros(mantissa);
        let _ = write!(
            out,
            "{sign}{mantissa}e{}{:02}",
            if exponent < 0 { '-' } else { '+' },
            exponent.unsigned_abs()
        );
    }
}

/// Removes trailing zeros of a fraction, then a trailing `.`.
fn strip_fraction_zeros(s: &str) -> &str {
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.')
    } else {
        s
    }
}

/// A column that the text writers can emit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Column {
    /// Position x.
    X,
    /// Position y.
    Y,
    /// Position z.
    Z,
    /// Mass.
    M,
    /// Smoothing length.
    H,
    /// Density.
    Rho,
    /// Gather neighbour count (an integer).
    Nn,
    /// Specific internal energy.
    U,
    /// Velocity x.
    Vx,
    /// Velocity y.
    Vy,
    /// Velocity z.
    Vz,
}

impl Column {
    /// The name written in the header line.
    pub const fn name(self) -> &'static str {
        match self {
            Column::X => "x",
            Column::Y => "y",
            Column::Z => "z",
            Column::M => "m",
            Column::H => "h",
            Column::Rho => "rho",
            Column::Nn => "nn",
            Column::U => "u",
            Column::Vx => "vx",
            Column::Vy => "vy",
            Column::Vz => "vz",
        }
    }
}

/// The columns of [`write_density_table`]: `x y z m h rho nn`.
pub const DENSITY_COLUMNS: [Column; 7] = [
    Column::X,
    Column::Y,
    Column::Z,
    Column::M,
    Column::H,
    Column::Rho,
    Column::Nn,
];

/// The header line of [`write_density_table`].
pub const DENSITY_TABLE_HEADER: &str = "# x y z m h rho nn";

/// Writes `# x y z m h rho nn` and one line per particle to `path`, atomically (see
/// [`atomic_write`]); reals as `%.17g`, `nn` the integer neighbour count.
///
/// Errors: [`Error::LengthMismatch`] when a field has the wrong length, [`Error::Io`] when writing
/// fails.
pub fn write_density_table(path: &Path, p: &Particles) -> Result<()> {
    write_columns(path, p, &DENSITY_COLUMNS)
}

/// Writes the given columns (header `# name name …`, then one line per particle) to `path`,
/// atomically; reals as `%.17g`.
pub fn write_columns(path: &Path, p: &Particles, columns: &[Column]) -> Result<()> {
    p.check_lengths()?;
    atomic_write(path, |w| write_columns_to(w, p, columns))
}

/// [`write_density_table`] into any writer (buffered internally). The caller must make sure the
/// field lengths agree (e.g. with [`Particles::check_lengths`]).
pub fn write_density_table_to<W: Write>(w: W, p: &Particles) -> Result<(), std::io::Error> {
    write_columns_to(w, p, &DENSITY_COLUMNS)
}

/// [`write_columns`] into any writer (buffered internally). The caller must make sure the field
/// lengths agree (e.g. with [`Particles::check_lengths`]).
pub fn write_columns_to<W: Write>(
    w: W,
    p: &Particles,
    columns: &[Column],
) -> Result<(), std::io::Error> {
    let mut w = std::io::BufWriter::with_capacity(1 << 16, w);
    let names: Vec<&str> = columns.iter().map(|c| c.name()).collect();
    writeln!(w, "# {}", names.join(" "))?;
    let mut line = String::with_capacity(160);
    let mut scratch = String::with_capacity(32);
    for i in 0..p.len() {
        line.clear();
        for (k, c) in columns.iter().enumerate() {
            if k > 0 {
                line.push(' ');
            }
            let x = match c {
                Column::X => p.position[i][0],
                Column::Y => p.position[i][1],
                Column::Z => p.position[i][2],
                Column::M => p.mass[i],
                Column::H => p.smoothing_length[i],
                Column::Rho => p.density[i],
                Column::U => p.internal_energy[i],
                Column::Vx => p.velocity[i][0],
                Column::Vy => p.velocity[i][1],
                Column::Vz => p.velocity[i][2],
                Column::Nn => {
                    let _ = write!(line, "{}", p.neighbour_count[i]);
                    continue;
                }
            };
            push_g17(&mut line, &mut scratch, x);
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Expected strings from `python3 -c 'print("%.17g" % x)'` (glibc printf).
    #[test]
    fn g17_matches_printf() {
        let cases: [(f64, &str); 22] = [
            (0.1, "0.10000000000000001"),
            (1.0, "1"),
            (1e-5, "1.0000000000000001e-05"),
            (123456.0, "123456"),
            (1e20, "1e+20"),
            (-2.5, "-2.5"),
            (0.0, "0"),
            (-0.0, "-0"),
            (1e-4, "0.0001"),
            (0.00012345, "0.00012344999999999999"),
            (1e16, "10000000000000000"),
            (1e17, "1e+17"),
            (99999999999999999.0, "1e+17"),
            (12345678901234567.0, "12345678901234568"),
            (1.0 / 3.0, "0.33333333333333331"),
            (2.0 / 3.0, "0.66666666666666663"),
            (1e300, "1.0000000000000001e+300"),
            (5e-324, "4.9406564584124654e-324"),
            (f64::MAX, "1.7976931348623157e+308"),
            (f64::MIN_POSITIVE, "2.2250738585072014e-308"),
            (std::f64::consts::PI, "3.1415926535897931"),
            (-1.5e-7, "-1.4999999999999999e-07"),
        ];
        for (x, want) in cases {
            assert_eq!(format_g17(x), want, "x = {x:e}");
        }
        assert_eq!(format_g17(f64::INFINITY), "inf");
        assert_eq!(format_g17(f64::NEG_INFINITY), "-inf");
        assert_eq!(format_g17(f64::NAN), "nan");
    }

    #[test]
    fn g17_reads_back_exactly() {
        let mut x = 1.234_567_890_123e-12_f64;
        for _ in 0..400 {
            let s = format_g17(x);
            assert_eq!(s.parse::<f64>().unwrap().to_bits(), x.to_bits(), "{s}");
            x *= -1.318_234_719_2;
        }
    }

    #[test]
    fn header_checks() {
        let names = |s: &str| {
            split_fields(s)
                .into_iter()
                .map(str::to_string)
                .collect::<Vec<_>>()
        };
        assert!(check_header(&names("x y z m")).is_ok());
        assert!(check_header(&names("m,z,y,x,h,foo")).is_ok());
        let e = check_header(&names("x y m")).unwrap_err();
        assert!(e.contains("lacks column z"), "{e}");
        let e = check_header(&names("x x y z m")).unwrap_err();
        assert!(e.contains("duplicate column name `x`"), "{e}");
        assert!(check_header(&names("")).is_err());
    }

    #[test]
    fn fortran_exponent_accepted() {
        assert_eq!(parse_number("1.5D+02"), Some(150.0));
        assert_eq!(parse_number("abc"), None);
    }

    #[test]
    fn parse_field_names_the_column_and_rejects_non_finite_values() {
        assert_eq!(parse_field("-2.5d-1", "m"), Ok(-0.25));
        assert_eq!(
            parse_field("abc", "z"),
            Err("column z: `abc` is not a number".to_string())
        );
        for bad in ["NaN", "inf", "-1e400"] {
            assert_eq!(
                parse_field(bad, "rho"),
                Err(format!("column rho: value {bad} is not finite"))
            );
        }
    }
}
