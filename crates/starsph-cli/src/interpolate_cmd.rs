//! `starsph interpolate`: the density, and the SPH interpolant of other columns, of a snapshot at
//! the points of a file or of a grid ([`starsph::interpolate`]).

use super::{check_destination, parse_kernel, read_particles, thread_pool, Reporter};
use anyhow::{bail, Context, Result};
use clap::Args;
use starsph::interpolate::{grid_points, parse_column, read_points, Interpolator};
use starsph::io::{self, text::format_g17, text::Column};
use starsph::kernel::{Kernel, KernelChoice, Tabulated, WendlandC4, M4};
use starsph::math::{Aabb, Vec3};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `starsph interpolate`.
#[derive(Args)]
pub(crate) struct InterpolateArgs {
    /// The snapshot (`.sph`, `.hdf5`/`.h5` with the feature `hdf5`, or a text table with x y z m
    /// h, and rho for columns other than rho).
    snapshot: PathBuf,
    /// A text table of points, one `x y z` per line (`#` starts a comment).
    #[arg(
        long,
        value_name = "FILE",
        required_unless_present = "grid",
        conflicts_with = "grid"
    )]
    points: Option<PathBuf>,
    /// The points of a grid: the centres of NX × NY × NZ cells dividing --box, x varying fastest,
    /// then y, then z.
    #[arg(long, value_name = "NX,NY,NZ", value_parser = parse_grid, requires = "bounds")]
    grid: Option<[usize; 3]>,
    /// The grid's box.
    #[arg(
        long = "box",
        id = "bounds",
        value_name = "XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX",
        value_parser = parse_grid_box,
        allow_hyphen_values = true,
        requires = "grid"
    )]
    bounds: Option<Aabb>,
    /// Columns to compute, comma-separated: rho (the density sum), or any of m h u vx vy vz nn
    /// (their SPH interpolants, which need the snapshot's densities).
    #[arg(long, value_delimiter = ',', default_value = "rho", value_parser = parse_column_arg)]
    columns: Vec<Column>,
    /// Smoothing kernel (that of the run that made the snapshot).
    #[arg(long, default_value = "m4", value_parser = parse_kernel)]
    kernel: KernelChoice,
    /// Output table `# x y z <columns>` (standard output when absent).
    #[arg(short, long)]
    output: Option<PathBuf>,
    /// Worker threads (default: all cores). Results do not depend on it.
    #[arg(short = 't', long)]
    threads: Option<usize>,
}

fn parse_column_arg(s: &str) -> Result<Column, String> {
    parse_column(s.trim()).map_err(|e| match e {
        starsph::Error::InvalidParameter { message, .. } => message,
        e => e.to_string(),
    })
}

/// `NX,NY,NZ`: three counts of at least 1.
fn parse_grid(s: &str) -> Result<[usize; 3], String> {
    let v: Vec<usize> = s
        .split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<usize>()
                .map_err(|_| format!("'{t}' is not a count (a whole number ≥ 1)"))
        })
        .collect::<Result<_, _>>()?;
    let [nx, ny, nz] = v[..] else {
        return Err(format!("give three counts NX,NY,NZ, got {}", v.len()));
    };
    if v.contains(&0) {
        return Err("every count must be at least 1".into());
    }
    Ok([nx, ny, nz])
}

/// `XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX`: finite bounds, each upper one above its lower one.
fn parse_grid_box(s: &str) -> Result<Aabb, String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|t| {
            let t = t.trim();
            t.parse::<f64>()
                .map_err(|_| format!("'{t}' is not a number"))
        })
        .collect::<Result<_, _>>()?;
    let [x0, x1, y0, y1, z0, z1] = v[..] else {
        return Err(format!(
            "give six bounds XMIN,XMAX,YMIN,YMAX,ZMIN,ZMAX, got {}",
            v.len()
        ));
    };
    let b = Aabb {
        lo: [x0, y0, z0],
        hi: [x1, y1, z1],
    };
    for (k, axis) in ["x", "y", "z"].into_iter().enumerate() {
        if !(b.lo[k].is_finite() && b.hi[k].is_finite()) {
            return Err(format!("the {axis} bounds must be finite numbers"));
        }
        if !(b.hi[k] > b.lo[k]) {
            return Err(format!(
                "{axis}max must be above {axis}min (got {axis}min = {}, {axis}max = {})",
                b.lo[k], b.hi[k]
            ));
        }
    }
    Ok(b)
}

