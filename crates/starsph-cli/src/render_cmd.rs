//! `starsph render`: images of snapshots — column density, slices and density-weighted
//! projections ([`starsph::render`]) — as PNG pictures, or their pixel values as text or NumPy
//! `.npy` files, one per snapshot, or a movie through `ffmpeg`.
//!
//! # The picture
//!
//! A PNG holds the map itself, exactly `nx × ny` pixels (one per image pixel, row `ny − 1` at the
//! top) at offset ([`LEFT`], [`TOP`]) of a white canvas of `(nx + LEFT + RIGHT) × (ny + TOP +
//! BOTTOM)` pixels; around it: axis ticks and labels, a colour bar with its ticks and the label of
//! the quantity and its unit, and the snapshot's time in the top left corner. Text is drawn with
//! a built-in 5 × 7 bitmap font at twice its size (no system font is used).
//!
//! The colour map is this program's own: 256 colours whose CIELAB lightness L* rises linearly from
//! 10 (near black) to 95 (near white) while the hue turns from violet (h = 300°) through red and
//! orange to yellow (h = 95°, 455° − 360°), with a chroma of 60 sin(π t)^0.8 that is lowered,
//! where needed, until the colour is inside the sRGB gamut (by bisection, at the same L* and h).
//! Equal steps of the scale are equal steps of lightness, the main cue of perceived difference,
//! so no band of values looks like an edge; grey-scale print keeps the order. Conversion: CIELAB
//! (D65 white) → XYZ → linear sRGB → the sRGB transfer curve.
//!
//! # The pixel values
//!
//! `.txt`: comment lines `# key: value` (the window `xmin xmax ymin ymax`, `nx ny`, the quantity,
//! its unit, the view, the time), then `ny` lines of `nx` values (`%.17g`), from the bottom row
//! (y = ymin) up, each from x = xmin. `.npy`: NumPy format 1.0, little-endian float64, C order,
//! shape `(ny, nx)` with row 0 the bottom (y = ymin); the header dictionary holds only the three
//! keys NumPy requires, and the extent, sizes, quantity and time follow it on the same header line
//! as a Python comment (`# xmin=… xmax=… …`), which `numpy.load` ignores (the header is read with
//! `ast.literal_eval`) and a reader can parse from the first bytes.

use super::{thread_pool, Reporter};
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, ValueEnum};
use rayon::prelude::*;
use starsph::io;
use starsph::render::{
    densest_particle, fit_window, render, value_range, Axis, Grid, Image, Mode, Quantity, View,
};
use starsph::Particles;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// Canvas margin left of the map (y ticks and label).
pub(crate) const LEFT: usize = 110;
/// Canvas margin right of the map (colour bar, its ticks and label).
pub(crate) const RIGHT: usize = 180;
/// Canvas margin above the map (the time).
pub(crate) const TOP: usize = 40;
/// Canvas margin below the map (x ticks and label).
pub(crate) const BOTTOM: usize = 60;

/// Pixel values kept in memory between rendering all frames (for their common scale) and writing
/// them: 2²⁸ values (2 GiB). Beyond, each frame is rendered again when it is written.
const KEEP_VALUES: usize = 1 << 28;

/// Lowest value of a default logarithmic scale, relative to the highest.
const LOG_DYNAMIC_RANGE: f64 = 1e-4;

/// Frames per second of a movie.
const MOVIE_FPS: u32 = 10;

/// Where to put the parallel of the image: `centre` names.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum Centre {
    /// The densest particle (largest rho; largest m/h³ when no particle has a density).
    Densest,
    /// The origin of the coordinates.
    Origin,
}

/// The units of the labels.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub(crate) enum Units {
    /// Code units, labelled as such.
    Code,
    /// The stellar code units G = 1, M☉, R☉ (the same numbers), labelled with them.
    Rsun,
}

/// `--pixels NX[,NY]`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pixels(usize, Option<usize>);

fn parse_pixels(s: &str) -> Result<Pixels, String> {
    let one = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| format!("`{t}` is not a whole number of pixels"))
    };
    match s.split_once(',') {
        Some((a, b)) => Ok(Pixels(one(a)?, Some(one(b)?))),
        None => Ok(Pixels(one(s)?, None)),
    }
}

