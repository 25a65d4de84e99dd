//! Helpers shared by the end-to-end tests of the `starsph` binary: a scratch folder per test
//! that runs the real executable in it, checks of success and failure, a parser of the text
//! tables, and small inputs (tables, snapshots) the tests feed the commands.
//!
//! Each test file is its own crate and uses only some of these helpers.
#![allow(dead_code)]

use starsph::io::{Cooling, SphHeader, SphSnapshot};
use starsph::Particles;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub const BIN: &str = env!("CARGO_BIN_EXE_starsph");

/// A small periodic lattice run (3 snapshots, a few steps).
pub const LATTICE_RUN: &str = r#"
[run]
end_time = 0.02
output_interval = 0.01

[sph]
neighbours = 32

[eos]
kind = "ideal"
gamma = 1.4

[boundary]
lo = [0.0, 0.0, 0.0]
hi = [1.0, 1.0, 1.0]
periodic = [true, true, true]

[initial]
kind = "lattice"
lattice = "fcc"
particles = 500
internal_energy = 1.0
"#;

/// A scratch folder of one test, removed when the test passes (kept for inspection on failure).
pub struct Dir {
    pub path: PathBuf,
}

impl Dir {
    pub fn new(name: &str) -> Dir {
        let path = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("cli-tests")
            .join(format!("{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&path);
        fs::create_dir_all(&path).unwrap();
        Dir { path }
    }

    pub fn join(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    pub fn write(&self, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let p = self.join(name);
        fs::write(&p, contents).unwrap();
        p
    }

    pub fn read(&self, name: &str) -> String {
        fs::read_to_string(self.join(name)).unwrap_or_else(|e| panic!("cannot read {name}: {e}"))
    }

    pub fn exists(&self, name: &str) -> bool {
        self.join(name).exists()
    }

    /// Names in the folder, sorted.
    pub fn entries(&self) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(&self.path)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    pub fn assert_no_temp_files(&self) {
        let tmp: Vec<String> = self
            .entries()
            .into_iter()
            .filter(|n| n.starts_with('.') && n.contains(".tmp-"))
            .collect();
        assert!(tmp.is_empty(), "temporary files left behind: {tmp:?}");
    }

    /// Runs `starsph ARGS` in this folder.
    pub fn run(&self, args: &[&str]) -> Output {
        Command::new(BIN)
            .args(args)
            .current_dir(&self.path)
            .output()
            .expect("cannot start starsph")
    }

    /// Runs and requires success; returns the output.
    pub fn ok(&self, args: &[&str]) -> Output {
        let out = self.run(args);
        assert!(
            out.status.success(),
            "starsph {args:?} failed ({:?})\nstderr:\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        assert_no_panic(&out);
        out
    }

    /// Runs and requires exit code `code`, no panic, and every one of `needles` in stderr.
    /// Returns stderr.
    pub fn fails(&self, args: &[&str], code: i32, needles: &[&str]) -> String {
        let out = self.run(args);
        let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
        assert_eq!(
            out.status.code(),
            Some(code),
            "starsph {args:?}: exit status {:?}, stderr:\n{stderr}",
            out.status
        );
        assert_no_panic(&out);
        for n in needles {
            assert!(
                stderr.contains(n),
                "starsph {args:?}: stderr lacks {n:?}:\n{stderr}"
            );
        }
        if code == 1 {
            // Status lines may come first (bench density); the error is the last line.
            let last = stderr.lines().last().unwrap_or("");
            assert!(
                last.starts_with("error: "),
                "starsph {args:?}: the last stderr line is not `error: …`:\n{stderr}"
            );
        }
        assert!(
            out.stdout.is_empty(),
            "starsph {args:?} printed to stdout on failure:\n{}",
            String::from_utf8_lossy(&out.stdout)
        );
        stderr
    }

    /// `fails` for a `density` command line, three times: without -o, with -o to a new text file
    /// and a new .sph file (neither may appear), and with -o to an existing file (left untouched).
    /// No temporary files may remain.
    pub fn density_fails(&self, args: &[&str], needles: &[&str]) -> String {
        let mut base: Vec<&str> = vec!["density"];
        base.extend_from_slice(args);
        let stderr = self.fails(&base, 1, needles);
        for out in ["new-output.txt", "new-output.sph"] {
            let mut a = base.clone();
            a.extend_from_slice(&["-o", out]);
            self.fails(&a, 1, needles);
            assert!(!self.exists(out), "starsph {a:?} failed but left {out}");
        }
        let sentinel = "# x y z m h rho nn\n1 2 3 4 5 6 7\n";
        self.write("existing-output.txt", sentinel);
        let mut a = base.clone();
        a.extend_from_slice(&["-o", "existing-output.txt"]);
        self.fails(&a, 1, needles);
        assert_eq!(
            self.read("existing-output.txt"),
            sentinel,
            "starsph {a:?} touched the existing output"
        );
        fs::remove_file(self.join("existing-output.txt")).unwrap();
        self.assert_no_temp_files();
        stderr
    }
}

impl Drop for Dir {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = fs::remove_dir_all(&self.path);
        }
    }
}

pub fn assert_no_panic(out: &Output) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "panic:\n{stderr}");
    assert!(!stderr.contains("RUST_BACKTRACE"), "panic:\n{stderr}");
}

pub fn stdout(out: &Output) -> String {
    String::from_utf8(out.stdout.clone()).expect("stdout is not UTF-8")
}

/// A parsed text table: header names and the rows as strings.
pub struct Table {
    pub header: String,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn parse(text: &str) -> Table {
        let mut lines = text.lines();
        let header = lines.next().expect("empty table").to_string();
        let rows = lines
            .map(|l| l.split_whitespace().map(str::to_string).collect())
            .collect();
        Table { header, rows }
    }

