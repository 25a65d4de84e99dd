//! Checks our `out*.sph` layout (`docs/FORMATS.md` §1) against the real client: SPLASH 3.6
//! (Debian package `splash`). The same particles are written as our `.sph` snapshot (with and
//! without cooling columns) and as an ascii table, SPLASH renders both to numeric pixel maps, and
//! the maps must agree. A field misplaced in our binary records would change the picture.
//!
//! The exact commands, each run in its own empty directory with stdin from `/dev/null` (the ascii
//! table `t.txt` has the header `# x y z m h rho u vx`):
//!
//! ```text
//! splash -f starsmasher -x 1 -y 2 -r 8 -dev /null -o ascii --npix=48 out0001.sph               # ∫ρ dz
//! splash -f ascii       -x 1 -y 2 -r 6 -dev /null -o ascii --npix=48 t.txt
//! splash -f starsmasher -x 1 -y 2 -r 9 --xsec=0.4 -dev /null -o ascii --npix=48 out0001.sph    # u, slice z = 0.4
//! splash -f ascii       -x 1 -y 2 -r 7 --xsec=0.4 -dev /null -o ascii --npix=48 t.txt
//! splash -f starsmasher -x 1 -y 2 -r 4 -dev /null -o ascii --npix=48 out0001.sph               # <vx>, normalised
//! splash -f ascii       -x 1 -y 2 -r 8 -dev /null -o ascii --npix=48 t.txt
//! ```
//!
//! SPLASH's starsmasher columns are x y z vx vy vz m ρ u μ h du/dt T (1–13); particles with u = 0
//! are compact objects and are not rendered, so every particle here has u > 0. Each command writes
//! one `*.pix` file (`<input>_<quantity>_proj.pix` or `..._slice.pix`) into its directory.
//!
//! When `splash` is not on `PATH` the test prints a note and passes, unless `STARSPH_REQUIRE_SPLASH=1`
//! is set, in which case it fails.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use starsph::io::sph::{self, Cooling, SphHeader, SphSnapshot};
use starsph::Particles;