/// Runs `starsph interpolate`.
pub(crate) fn run(a: InterpolateArgs, rep: &Reporter) -> Result<()> {
    let mut inputs: Vec<&Path> = vec![&a.snapshot];
    if let Some(p) = &a.points {
        inputs.push(p);
    }
    check_destination(a.output.as_deref(), &inputs)?;
    for (k, c) in a.columns.iter().enumerate() {
        if a.columns[..k].contains(c) {
            bail!("--columns: column {} is given twice", c.name());
        }
    }
    let pool = thread_pool(a.threads)?;
    let t0 = Instant::now();
    let points = match (&a.points, a.grid, a.bounds) {
        (Some(file), _, _) => read_points(file)?,
        (None, Some(counts), Some(bounds)) => grid_points(counts, bounds)?,
        _ => bail!("give --points FILE or --grid NX,NY,NZ with --box"),
    };
    let input = read_particles(&a.snapshot, false)?;
    if !input.has_h {
        bail!(
            "{}: the table has no 'h' column; the sums need smoothing lengths (compute them with \
             `starsph density`)",
            a.snapshot.display()
        );
    }
    let t_read = t0.elapsed().as_secs_f64();
    let mut t_tree = 0.0;
    let values = pool
        .install(|| match a.kernel {
            KernelChoice::M4 => evaluate(&M4, &input.particles, &a.columns, &points, &mut t_tree),
            KernelChoice::M4Table => evaluate(
                &Tabulated::default_for(M4),
                &input.particles,
                &a.columns,
                &points,
                &mut t_tree,
            ),
            KernelChoice::WendlandC4 => evaluate(
                &WendlandC4,
                &input.particles,
                &a.columns,
                &points,
                &mut t_tree,
            ),
        })
        .map_err(|e| match input.in_file(&a.snapshot, e) {
            e @ starsph::Error::InFile { .. } => anyhow::Error::new(e),
            e @ starsph::Error::InvalidParameter { .. } => anyhow::Error::new(e).context(format!(
                "{}: compute the densities first (`starsph density`)",
                a.snapshot.display()
            )),
            e => {
                anyhow::Error::new(e).context(format!("interpolation of {}", a.snapshot.display()))
            }
        })?;
    let t_sums = t0.elapsed().as_secs_f64() - t_read - t_tree;
    let write = |w: &mut dyn Write| write_table(w, &a.columns, &points, &values);
    match &a.output {
        Some(out) => io::atomic_write(out, |w| write(w))
            .with_context(|| format!("cannot write {}", out.display()))?,
        None => super::stdio::write_stdout(|w| write(w))?,
    }
    let wall = t0.elapsed().as_secs_f64();
    rep.info(format!(
        "{} points from {} particles in {wall:.3} s{}",
        points.len(),
        input.particles.len(),
        a.output
            .as_deref()
            .map(|o| format!(" → {}", o.display()))
            .unwrap_or_default()
    ));
    rep.detail(format!(
        "read {t_read:.3} s, tree {t_tree:.3} s, sums {t_sums:.3} s ({:.4e} points/s on {} threads), \
         write {:.3} s",
        points.len() as f64 / t_sums.max(1e-9),
        pool.current_num_threads(),
        wall - t_read - t_tree - t_sums
    ));
    Ok(())
}

fn evaluate<K: Kernel>(
    kernel: &K,
    p: &starsph::Particles,
    columns: &[Column],
    points: &[Vec3],
    t_tree: &mut f64,
) -> starsph::Result<Vec<f64>> {
    let t = Instant::now();
    let interpolator = Interpolator::new(p, kernel, columns)?;
    *t_tree = t.elapsed().as_secs_f64();
    interpolator.evaluate(points)
}

/// The table `# x y z <columns>`, one line per point, every real as `%.17g`.
fn write_table(
    w: &mut dyn Write,
    columns: &[Column],
    points: &[Vec3],
    values: &[f64],
) -> std::io::Result<()> {
    let mut w = std::io::BufWriter::with_capacity(1 << 16, w);
    let names: Vec<&str> = columns.iter().map(|c| c.name()).collect();
    writeln!(w, "# x y z {}", names.join(" "))?;
    let n = columns.len();
    let mut line = String::with_capacity(24 * (3 + n));
    for (i, q) in points.iter().enumerate() {
        line.clear();
        for (k, x) in q.iter().chain(&values[i * n..(i + 1) * n]).enumerate() {
            if k > 0 {
                line.push(' ');
            }
            line.push_str(&format_g17(*x));
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_and_box_specs() {
        assert_eq!(parse_grid("2,3,4"), Ok([2, 3, 4]));
        assert!(parse_grid("2,0,4").unwrap_err().contains("at least 1"));
        assert!(parse_grid("2,x,4").unwrap_err().contains("'x'"));
        assert!(parse_grid("2,3").unwrap_err().contains("three counts"));
        let b = parse_grid_box("0,1,-1,1,2,3").unwrap();
        assert_eq!(b.lo, [0.0, -1.0, 2.0]);
        assert_eq!(b.hi, [1.0, 1.0, 3.0]);
        assert!(parse_grid_box("1,1,0,1,0,1").unwrap_err().contains("xmax"));
        assert!(parse_grid_box("0,1,0,nan,0,1")
            .unwrap_err()
            .contains("finite"));
        assert!(parse_grid_box("0,1,0,1,0,a").unwrap_err().contains("'a'"));
    }
}