    pub fn col(&self, name: &str) -> usize {
        let names: Vec<&str> = self
            .header
            .trim_start_matches('#')
            .split_whitespace()
            .collect();
        names
            .iter()
            .position(|n| *n == name)
            .unwrap_or_else(|| panic!("no column {name} in {}", self.header))
    }

    pub fn strings(&self, name: &str) -> Vec<&str> {
        let k = self.col(name);
        self.rows.iter().map(|r| r[k].as_str()).collect()
    }

    pub fn values(&self, name: &str) -> Vec<f64> {
        self.strings(name)
            .iter()
            .map(|s| {
                s.parse::<f64>()
                    .unwrap_or_else(|_| panic!("`{s}` is not a number"))
            })
            .collect()
    }
}

/// `generate uniform -N n -o name` in `dir`.
pub fn generate(dir: &Dir, n: usize, name: &str) {
    dir.ok(&[
        "generate",
        "uniform",
        "-N",
        &n.to_string(),
        "-o",
        name,
        "-q",
    ]);
}

/// A small valid table: `n` particles on a jittered grid, unit masses. With `h`, an h column too.
pub fn small_table(n: usize, h: Option<f64>) -> String {
    let mut s = String::from(if h.is_some() {
        "# x y z m h\n"
    } else {
        "# x y z m\n"
    });
    for i in 0..n {
        let (x, y, z) = (
            (i % 5) as f64 + 0.01 * i as f64,
            ((i / 5) % 5) as f64,
            (i / 25) as f64,
        );
        match h {
            Some(h) => s.push_str(&format!("{x} {y} {z} 1 {h}\n")),
            None => s.push_str(&format!("{x} {y} {z} 1\n")),
        }
    }
    s
}

/// A snapshot with every field set to something recognisable, and cooling columns.
pub fn rich_snapshot(n: usize) -> SphSnapshot {
    let mut p = Particles::zeroed(n);
    let mut state = 12345u64;
    let mut rnd = || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    for i in 0..n {
        p.position[i] = [rnd(), rnd(), rnd()];
        p.velocity[i] = [i as f64, -(i as f64), 0.5];
        p.acceleration[i] = [1.0, 2.0, 3.0];
        p.mass[i] = 1.0 / n as f64 * (1.0 + 0.1 * rnd());
        p.smoothing_length[i] = 0.123;
        p.density[i] = -7.0;
        p.internal_energy[i] = 10.0 + i as f64;
        p.internal_energy_rate[i] = 0.25;
        p.potential[i] = -3.5;
        p.mean_molecular_weight[i] = 0.62;
        p.star[i] = (i % 2) as i32 + 1;
        p.velocity_divergence[i] = 0.75;
    }
    let header = SphHeader {
        nnopt: 99,
        t: 12.5,
        nout: 7,
        nit: 1234,
        omega2: 0.0,
        dt: 1e-3,
        ..SphHeader::default()
    };
    let cooling = Cooling {
        ueq: (0..n).map(|i| i as f64 * 2.0).collect(),
        tthermal: (0..n).map(|i| 100.0 + i as f64).collect(),
    };
    SphSnapshot {
        header,
        particles: p,
        cooling: Some(cooling),
    }
}

/// Minimal parser of a flat JSON object of numbers, strings, booleans and null: key → raw value.
pub fn parse_flat_json(s: &str) -> Vec<(String, String)> {
    let s = s.trim();
    assert!(
        s.starts_with('{') && s.ends_with('}'),
        "not a JSON object: {s}"
    );
    let body = &s[1..s.len() - 1];
    let mut parts = Vec::new();
    let (mut start, mut in_str, mut escaped) = (0, false, false);
    for (i, c) in body.char_indices() {
        if in_str {
            match (escaped, c) {
                (true, _) => escaped = false,
                (false, '\\') => escaped = true,
                (false, '"') => in_str = false,
                _ => {}
            }
            continue;
        }
        match c {
            '"' => in_str = true,
            ',' => {
                parts.push(&body[start..i]);
                start = i + 1;
            }
            '{' | '[' => panic!("nested JSON not expected: {s}"),
            _ => {}
        }
    }
    assert!(!in_str, "unterminated string in {s}");
    parts.push(&body[start..]);
    parts
        .into_iter()
        .map(|p| {
            let (k, v) = p
                .split_once(':')
                .unwrap_or_else(|| panic!("no `:` in `{p}` of {s}"));
            let k = k.trim();
            assert!(
                k.len() >= 2 && k.starts_with('"') && k.ends_with('"'),
                "bad key `{k}` in {s}"
            );
            let v = v.trim();
            let valid = v == "true"
                || v == "false"
                || v == "null"
                || (v.len() >= 2 && v.starts_with('"') && v.ends_with('"'))
                || (v.parse::<f64>().is_ok()
                    && !v.eq_ignore_ascii_case("nan")
                    && !v.to_ascii_lowercase().contains("inf"));
            assert!(valid, "bad JSON value `{v}` for {k} in {s}");
            (k[1..k.len() - 1].to_string(), v.to_string())
        })
        .collect()
}

/// The raw value of `key` in a one-line JSON object (up to the next `,` or `}`).
pub fn json_value<'a>(line: &'a str, key: &str) -> &'a str {
    let k = format!("\"{key}\":");
    let start = line
        .find(&k)
        .unwrap_or_else(|| panic!("no {key} in {line}"))
        + k.len();
    let rest = &line[start..];
    let end = rest.find([',', '}']).unwrap_or(rest.len());
    &rest[..end]
}