const NPIX: usize = 48;
const SPLASH_TIMEOUT: Duration = Duration::from_secs(120);

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        let dir = std::env::temp_dir().join(format!("starsph-splash-{}-{tag}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn splash_on_path() -> Option<PathBuf> {
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .map(|d| d.join("splash"))
        .find(|p| p.is_file())
}

/// A jittered 16³ lattice in the unit cube: uniform mass, h = 1.2 × spacing, and smooth, distinct
/// fields for ρ, u and vx so that each rendered map has structure.
fn lattice() -> Particles {
    const N: usize = 16;
    let spacing = 1.0 / N as f64;
    let mut state = 0x5eed_u64;
    let mut jitter = || {
        // xorshift64*, mapped to [-0.2, 0.2) × spacing.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        let r = (state.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64;
        (r - 0.5) * 0.4 * spacing
    };
    let n = N * N * N;
    let mut p = Particles::zeroed(n);
    let tau = std::f64::consts::TAU;
    let mut i = 0;
    for a in 0..N {
        for b in 0..N {
            for c in 0..N {
                let x = (a as f64 + 0.5) * spacing + jitter();
                let y = (b as f64 + 0.5) * spacing + jitter();
                let z = (c as f64 + 0.5) * spacing + jitter();
                p.position[i] = [x, y, z];
                p.mass[i] = 1.0 / n as f64;
                p.smoothing_length[i] = 1.2 * spacing;
                p.density[i] = 1.0 + 0.5 * (tau * x).sin() * (tau * y).cos();
                p.internal_energy[i] = 1.0 + 0.3 * (tau * z).cos() + 0.4 * x;
                p.velocity[i] = [2.0 + (tau * y).sin(), 0.1, -0.1];
                p.mean_molecular_weight[i] = 0.62;
                p.star[i] = 1;
                i += 1;
            }
        }
    }
    p
}

/// The ascii table SPLASH's ascii reader takes: the first comment line names the columns.
fn write_ascii(path: &Path, p: &Particles) {
    use std::fmt::Write as _;
    let mut s = String::from("# x y z m h rho u vx\n");
    for i in 0..p.len() {
        let [x, y, z] = p.position[i];
        let row = [
            x,
            y,
            z,
            p.mass[i],
            p.smoothing_length[i],
            p.density[i],
            p.internal_energy[i],
            p.velocity[i][0],
        ];
        let fields: Vec<String> = row
            .iter()
            .map(|&v| starsph::io::text::format_g17(v))
            .collect();
        writeln!(s, "{}", fields.join(" ")).unwrap();
    }
    std::fs::write(path, s).unwrap();
}

/// Runs splash in a fresh directory `dir` on `input` (copied there) and returns the pixel map.
fn render(splash: &Path, dir: &Path, input: &Path, args: &[&str]) -> Map {
    std::fs::create_dir_all(dir).unwrap();
    let name = input.file_name().unwrap();
    std::fs::copy(input, dir.join(name)).unwrap();
    let log = dir.join("splash.log");
    let log_file = std::fs::File::create(&log).unwrap();
    let npix = format!("--npix={NPIX}");
    let mut child = Command::new(splash)
        .args(args)
        .args(["-dev", "/null", "-o", "ascii", npix.as_str()])
        .arg(name)
        .current_dir(dir)
        .stdin(Stdio::null())
        .stdout(log_file.try_clone().unwrap())
        .stderr(log_file)
        .spawn()
        .unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(status) = child.try_wait().unwrap() {
            break status;
        }
        if start.elapsed() > SPLASH_TIMEOUT {
            let _ = child.kill();
            let _ = child.wait();
            panic!(
                "splash {args:?} did not finish within {SPLASH_TIMEOUT:?}; log:\n{}",
                read_log(&log)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(
        status.success(),
        "splash {args:?} failed ({status}); log:\n{}",
        read_log(&log)
    );
    let pix: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "pix"))
        .collect();
    assert_eq!(
        pix.len(),
        1,
        "splash {args:?} wrote {pix:?}; log:\n{}",
        read_log(&log)
    );
    parse_pix(&pix[0])
}

fn read_log(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// A SPLASH `-o ascii` pixel map: its size from the `# nx ny` comment line, then the numbers of
/// the non-comment lines.
fn parse_pix(path: &Path) -> Map {
    let text = std::fs::read_to_string(path).unwrap();
    let mut size = None;
    let mut values = Vec::new();
    for line in text.lines() {
        if let Some(comment) = line.trim_start().strip_prefix('#') {
            let dims: Vec<usize> = comment
                .split_whitespace()
                .filter_map(|w| w.parse().ok())
                .collect();
            if let [nx, ny] = dims[..] {
                if comment.split_whitespace().count() == 2 {
                    size = Some((nx, ny));
                }
            }
            continue;
        }
        values.extend(line.split_whitespace().map(|v| {
            v.parse::<f64>()
                .unwrap_or_else(|_| panic!("{path:?}: `{v}`"))
        }));
    }
    let size = size.unwrap_or_else(|| panic!("{path:?}: no `# nx ny` line"));
    assert_eq!(values.len(), size.0 * size.1, "{path:?}");
    assert!(size.0 >= NPIX && size.1 >= NPIX / 2, "{path:?}: {size:?}");
    Map { size, values }
}

/// A rendered pixel map.
struct Map {
    size: (usize, usize),
    values: Vec<f64>,
}

/// Asserts that two maps agree to `rel` of their largest value and have structure.
fn assert_maps_agree(what: &str, ours: &Map, reference: &Map, rel: f64) {
    assert_eq!(ours.size, reference.size, "{what}: map sizes differ");
    let (ours, reference) = (&ours.values, &reference.values);
    let max = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let min = reference.iter().fold(f64::INFINITY, |m, &v| m.min(v));
    assert!(max > 0.0, "{what}: the reference map is all zero");
    assert!(
        max - min > 0.05 * max,
        "{what}: the reference map is nearly constant ({min} .. {max})"
    );
    let worst = ours
        .iter()
        .zip(reference)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f64, f64::max);
    assert!(
        worst <= rel * max,
        "{what}: maps differ by up to {worst:e} (max value {max:e}, allowed {:e})",
        rel * max
    );
}

#[test]
fn splash_reads_our_sph_layout() {
    let Some(splash) = splash_on_path() else {
        if std::env::var("STARSPH_REQUIRE_SPLASH").as_deref() == Ok("1") {
            panic!("STARSPH_REQUIRE_SPLASH=1 but `splash` is not on PATH (Debian: apt-get install splash)");
        }
        eprintln!("note: `splash` not on PATH; skipping the SPLASH check (set STARSPH_REQUIRE_SPLASH=1 to require it)");
        return;
    };

    let tmp = TempDir::new("maps");
    let p = lattice();
    let header = SphHeader {
        nnopt: 40,
        t: 1.5,
        nout: 1,
        ..SphHeader::default()
    };
    let plain = tmp.0.join("out0001.sph");
    sph::write(
        &plain,
        &SphSnapshot {
            header: header.clone(),
            particles: p.clone(),
            cooling: None,
        },
    )
    .unwrap();
    let n = p.len();
    let cooling = Cooling {
        ueq: vec![0.5; n],
        tthermal: vec![1e3; n],
    };
    let cooled = tmp.0.join("out0002.sph");
    sph::write(
        &cooled,
        &SphSnapshot {
            header,
            particles: p.clone(),
            cooling: Some(cooling),
        },
    )
    .unwrap();
    let table = tmp.0.join("t.txt");
    write_ascii(&table, &p);

    // (label, starsmasher arguments, ascii arguments)
    let renders: [(&str, &[&str], &[&str]); 3] = [
        (
            "column density",
            &["-x", "1", "-y", "2", "-r", "8"],
            &["-x", "1", "-y", "2", "-r", "6"],
        ),
        (
            "u slice at z = 0.4",
            &["-x", "1", "-y", "2", "-r", "9", "--xsec=0.4"],
            &["-x", "1", "-y", "2", "-r", "7", "--xsec=0.4"],
        ),
        (
            "projected vx",
            &["-x", "1", "-y", "2", "-r", "4"],
            &["-x", "1", "-y", "2", "-r", "8"],
        ),
    ];
    for (k, (what, sph_args, ascii_args)) in renders.iter().enumerate() {
        let sph_args = [&["-f", "starsmasher"][..], sph_args].concat();
        let ascii_args = [&["-f", "ascii"][..], ascii_args].concat();
        let reference = render(
            &splash,
            &tmp.0.join(format!("ascii-{k}")),
            &table,
            &ascii_args,
        );
        for (tag, input) in [("sph", &plain), ("sph with cooling", &cooled)] {
            let ours = render(
                &splash,
                &tmp.0.join(format!("{}-{k}", tag.replace(' ', "-"))),
                input,
                &sph_args,
            );
            assert_maps_agree(&format!("{what} ({tag} vs ascii)"), &ours, &reference, 1e-5);
        }
    }
}