/// `A,B` with A < B, both finite.
fn parse_limits(s: &str) -> Result<[f64; 2], String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}` is not two numbers A,B"))?;
    let num = |t: &str| {
        t.trim()
            .parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("`{t}` is not a finite number"))
    };
    let (a, b) = (num(a)?, num(b)?);
    if !(a < b) {
        return Err(format!(
            "{a},{b}: the first must be smaller than the second"
        ));
    }
    Ok([a, b])
}

fn parse_quantity(s: &str) -> Result<Quantity, String> {
    s.parse::<Quantity>().map_err(|e| e.to_string())
}

fn parse_axis(s: &str) -> Result<Axis, String> {
    s.parse::<Axis>().map_err(|e| e.to_string())
}

fn parse_finite(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .ok()
        .filter(|v| v.is_finite())
        .ok_or_else(|| format!("`{s}` is not a finite number"))
}

/// Arguments of `starsph render`.
#[derive(Args)]
pub(crate) struct RenderArgs {
    /// Snapshots (`.sph`, `.hdf5`/`.h5` with the feature `hdf5`, or text tables with x y z m h
    /// and the columns shown).
    #[arg(required = true, value_name = "SNAPSHOT")]
    snapshots: Vec<PathBuf>,
    /// Output: `.png` (a picture), `.txt` or `.npy` (the pixel values); for several snapshots a
    /// folder (`frames/`, one `<snapshot name>.png` each), a pattern (`frame%04d.png`, numbered
    /// from 0 in the order given) or a movie `.mp4` (needs `ffmpeg` on PATH).
    #[arg(short, long, value_name = "OUT")]
    output: PathBuf,
    /// What to show: column (column density, projections only), rho, u, vx, vy, vz, speed, h;
    /// in a projection every quantity but column is density-weighted.
    #[arg(long, default_value = "column", value_parser = parse_quantity)]
    quantity: Quantity,
    /// A slice through the plane at this depth (after the turn by --angle) instead of a
    /// projection.
    #[arg(long, value_name = "Z0", allow_hyphen_values = true, value_parser = parse_finite)]
    slice: Option<f64>,
    /// The axis to look along: the image shows (x, y) along z, (x, z) along y, (y, z) along x.
    #[arg(long, default_value = "z", value_parser = parse_axis)]
    axis: Axis,
    /// Turn the view by this angle (degrees) about the image's vertical axis, through the origin.
    #[arg(long, default_value_t = 0.0, value_name = "DEG", allow_hyphen_values = true, value_parser = parse_finite)]
    angle: f64,
    /// Horizontal limits of the window (image coordinates).
    #[arg(long, value_name = "A,B", allow_hyphen_values = true, value_parser = parse_limits)]
    xlim: Option<[f64; 2]>,
    /// Vertical limits of the window.
    #[arg(long, value_name = "A,B", allow_hyphen_values = true, value_parser = parse_limits)]
    ylim: Option<[f64; 2]>,
    /// Centre the window on the densest particle (the default with --width) or the origin.
    #[arg(long, value_enum)]
    centre: Option<Centre>,
    /// Width of a centred window (its height follows from the pixel counts).
    #[arg(long, value_name = "W", value_parser = parse_finite)]
    width: Option<f64>,
    /// Pixels across and up; NY follows from the window's shape when omitted.
    #[arg(long, default_value = "512", value_name = "NX[,NY]", value_parser = parse_pixels)]
    pixels: Pixels,
    /// A logarithmic colour scale (default for column, rho, u and h).
    #[arg(long, conflicts_with = "linear")]
    log: bool,
    /// A linear colour scale (default for the velocities).
    #[arg(long)]
    linear: bool,
    /// The values at the ends of the colour scale (default: the range of all frames; for a
    /// logarithmic scale the top decade's 10⁻⁴ of the maximum at the bottom).
    #[arg(long, value_name = "MIN,MAX", allow_hyphen_values = true, value_parser = parse_limits)]
    range: Option<[f64; 2]>,
    /// Units of the labels.
    #[arg(long, value_enum, default_value = "code")]
    units: Units,
    /// Worker threads (default: all cores). The images do not depend on it.
    #[arg(short = 't', long)]
    threads: Option<usize>,
}

/// What the output names.
#[derive(Debug)]
enum Target {
    /// One file of this kind.
    File(PathBuf, Kind),
    /// One `<snapshot name>.png` per snapshot in this folder.
    Folder(PathBuf),
    /// A `%d` pattern: the frames' names and their kind.
    Pattern(String, Kind),
    /// A movie through ffmpeg.
    Movie(PathBuf),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Png,
    Txt,
    Npy,
}

fn kind_of(path: &Path) -> Option<Kind> {
    let ext = path.extension()?.to_str()?.to_ascii_lowercase();
    match ext.as_str() {
        "png" => Some(Kind::Png),
        "txt" => Some(Kind::Txt),
        "npy" => Some(Kind::Npy),
        _ => None,
    }
}

/// `pattern` with its `%d` or `%0Nd` replaced by `k`; `None` when it has none.
fn expand(pattern: &str, k: usize) -> Option<String> {
    let start = pattern.find('%')?;
    let rest = &pattern[start + 1..];
    let digits: String = rest.chars().take_while(|c| c.is_ascii_digit()).collect();
    if !rest[digits.len()..].starts_with('d') {
        return None;
    }
    let width: usize = if digits.is_empty() {
        0
    } else {
        digits.parse().ok()?
    };
    let tail = &rest[digits.len() + 1..];
    Some(format!("{}{k:0width$}{tail}", &pattern[..start]))
}

const OUT_FORMS: &str = "a .png, .txt or .npy file, a folder (ending in /), a pattern such as frame%04d.png, or a .mp4 movie";

fn target(out: &Path, snapshots: usize) -> Result<Target> {
    let text = out.to_string_lossy();
    if text.ends_with('/') || out.is_dir() {
        return Ok(Target::Folder(out.to_path_buf()));
    }
    let is_mp4 = out
        .extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("mp4"));
    if is_mp4 {
        return Ok(Target::Movie(out.to_path_buf()));
    }
    let kind = kind_of(out)
        .ok_or_else(|| anyhow!("-o {}: the output must be {OUT_FORMS}", out.display()))?;
    if expand(&text, 0).is_some() {
        return Ok(Target::Pattern(text.into_owned(), kind));
    }
    if snapshots > 1 {
        bail!(
            "-o {}: {snapshots} snapshots need one output each: give a folder (ending in /), a pattern such as frame%04d.png, or a .mp4 movie",
            out.display()
        );
    }
    Ok(Target::File(out.to_path_buf(), kind))
}

/// The plan every frame shares: view, mode, quantity, window rule, pixels.
struct Plan<'a> {
    args: &'a RenderArgs,
    view: View,
    mode: Mode,
    /// A window fixed for every frame (given, or fitted to all of them), or `None` when each
    /// frame centres its own on its densest particle.
    fixed: Option<Grid>,
}

fn read(path: &Path) -> Result<(Particles, Option<f64>)> {
    let input = io::read_input(path)
        .with_context(|| format!("cannot read particles from {}", path.display()))?;
    if input.particles.is_empty() {
        bail!("{}: no particles", path.display());
    }
    if !input.has_h {
        bail!(
            "{}: the table has no 'h' column; images need smoothing lengths (run `starsph density` first)",
            path.display()
        );
    }
    let time = input.sph.as_ref().map(|(header, _)| header.t);
    Ok((input.particles, time))
}

impl Plan<'_> {
    /// The grid for particles `p`, whose fitted window is `fit` (when needed).
    fn grid(&self, p: &Particles, fit: Option<([f64; 2], [f64; 2])>) -> Result<Grid> {
        if let Some(g) = self.fixed {
            return Ok(g);
        }
        let a = self.args;
        let Pixels(nx, ny) = a.pixels;
        let fitted = match fit {
            Some(f) => f,
            None => fit_window(p, &self.view)?,
        };
        let centred = a.width.is_some() || a.centre.is_some();
        let (mut x, mut y) = if let (Some(x), Some(y)) = (a.xlim, a.ylim) {
            (x, y)
        } else if centred {
            let width = match a.width {
                Some(w) if w > 0.0 => w,
                Some(w) => bail!("--width {w}: the width must be positive"),
                None => (fitted.0[1] - fitted.0[0]).max(fitted.1[1] - fitted.1[0]),
            };
            let (cx, cy) = match a.centre.unwrap_or(Centre::Densest) {
                Centre::Origin => (0.0, 0.0),
                Centre::Densest => {
                    let [cx, cy, _] = self.view.project(&p.position[densest_particle(p)?]);
                    (cx, cy)
                }
            };
            let height = width * ny.map_or(1.0, |ny| ny as f64 / nx.max(1) as f64);
            (
                [cx - 0.5 * width, cx + 0.5 * width],
                [cy - 0.5 * height, cy + 0.5 * height],
            )
        } else {
            fitted
        };
        if let Some(l) = a.xlim {
            x = l;
        }
        if let Some(l) = a.ylim {
            y = l;
        }
        let ny = match ny {
            Some(ny) => ny,
            None if nx == 0 => 0,
            None => {
                let r = nx as f64 * (y[1] - y[0]) / (x[1] - x[0]);
                if r.is_finite() {
                    (r.round() as usize).max(1)
                } else {
                    1
                }
            }
        };
        Grid::new(x, y, nx, ny).map_err(anyhow::Error::new)
    }

    fn render(&self, path: &Path) -> Result<(Image, Option<f64>)> {
        let (p, time) = read(path)?;
        let grid = self.grid(&p, None)?;
        let img = render(&p, &self.view, self.mode, self.args.quantity, &grid)
            .with_context(|| format!("cannot render {}", path.display()))?;
        Ok((img, time))
    }
}

/// The colour scale.
#[derive(Clone, Copy, Debug)]
struct Scale {
    lo: f64,
    hi: f64,
    log: bool,
}

impl Scale {
    /// Position of `v` on the scale, in [0, 1] (values at or below a logarithmic scale's zero,
    /// and NaN, at 0).
    fn t(&self, v: f64) -> f64 {
        let t = if self.log {
            if !(v > 0.0) {
                return 0.0;
            }
            (v.log10() - self.lo.log10()) / (self.hi.log10() - self.lo.log10())
        } else {
            (v - self.lo) / (self.hi - self.lo)
        };
        if t.is_nan() {
            0.0
        } else {
            t.clamp(0.0, 1.0)
        }
    }
}

/// Runs `starsph render`.
pub(crate) fn cmd_render(a: RenderArgs, rep: &Reporter) -> Result<()> {
    let mode = match a.slice {
        Some(z0) => Mode::Slice { z0 },
        None => Mode::Projection,
    };
    if a.quantity == Quantity::Column && a.slice.is_some() {
        bail!("--quantity column is a projection; a slice shows the density with --quantity rho");
    }
    let target = target(&a.output, a.snapshots.len())?;
    let ffmpeg = match &target {
        Target::Movie(out) => Some(find_on_path("ffmpeg").ok_or_else(|| {
            anyhow!(
                "-o {}: writing a movie needs `ffmpeg` on PATH, and there is none (install it, or write frames with -o frames/)",
                out.display()
            )
        })?),
        _ => None,
    };
    let outputs = output_names(&target, &a.snapshots)?;
    let inputs: Vec<&Path> = a.snapshots.iter().map(PathBuf::as_path).collect();
    let movie_path = match &target {
        Target::Movie(out) => Some(out.clone()),
        _ => None,
    };
    for out in outputs.iter().chain(movie_path.iter()) {
        io::check_not_input(out, &inputs)?;
    }
    let log = if a.log {
        true
    } else if a.linear {
        false
    } else {
        matches!(
            a.quantity,
            Quantity::Column
                | Quantity::Density
                | Quantity::InternalEnergy
                | Quantity::SmoothingLength
        )
    };
    if let (true, Some([lo, _])) = (log, a.range) {
        if !(lo > 0.0) {
            bail!("--range {lo},…: a logarithmic scale needs a positive MIN (or give --linear)");
        }
    }
    let pool = thread_pool(a.threads)?;
    let view = View {
        axis: a.axis,
        angle: a.angle.to_radians(),
    };
    pool.install(|| -> Result<()> {
        let mut plan = Plan {
            args: &a,
            view,
            mode,
            fixed: None,
        };
        let centred = a.width.is_some() || a.centre.is_some();
        let given = a.xlim.is_some() && a.ylim.is_some();
        if given || (!centred && a.snapshots.len() > 1) {
            // One window for every frame: the limits given, or the union of the fitted ones.
            let fit = if given {
                None
            } else {
                let windows: Vec<([f64; 2], [f64; 2])> = a
                    .snapshots
                    .par_iter()
                    .map(|s| {
                        let (p, _) = read(s)?;
                        Ok(fit_window(&p, &view)?)
                    })
                    .collect::<Result<_>>()?;
                windows.into_iter().reduce(|u, w| {
                    (
                        [u.0[0].min(w.0[0]), u.0[1].max(w.0[1])],
                        [u.1[0].min(w.1[0]), u.1[1].max(w.1[1])],
                    )
                })
            };
            let empty = Particles::new();
            plan.fixed = Some(plan.grid(&empty, fit.or(Some(([0.0, 1.0], [0.0, 1.0]))))?);
        }
        rep.detail(format!("rendering {} snapshot(s)", a.snapshots.len()));
        let frames: Vec<(Option<Image>, Option<f64>, [f64; 2])> = a
            .snapshots
            .par_iter()
            .map(|s| {
                let (img, time) = plan.render(s)?;
                let range = value_range(&img.values, log).unwrap_or([f64::NAN; 2]);
                Ok((Some(img), time, range))
            })
            .collect::<Result<_>>()?;
        let kept: usize = frames
            .iter()
            .filter_map(|f| f.0.as_ref().map(|i| i.values.len()))
            .sum();
        let mut frames = frames;
        if kept > KEEP_VALUES {
            for f in &mut frames {
                f.0 = None;
            }
        }
        let scale = scale(
            &frames.iter().map(|f| f.2).collect::<Vec<_>>(),
            log,
            a.range,
        );
        let labels = Labels::new(&a, &view, mode, log);
        let encode = |k: usize, kind: Kind, out: &Path| -> Result<()> {
            let (img, time) = match &frames[k] {
                (Some(img), time, _) => (img.clone(), *time),
                (None, _, _) => plan.render(&a.snapshots[k])?,
            };
            write_frame(out, kind, &img, time, scale, &labels)
        };
        match &target {
            Target::Movie(out) => movie(out, ffmpeg.as_deref(), frames.len(), &encode)?,
            _ => {
                if let Target::Folder(dir) = &target {
                    std::fs::create_dir_all(dir)
                        .with_context(|| format!("cannot create the folder {}", dir.display()))?;
                }
                let kind = match &target {
                    Target::File(_, k) | Target::Pattern(_, k) => *k,
                    _ => Kind::Png,
                };
                outputs
                    .par_iter()
                    .enumerate()
                    .map(|(k, out)| encode(k, kind, out))
                    .collect::<Result<Vec<()>>>()?;
            }
        }
        for out in &outputs {
            rep.detail(format!("wrote {}", out.display()));
        }
        Ok(())
    })
}

/// The files a target writes, one per snapshot (none for a movie, which writes one file).
fn output_names(target: &Target, snapshots: &[PathBuf]) -> Result<Vec<PathBuf>> {
    Ok(match target {
        Target::File(p, _) => vec![p.clone()],
        Target::Movie(_) => Vec::new(),
        Target::Pattern(pat, _) => (0..snapshots.len())
            .map(|k| PathBuf::from(expand(pat, k).unwrap_or_else(|| pat.clone())))
            .collect(),
        Target::Folder(dir) => {
            let mut names: Vec<PathBuf> = Vec::new();
            for s in snapshots {
                let stem = s
                    .file_stem()
                    .ok_or_else(|| anyhow!("{}: a snapshot needs a file name", s.display()))?;
                let name = dir.join(Path::new(stem).with_extension("png"));
                if let Some(k) = names.iter().position(|n| *n == name) {
                    bail!(
                        "{} and {} would both be written to {}; use a pattern such as -o {}/frame%04d.png",
                        snapshots[k].display(),
                        s.display(),
                        name.display(),
                        dir.display()
                    );
                }
                names.push(name);
            }
            names
        }
    })
}

/// The colour scale of all frames from their value ranges.
fn scale(ranges: &[[f64; 2]], log: bool, given: Option<[f64; 2]>) -> Scale {
    if let Some([lo, hi]) = given {
        return Scale { lo, hi, log };
    }
    let lo = ranges
        .iter()
        .map(|r| r[0])
        .filter(|v| v.is_finite())
        .fold(f64::INFINITY, f64::min);
    let hi = ranges
        .iter()
        .map(|r| r[1])
        .filter(|v| v.is_finite())
        .fold(f64::NEG_INFINITY, f64::max);
    if !(lo.is_finite() && hi.is_finite()) {
        return if log {
            Scale {
                lo: 1.0,
                hi: 10.0,
                log,
            }
        } else {
            Scale {
                lo: 0.0,
                hi: 1.0,
                log,
            }
        };
    }
    if log {
        let lo = lo.max(hi * LOG_DYNAMIC_RANGE);
        let hi = if hi > lo { hi } else { lo * 10.0 };
        Scale { lo, hi, log }
    } else if hi > lo {
        Scale { lo, hi, log }
    } else {
        let d = if lo == 0.0 { 1.0 } else { 0.5 * lo.abs() };
        Scale {
            lo: lo - d,
            hi: hi + d,
            log,
        }
    }
}

fn find_on_path(name: &str) -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join(name))
        .find(|p| p.is_file())
}

/// Removes a folder when dropped.
struct TempFolder(PathBuf);

impl Drop for TempFolder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Renders the frames as PNG into a temporary folder beside `out`, then runs ffmpeg into a
/// temporary file that is renamed to `out` when ffmpeg succeeds.
fn movie(
    out: &Path,
    ffmpeg: Option<&Path>,
    frames: usize,
    encode: &(dyn Fn(usize, Kind, &Path) -> Result<()> + Sync),
) -> Result<()> {
    let ffmpeg = ffmpeg.ok_or_else(|| anyhow!("no ffmpeg"))?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = out
        .file_name()
        .ok_or_else(|| anyhow!("-o {}: a movie needs a file name", out.display()))?
        .to_string_lossy()
        .into_owned();
    let pid = std::process::id();
    let dir = TempFolder(parent.join(format!(".{name}.frames-{pid}")));
    std::fs::create_dir_all(&dir.0)
        .with_context(|| format!("cannot create the folder {}", dir.0.display()))?;
    (0..frames)
        .into_par_iter()
        .map(|k| encode(k, Kind::Png, &dir.0.join(format!("frame{k:06}.png"))))
        .collect::<Result<Vec<()>>>()?;
    let tmp = parent.join(format!(".{name}.tmp-{pid}.mp4"));
    let result = Command::new(ffmpeg)
        .args(["-nostdin", "-y", "-loglevel", "error", "-framerate"])
        .arg(MOVIE_FPS.to_string())
        .arg("-i")
        .arg(dir.0.join("frame%06d.png"))
        .args([
            "-vf",
            "pad=ceil(iw/2)*2:ceil(ih/2)*2",
            "-pix_fmt",
            "yuv420p",
        ])
        .arg(&tmp)
        .stdin(Stdio::null())
        .output();
    let fail = |msg: String| {
        let _ = std::fs::remove_file(&tmp);
        Err(anyhow!(msg))
    };
    match result {
        Err(e) => fail(format!("cannot run {}: {e}", ffmpeg.display())),
        Ok(o) if !o.status.success() => fail(format!(
            "{} failed ({}) writing {}: {}",
            ffmpeg.display(),
            o.status,
            out.display(),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
        Ok(_) => std::fs::rename(&tmp, out)
            .or_else(|e| fail(format!("cannot move the movie to {}: {e}", out.display()))),
    }
}

/// The texts of a picture and the headers of the value files.
struct Labels {
    /// Horizontal and vertical axis labels.
    x: String,
    y: String,
    /// The colour bar's label (with `log10` for a logarithmic scale).
    bar: String,
    /// The quantity and unit for file headers.
    quantity: String,
    unit: &'static str,
    /// The view in words.
    view: String,
    units: Units,
}

impl Labels {
    fn new(a: &RenderArgs, view: &View, mode: Mode, log: bool) -> Labels {
        let rsun = a.units == Units::Rsun;
        let [h, v, d] = a.axis.labels();
        let length = if rsun { " [R☉]" } else { "" };
        let unit = if rsun {
            match (a.quantity, mode) {
                (Quantity::Column, _) => "M☉/R☉²",
                (Quantity::Density, _) => "M☉/R☉³",
                (Quantity::InternalEnergy, _) => "G M☉/R☉",
                (Quantity::SmoothingLength, _) => "R☉",
                _ => "(G M☉/R☉)^1/2",
            }
        } else {
            "code units"
        };
        let symbol = match a.quantity {
            Quantity::Column => "Σ",
            Quantity::Density => "ρ",
            Quantity::InternalEnergy => "u",
            Quantity::Vx => "vx",
            Quantity::Vy => "vy",
            Quantity::Vz => "vz",
            Quantity::Speed => "|v|",
            Quantity::SmoothingLength => "h",
        };
        let shown = match (mode, a.quantity) {
            (Mode::Projection, Quantity::Column) => symbol.to_string(),
            (Mode::Projection, _) => format!("⟨{symbol}⟩ρ"),
            (Mode::Slice { .. }, _) => symbol.to_string(),
        };
        let bar = format!("{}{shown} [{unit}]", if log { "log₁₀ " } else { "" });
        let angle = if view.angle == 0.0 {
            String::new()
        } else {
            format!(", turned by {} deg", a.angle)
        };
        let view = match mode {
            Mode::Projection => format!("projection along {d}{angle}"),
            Mode::Slice { z0 } => format!("slice {d}' = {z0} (along {d}{angle})"),
        };
        let turned = if a.angle == 0.0 { "" } else { "'" };
        Labels {
            x: format!("{h}{turned}{length}"),
            y: format!("{v}{length}"),
            bar,
            quantity: a.quantity.name().to_string(),
            unit,
            view,
            units: a.units,
        }
    }

    fn time(&self, t: Option<f64>) -> String {
        match (t, self.units) {
            (None, _) => "t unknown".to_string(),
            (Some(t), Units::Code) => format!("t = {}", short(t)),
            (Some(t), Units::Rsun) => format!(
                "t = {} = {} h",
                short(t),
                short(t * starsph::setup::star::units::TIME_S / 3600.0)
            ),
        }
    }
}

/// A number in at most 4 significant digits, without trailing zeros.
fn short(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let decimals = (3 - a.log10().floor() as i32).max(0) as usize;
        let s = format!("{v:.decimals$}");
        if s.contains('.') {
            s.trim_end_matches('0').trim_end_matches('.').to_string()
        } else {
            s
        }
    } else {
        let s = format!("{v:.3e}");
        match s.split_once('e') {
            Some((m, e)) if m.contains('.') => {
                format!("{}e{e}", m.trim_end_matches('0').trim_end_matches('.'))
            }
            _ => s,
        }
    }
}

fn write_frame(
    out: &Path,
    kind: Kind,
    img: &Image,
    time: Option<f64>,
    scale: Scale,
    labels: &Labels,
) -> Result<()> {
    match kind {
        Kind::Png => {
            let bytes = picture(img, time, scale, labels)?;
            io::atomic_write(out, |w| w.write_all(&bytes))?;
        }
        Kind::Txt => io::atomic_write(out, |w| write_txt(w, img, time, labels))?,
        Kind::Npy => io::atomic_write(out, |w| write_npy(w, img, time, labels))?,
    }
    Ok(())
}

fn write_txt(
    w: &mut impl Write,
    img: &Image,
    time: Option<f64>,
    labels: &Labels,
) -> std::io::Result<()> {
    let g = &img.grid;
    let f = starsph::io::text::format_g17;
    writeln!(w, "# starsph render: {}", labels.view)?;
    writeln!(
        w,
        "# xmin xmax ymin ymax: {} {} {} {}",
        f(g.xmin),
        f(g.xmax),
        f(g.ymin),
        f(g.ymax)
    )?;
    writeln!(w, "# nx ny: {} {}", g.nx, g.ny)?;
    writeln!(w, "# quantity: {}", labels.quantity)?;
    writeln!(w, "# unit: {}", labels.unit)?;
    writeln!(
        w,
        "# time: {}",
        time.map_or_else(|| "unknown".to_string(), f)
    )?;
    writeln!(w, "# rows: {} lines of {} values, from y = ymin up, each from x = xmin; pixel (i, j) is centred at (xmin + (i + 1/2) dx, ymin + (j + 1/2) dy)", g.ny, g.nx)?;
    let mut line = String::new();
    for row in img.values.chunks(g.nx) {
        line.clear();
        for (k, v) in row.iter().enumerate() {
            if k > 0 {
                line.push(' ');
            }
            line.push_str(&f(*v));
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    Ok(())
}

fn write_npy(
    w: &mut impl Write,
    img: &Image,
    time: Option<f64>,
    labels: &Labels,
) -> std::io::Result<()> {
    let g = &img.grid;
    let f = starsph::io::text::format_g17;
    let mut header = format!(
        "{{'descr': '<f8', 'fortran_order': False, 'shape': ({}, {}), }} # xmin={} xmax={} ymin={} ymax={} nx={} ny={} quantity={} time={} rows=from-ymin-up",
        g.ny,
        g.nx,
        f(g.xmin),
        f(g.xmax),
        f(g.ymin),
        f(g.ymax),
        g.nx,
        g.ny,
        labels.quantity,
        time.map_or_else(|| "unknown".to_string(), f),
    );
    // Magic (6) + version (2) + length (2) + header + '\n', padded to a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    w.write_all(b"\x93NUMPY\x01\x00")?;
    let len = u16::try_from(header.len())
        .map_err(|_| std::io::Error::other("the .npy header is too long"))?;
    w.write_all(&len.to_le_bytes())?;
    w.write_all(header.as_bytes())?;
    for v in &img.values {
        w.write_all(&v.to_le_bytes())?;
    }
    Ok(())
}

/// An RGB canvas.
struct Canvas {
    width: usize,
    height: usize,
    rgb: Vec<u8>,
}

const BLACK: [u8; 3] = [0, 0, 0];
/// Font scale: each font pixel is drawn as `SCALE × SCALE` canvas pixels.
const SCALE: usize = 2;
/// Advance from one character to the next.
const ADVANCE: usize = 6 * SCALE;
/// Height of a line of text.
const TEXT_HEIGHT: usize = 7 * SCALE;

impl Canvas {
    fn new(width: usize, height: usize) -> Canvas {
        Canvas {
            width,
            height,
            rgb: vec![255; width * height * 3],
        }
    }

    fn set(&mut self, x: isize, y: isize, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height {
            let k = (y as usize * self.width + x as usize) * 3;
            self.rgb[k..k + 3].copy_from_slice(&c);
        }
    }

    fn rect(&mut self, x: isize, y: isize, w: usize, h: usize, c: [u8; 3]) {
        for dy in 0..h as isize {
            for dx in 0..w as isize {
                self.set(x + dx, y + dy, c);
            }
        }
    }

    /// Text with its top left corner at (x, y); `vertical` turns it a quarter to read upwards,
    /// (x, y) then being its bottom left corner.
    fn text(&mut self, x: isize, y: isize, s: &str, vertical: bool) {
        for (k, ch) in s.chars().enumerate() {
            let rows = glyph(ch);
            for (gy, row) in rows.iter().enumerate() {
                for (gx, bit) in row.bytes().enumerate() {
                    if bit != b'#' {
                        continue;
                    }
                    let along = (k * ADVANCE + gx * SCALE) as isize;
                    let across = (gy * SCALE) as isize;
                    let s = SCALE as isize;
                    if vertical {
                        self.rect(x + across, y - along - s, SCALE, SCALE, BLACK);
                    } else {
                        self.rect(x + along, y + across, SCALE, SCALE, BLACK);
                    }
                }
            }
        }
    }
}

fn text_width(s: &str) -> usize {
    (s.chars().count() * ADVANCE).saturating_sub(SCALE)
}

/// The rows of `ch`'s glyph (a hollow box for a character without one).
fn glyph(ch: char) -> [&'static str; 7] {
    FONT.iter()
        .find(|(c, _)| *c == ch)
        .map(|(_, g)| *g)
        .unwrap_or([
            "#####", "#...#", "#...#", "#...#", "#...#", "#...#", "#####",
        ])
}

/// Tick values: multiples of 1, 2 or 5 × 10ᵏ inside [lo, hi], about `target` of them (the step
/// nearest to (hi − lo)/target), and the step.
fn ticks(lo: f64, hi: f64, target: usize) -> (Vec<f64>, f64) {
    let raw = (hi - lo) / target.max(1) as f64;
    if !(raw > 0.0 && raw.is_finite()) {
        return (vec![lo], 1.0);
    }
    let mag = 10f64.powf(raw.log10().floor());
    // The nice step nearest to the raw one (in ratio).
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|f| f * mag)
        .min_by(|a, b| (a / raw).ln().abs().total_cmp(&(b / raw).ln().abs()))
        .unwrap_or(mag);
    let first = (lo / step - 1e-9).ceil() as i64;
    let last = (hi / step + 1e-9).floor() as i64;
    let values = (first..=last).map(|k| k as f64 * step + 0.0).collect();
    (values, step)
}

/// A tick label: as many decimals as the step needs, or exponent form for very large or small
/// steps.
fn tick_label(v: f64, step: f64) -> String {
    if v == 0.0 {
        return "0".to_string();
    }
    if step >= 1e-3 && v.abs() < 1e6 {
        let decimals = (-(step.log10().floor())).max(0.0) as usize;
        format!("{v:.decimals$}")
    } else {
        short(v)
    }
}

/// The colour map: 256 sRGB colours (see the module doc).
fn colour_map() -> Vec<[u8; 3]> {
    (0..256)
        .map(|k| {
            let t = k as f64 / 255.0;
            let l = 10.0 + 85.0 * t;
            let hue = (300.0 + 155.0 * t).to_radians();
            let chroma = 60.0 * (std::f64::consts::PI * t).sin().max(0.0).powf(0.8);
            let inside = |c: f64| {
                let rgb = lab_to_linear_srgb(l, c * hue.cos(), c * hue.sin());
                rgb.iter().all(|v| (0.0..=1.0).contains(v))
            };
            let c = if inside(chroma) {
                chroma
            } else {
                let (mut lo, mut hi) = (0.0, chroma);
                for _ in 0..40 {
                    let mid = 0.5 * (lo + hi);
                    if inside(mid) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                lo
            };
            let rgb = lab_to_linear_srgb(l, c * hue.cos(), c * hue.sin());
            rgb.map(|v| {
                let v = v.clamp(0.0, 1.0);
                let s = if v <= 0.003_130_8 {
                    12.92 * v
                } else {
                    1.055 * v.powf(1.0 / 2.4) - 0.055
                };
                (s * 255.0).round() as u8
            })
        })
        .collect()
}

/// CIELAB (D65) to linear sRGB.
fn lab_to_linear_srgb(l: f64, a: f64, b: f64) -> [f64; 3] {
    let fy = (l + 16.0) / 116.0;
    let fx = fy + a / 500.0;
    let fz = fy - b / 200.0;
    let inv = |f: f64| {
        let delta = 6.0 / 29.0;
        if f > delta {
            f * f * f
        } else {
            3.0 * delta * delta * (f - 4.0 / 29.0)
        }
    };
    let (x, y, z) = (0.950_47 * inv(fx), inv(fy), 1.088_83 * inv(fz));
    [
        3.240_454_2 * x - 1.537_138_5 * y - 0.498_531_4 * z,
        -0.969_266_0 * x + 1.876_010_8 * y + 0.041_556_0 * z,
        0.055_643_4 * x - 0.204_025_9 * y + 1.057_225_2 * z,
    ]
}

/// The PNG picture of `img` (see the module doc for the layout).
fn picture(img: &Image, time: Option<f64>, scale: Scale, labels: &Labels) -> Result<Vec<u8>> {
    let g = &img.grid;
    let (nx, ny) = (g.nx, g.ny);
    let width = nx + LEFT + RIGHT;
    let height = ny + TOP + BOTTOM;
    if u32::try_from(width).is_err() || u32::try_from(height).is_err() {
        bail!("the picture of {nx} × {ny} pixels is too large for a PNG");
    }
    let cmap = colour_map();
    let mut c = Canvas::new(width, height);
    let colour = |v: f64| cmap[(scale.t(v) * 255.0).round() as usize];
    for j in 0..ny {
        let y = TOP + (ny - 1 - j);
        for i in 0..nx {
            let k = (y * width + LEFT + i) * 3;
            c.rgb[k..k + 3].copy_from_slice(&colour(img.values[j * nx + i]));
        }
    }
    let (left, top) = (LEFT as isize, TOP as isize);
    let (w, h) = (nx as isize, ny as isize);
    // Frame.
    c.rect(left - 1, top - 1, nx + 2, 1, BLACK);
    c.rect(left - 1, top + h, nx + 2, 1, BLACK);
    c.rect(left - 1, top - 1, 1, ny + 2, BLACK);
    c.rect(left + w, top - 1, 1, ny + 2, BLACK);
    // x ticks.
    let (xt, xstep) = ticks(g.xmin, g.xmax, (nx / 80).clamp(3, 8));
    for v in xt {
        let px = left + ((v - g.xmin) / (g.xmax - g.xmin) * nx as f64).round() as isize;
        c.rect(px, top + h + 1, 1, 5, BLACK);
        let s = tick_label(v, xstep);
        c.text(px - text_width(&s) as isize / 2, top + h + 9, &s, false);
    }
    let s = &labels.x;
    c.text(
        left + w / 2 - text_width(s) as isize / 2,
        top + h + 9 + TEXT_HEIGHT as isize + 10,
        s,
        false,
    );
    // y ticks.
    let (yt, ystep) = ticks(g.ymin, g.ymax, (ny / 80).clamp(3, 8));
    for v in yt {
        let py = top + h - ((v - g.ymin) / (g.ymax - g.ymin) * ny as f64).round() as isize;
        c.rect(left - 6, py, 5, 1, BLACK);
        let s = tick_label(v, ystep);
        c.text(
            left - 9 - text_width(&s) as isize,
            py - TEXT_HEIGHT as isize / 2,
            &s,
            false,
        );
    }
    let s = &labels.y;
    c.text(8, top + h / 2 + text_width(s) as isize / 2, s, true);
    // Colour bar.
    let bar_x = left + w + 20;
    let bar_w = 20;
    for k in 0..ny {
        let t = 1.0 - (k as f64 + 0.5) / ny as f64;
        let col = cmap[(t * 255.0).round() as usize];
        c.rect(bar_x, top + k as isize, bar_w, 1, col);
    }
    c.rect(bar_x - 1, top - 1, bar_w + 2, 1, BLACK);
    c.rect(bar_x - 1, top + h, bar_w + 2, 1, BLACK);
    c.rect(bar_x - 1, top - 1, 1, ny + 2, BLACK);
    c.rect(bar_x + bar_w as isize, top - 1, 1, ny + 2, BLACK);
    let (blo, bhi) = if scale.log {
        (scale.lo.log10(), scale.hi.log10())
    } else {
        (scale.lo, scale.hi)
    };
    let (bt, bstep) = ticks(blo, bhi, (ny / 80).clamp(3, 8));
    let mut widest = 0;
    for v in bt {
        let py = top + h - ((v - blo) / (bhi - blo) * ny as f64).round() as isize;
        c.rect(bar_x + bar_w as isize + 1, py, 5, 1, BLACK);
        let s = tick_label(v, bstep);
        widest = widest.max(text_width(&s));
        c.text(
            bar_x + bar_w as isize + 9,
            py - TEXT_HEIGHT as isize / 2,
            &s,
            false,
        );
    }
    let s = &labels.bar;
    let label_x = (bar_x + bar_w as isize + 9 + widest as isize + 10)
        .min(width as isize - TEXT_HEIGHT as isize - 4);
    c.text(label_x, top + h / 2 + text_width(s) as isize / 2, s, true);
    // Time, top left.
    c.text(left, 14, &labels.time(time), false);
    let mut bytes = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut bytes, width as u32, height as u32);
        enc.set_color(png::ColorType::Rgb);
        enc.set_depth(png::BitDepth::Eight);
        enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
        let mut wr = enc.write_header().context("cannot encode the PNG")?;
        wr.write_image_data(&c.rgb)
            .context("cannot encode the PNG")?;
        wr.finish().context("cannot encode the PNG")?;
    }
    Ok(bytes)
}

/// The built-in 5 × 7 bitmap font: each glyph is 7 rows of 5 pixels, `#` set. Characters without
/// a glyph are drawn as a hollow box.
#[rustfmt::skip]
const FONT: &[(char, [&str; 7])] = &[
    (' ', [".....", ".....", ".....", ".....", ".....", ".....", "....."]),
    ('0', [".###.", "#...#", "#..##", "#.#.#", "##..#", "#...#", ".###."]),
    ('1', ["..#..", ".##..", "..#..", "..#..", "..#..", "..#..", ".###."]),
    ('2', [".###.", "#...#", "....#", "...#.", "..#..", ".#...", "#####"]),
    ('3', ["#####", "...#.", "..#..", "...#.", "....#", "#...#", ".###."]),
    ('4', ["...#.", "..##.", ".#.#.", "#..#.", "#####", "...#.", "...#."]),
    ('5', ["#####", "#....", "####.", "....#", "....#", "#...#", ".###."]),
    ('6', ["..##.", ".#...", "#....", "####.", "#...#", "#...#", ".###."]),
    ('7', ["#####", "....#", "...#.", "..#..", ".#...", ".#...", ".#..."]),
    ('8', [".###.", "#...#", "#...#", ".###.", "#...#", "#...#", ".###."]),
    ('9', [".###.", "#...#", "#...#", ".####", "....#", "...#.", ".##.."]),
    ('A', [".###.", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"]),
    ('B', ["####.", "#...#", "#...#", "####.", "#...#", "#...#", "####."]),
    ('C', [".###.", "#...#", "#....", "#....", "#....", "#...#", ".###."]),
    ('D', ["###..", "#..#.", "#...#", "#...#", "#...#", "#..#.", "###.."]),
    ('E', ["#####", "#....", "#....", "####.", "#....", "#....", "#####"]),
    ('F', ["#####", "#....", "#....", "####.", "#....", "#....", "#...."]),
    ('G', [".###.", "#...#", "#....", "#.###", "#...#", "#...#", ".####"]),
    ('H', ["#...#", "#...#", "#...#", "#####", "#...#", "#...#", "#...#"]),
    ('I', [".###.", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."]),
    ('J', ["..###", "...#.", "...#.", "...#.", "...#.", "#..#.", ".##.."]),
    ('K', ["#...#", "#..#.", "#.#..", "##...", "#.#..", "#..#.", "#...#"]),
    ('L', ["#....", "#....", "#....", "#....", "#....", "#....", "#####"]),
    ('M', ["#...#", "##.##", "#.#.#", "#.#.#", "#...#", "#...#", "#...#"]),
    ('N', ["#...#", "#...#", "##..#", "#.#.#", "#..##", "#...#", "#...#"]),
    ('O', [".###.", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."]),
    ('P', ["####.", "#...#", "#...#", "####.", "#....", "#....", "#...."]),
    ('Q', [".###.", "#...#", "#...#", "#...#", "#.#.#", "#..#.", ".##.#"]),
    ('R', ["####.", "#...#", "#...#", "####.", "#.#..", "#..#.", "#...#"]),
    ('S', [".####", "#....", "#....", ".###.", "....#", "....#", "####."]),
    ('T', ["#####", "..#..", "..#..", "..#..", "..#..", "..#..", "..#.."]),
    ('U', ["#...#", "#...#", "#...#", "#...#", "#...#", "#...#", ".###."]),
    ('V', ["#...#", "#...#", "#...#", "#...#", "#...#", ".#.#.", "..#.."]),
    ('W', ["#...#", "#...#", "#...#", "#.#.#", "#.#.#", "#.#.#", ".#.#."]),
    ('X', ["#...#", "#...#", ".#.#.", "..#..", ".#.#.", "#...#", "#...#"]),
    ('Y', ["#...#", "#...#", ".#.#.", "..#..", "..#..", "..#..", "..#.."]),
    ('Z', ["#####", "....#", "...#.", "..#..", ".#...", "#....", "#####"]),
    ('a', [".....", ".....", ".###.", "....#", ".####", "#...#", ".####"]),
    ('b', ["#....", "#....", "#.##.", "##..#", "#...#", "#...#", "####."]),
    ('c', [".....", ".....", ".###.", "#....", "#....", "#...#", ".###."]),
    ('d', ["....#", "....#", ".##.#", "#..##", "#...#", "#...#", ".####"]),
    ('e', [".....", ".....", ".###.", "#...#", "#####", "#....", ".###."]),
    ('f', ["..##.", ".#..#", ".#...", "###..", ".#...", ".#...", ".#..."]),
    ('g', [".....", ".####", "#...#", "#...#", ".####", "....#", ".###."]),
    ('h', ["#....", "#....", "#.##.", "##..#", "#...#", "#...#", "#...#"]),
    ('i', ["..#..", ".....", ".##..", "..#..", "..#..", "..#..", ".###."]),
    ('j', ["...#.", ".....", "..##.", "...#.", "...#.", "#..#.", ".##.."]),
    ('k', ["#....", "#....", "#..#.", "#.#..", "##...", "#.#..", "#..#."]),
    ('l', [".##..", "..#..", "..#..", "..#..", "..#..", "..#..", ".###."]),
    ('m', [".....", ".....", "##.#.", "#.#.#", "#.#.#", "#...#", "#...#"]),
    ('n', [".....", ".....", "#.##.", "##..#", "#...#", "#...#", "#...#"]),
    ('o', [".....", ".....", ".###.", "#...#", "#...#", "#...#", ".###."]),
    ('p', [".....", ".....", "####.", "#...#", "####.", "#....", "#...."]),
    ('q', [".....", ".....", ".##.#", "#..##", ".####", "....#", "....#"]),
    ('r', [".....", ".....", "#.##.", "##..#", "#....", "#....", "#...."]),
    ('s', [".....", ".....", ".###.", "#....", ".###.", "....#", "####."]),
    ('t', [".#...", ".#...", "###..", ".#...", ".#...", ".#..#", "..##."]),
    ('u', [".....", ".....", "#...#", "#...#", "#...#", "#..##", ".##.#"]),
    ('v', [".....", ".....", "#...#", "#...#", "#...#", ".#.#.", "..#.."]),
    ('w', [".....", ".....", "#...#", "#...#", "#.#.#", "#.#.#", ".#.#."]),
    ('x', [".....", ".....", "#...#", ".#.#.", "..#..", ".#.#.", "#...#"]),
    ('y', [".....", ".....", "#...#", "#...#", ".####", "....#", ".###."]),
    ('z', [".....", ".....", "#####", "...#.", "..#..", ".#...", "#####"]),
    ('.', [".....", ".....", ".....", ".....", ".....", ".##..", ".##.."]),
    (',', [".....", ".....", ".....", ".....", ".##..", "..#..", ".#..."]),
    ('-', [".....", ".....", ".....", "#####", ".....", ".....", "....."]),
    ('+', [".....", "..#..", "..#..", "#####", "..#..", "..#..", "....."]),
    ('=', [".....", ".....", "#####", ".....", "#####", ".....", "....."]),
    ('(', ["...#.", "..#..", ".#...", ".#...", ".#...", "..#..", "...#."]),
    (')', [".#...", "..#..", "...#.", "...#.", "...#.", "..#..", ".#..."]),
    ('[', [".###.", ".#...", ".#...", ".#...", ".#...", ".#...", ".###."]),
    (']', [".###.", "...#.", "...#.", "...#.", "...#.", "...#.", ".###."]),
    ('/', [".....", "....#", "...#.", "..#..", ".#...", "#....", "....."]),
    (':', [".....", ".##..", ".##..", ".....", ".##..", ".##..", "....."]),
    ('_', [".....", ".....", ".....", ".....", ".....", ".....", "#####"]),
    ('^', ["..#..", ".#.#.", "#...#", ".....", ".....", ".....", "....."]),
    ('|', ["..#..", "..#..", "..#..", "..#..", "..#..", "..#..", "..#.."]),
    ('<', ["...#.", "..#..", ".#...", "#....", ".#...", "..#..", "...#."]),
    ('>', [".#...", "..#..", "...#.", "....#", "...#.", "..#..", ".#..."]),
    ('·', [".....", ".....", ".....", "..#..", ".....", ".....", "....."]),
    ('☉', [".....", ".###.", "#...#", "#.#.#", "#...#", ".###.", "....."]),
    ('\'', ["..#..", "..#..", ".#...", ".....", ".....", ".....", "....."]),
    ('²', [".##..", "...#.", "..#..", ".###.", ".....", ".....", "....."]),
    ('³', [".##..", "..##.", "...#.", ".##..", ".....", ".....", "....."]),
    ('ρ', [".....", ".....", ".###.", "#...#", "#...#", "####.", "#...."]),
    ('Σ', ["#####", "#....", ".#...", "..#..", ".#...", "#....", "#####"]),
    ('⟨', ["...#.", "..#..", "..#..", ".#...", "..#..", "..#..", "...#."]),
    ('⟩', [".#...", "..#..", "..#..", "...#.", "..#..", "..#..", ".#..."]),
    ('₁', [".....", ".....", ".....", "..#..", ".##..", "..#..", ".###."]),
    ('₀', [".....", ".....", ".....", ".###.", "#...#", "#...#", ".###."]),
];
