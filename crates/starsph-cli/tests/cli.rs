//! End-to-end tests of the `starsph` binary: every test runs the real executable in its own
//! scratch folder and checks files, standard output, standard error and exit codes.

use starsph::io::{sph, Cooling, SphHeader, SphSnapshot};
use starsph::Particles;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_starsph");

// ---------------------------------------------------------------------------------------------
// Helpers
// ---------------------------------------------------------------------------------------------

/// A scratch folder of one test, removed when the test passes (kept for inspection on failure).
struct Dir {
    path: PathBuf,
}

impl Dir {
    fn new(name: &str) -> Dir {
        let path = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .join("cli-tests")
            .join(format!("{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&path);
        fs::create_dir_all(&path).unwrap();
        Dir { path }
    }

    fn join(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }

    fn write(&self, name: &str, contents: impl AsRef<[u8]>) -> PathBuf {
        let p = self.join(name);
        fs::write(&p, contents).unwrap();
        p
    }

    fn read(&self, name: &str) -> String {
        fs::read_to_string(self.join(name)).unwrap_or_else(|e| panic!("cannot read {name}: {e}"))
    }

    fn exists(&self, name: &str) -> bool {
        self.join(name).exists()
    }

    /// Names in the folder, sorted.
    fn entries(&self) -> Vec<String> {
        let mut v: Vec<String> = fs::read_dir(&self.path)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    fn assert_no_temp_files(&self) {
        let tmp: Vec<String> = self
            .entries()
            .into_iter()
            .filter(|n| n.starts_with('.') && n.contains(".tmp-"))
            .collect();
        assert!(tmp.is_empty(), "temporary files left behind: {tmp:?}");
    }

    /// Runs `starsph ARGS` in this folder.
    fn run(&self, args: &[&str]) -> Output {
        Command::new(BIN)
            .args(args)
            .current_dir(&self.path)
            .output()
            .expect("cannot start starsph")
    }

    /// Runs and requires success; returns the output.
    fn ok(&self, args: &[&str]) -> Output {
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
    fn fails(&self, args: &[&str], code: i32, needles: &[&str]) -> String {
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
    fn density_fails(&self, args: &[&str], needles: &[&str]) -> String {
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

fn assert_no_panic(out: &Output) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!stderr.contains("panicked"), "panic:\n{stderr}");
    assert!(!stderr.contains("RUST_BACKTRACE"), "panic:\n{stderr}");
}

fn stdout(out: &Output) -> String {
    String::from_utf8(out.stdout.clone()).expect("stdout is not UTF-8")
}

/// A parsed text table: header names and the rows as strings.
struct Table {
    header: String,
    rows: Vec<Vec<String>>,
}

impl Table {
    fn parse(text: &str) -> Table {
        let mut lines = text.lines();
        let header = lines.next().expect("empty table").to_string();
        let rows = lines
            .map(|l| l.split_whitespace().map(str::to_string).collect())
            .collect();
        Table { header, rows }
    }

    fn col(&self, name: &str) -> usize {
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

    fn strings(&self, name: &str) -> Vec<&str> {
        let k = self.col(name);
        self.rows.iter().map(|r| r[k].as_str()).collect()
    }

    fn values(&self, name: &str) -> Vec<f64> {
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
fn generate(dir: &Dir, n: usize, name: &str) {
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
fn small_table(n: usize, h: Option<f64>) -> String {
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
fn rich_snapshot(n: usize) -> SphSnapshot {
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
fn parse_flat_json(s: &str) -> Vec<(String, String)> {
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

// ---------------------------------------------------------------------------------------------
// A. Happy paths
// ---------------------------------------------------------------------------------------------

#[test]
fn generate_then_density_text_table() {
    let d = Dir::new("density-text");
    generate(&d, 2000, "in.txt");
    let input = Table::parse(&d.read("in.txt"));
    assert_eq!(input.header, "# x y z m");
    assert_eq!(input.rows.len(), 2000);

    d.ok(&["density", "in.txt", "-o", "out.txt"]);
    let text = d.read("out.txt");
    assert!(text.ends_with('\n'));
    let out = Table::parse(&text);
    assert_eq!(out.header, "# x y z m h rho nn");
    assert_eq!(out.rows.len(), 2000);
    assert!(
        out.rows.iter().all(|r| r.len() == 7),
        "every row has 7 fields"
    );
    // Input order, and x y z m the same values as the input strings.
    for c in ["x", "y", "z", "m"] {
        let a = input.values(c);
        let b = out.values(c);
        for (i, (a, b)) in a.iter().zip(&b).enumerate() {
            assert_eq!(a.to_bits(), b.to_bits(), "column {c}, particle {i}");
        }
        assert_eq!(input.strings(c), out.strings(c), "column {c} strings");
    }
    assert!(
        out.strings("nn").iter().all(|&s| s == "48"),
        "every nn is 48 (exact N_N)"
    );
    assert!(out.values("rho").iter().all(|&r| r > 0.0 && r.is_finite()));
    assert!(out.values("h").iter().all(|&h| h > 0.0 && h.is_finite()));
    // Density about 1 (unit box, total mass 1) on average.
    let rho = out.values("rho");
    let mean = rho.iter().sum::<f64>() / rho.len() as f64;
    assert!(mean > 0.5 && mean < 1.5, "mean rho {mean}");

    // Without -o: the same table on stdout.
    let o = d.ok(&["density", "in.txt"]);
    assert_eq!(o.stdout, text.as_bytes(), "stdout differs from out.txt");
    d.assert_no_temp_files();
}

#[test]
fn density_is_deterministic_and_thread_independent() {
    let d = Dir::new("threads");
    generate(&d, 3000, "in.txt");
    d.ok(&["density", "in.txt", "--threads", "1", "-o", "t1.txt"]);
    d.ok(&["density", "in.txt", "--threads", "2", "-o", "t2.txt"]);
    d.ok(&["density", "in.txt", "-t", "3", "-o", "t3.txt"]);
    d.ok(&["density", "in.txt", "-o", "tall.txt"]);
    let t1 = d.read("t1.txt");
    assert_eq!(t1, d.read("t2.txt"), "--threads 1 and 2 differ");
    assert_eq!(t1, d.read("t3.txt"), "--threads 1 and 3 differ");
    assert_eq!(t1, d.read("tall.txt"), "--threads 1 and default differ");
    // The .sph output too.
    d.ok(&["density", "in.txt", "--threads", "1", "-o", "t1.sph"]);
    d.ok(&["density", "in.txt", "--threads", "2", "-o", "t2.sph"]);
    assert_eq!(
        fs::read(d.join("t1.sph")).unwrap(),
        fs::read(d.join("t2.sph")).unwrap()
    );
}

#[test]
fn sph_round_trip_with_fixed_h_reproduces_rho() {
    let d = Dir::new("sph-round-trip");
    generate(&d, 2000, "in.txt");
    d.ok(&["density", "in.txt", "-o", "out.txt"]);
    d.ok(&["density", "in.txt", "-o", "out.sph"]);
    let snap = sph::read(&d.join("out.sph")).unwrap();
    assert_eq!(snap.particles.len(), 2000);
    assert_eq!(snap.header.nnopt, 48);
    assert!(snap.cooling.is_none());
    // The .sph holds the same h and rho as the text table, bit for bit.
    let table = Table::parse(&d.read("out.txt"));
    for (i, (h, rho)) in table
        .values("h")
        .iter()
        .zip(table.values("rho"))
        .enumerate()
    {
        assert_eq!(
            h.to_bits(),
            snap.particles.smoothing_length[i].to_bits(),
            "h of particle {i}"
        );
        assert_eq!(
            rho.to_bits(),
            snap.particles.density[i].to_bits(),
            "rho of particle {i}"
        );
    }

    // Fixed h from the .sph reproduces the same density.
    d.ok(&["density", "out.sph", "--fixed-h", "-o", "again.txt"]);
    let again = Table::parse(&d.read("again.txt"));
    assert_eq!(again.strings("h"), table.strings("h"));
    assert_eq!(
        again.strings("rho"),
        table.strings("rho"),
        "rho with --fixed-h from the .sph differs"
    );
    for c in ["x", "y", "z", "m"] {
        assert_eq!(again.strings(c), table.strings(c));
    }
    // And so does solving again from the .sph (its h is ignored then).
    d.ok(&["density", "out.sph", "-o", "resolved.txt"]);
    assert_eq!(d.read("resolved.txt"), d.read("out.txt"));
    // The extension is matched in any case.
    fs::copy(d.join("out.sph"), d.join("OUT.SPH")).unwrap();
    d.ok(&["density", "OUT.SPH", "--fixed-h", "-o", "upper.txt"]);
    assert_eq!(d.read("upper.txt"), d.read("again.txt"));
}

#[test]
fn fixed_h_from_text_table_keeps_h() {
    let d = Dir::new("fixed-h-text");
    generate(&d, 2000, "in.txt");
    d.ok(&["density", "in.txt", "-o", "out.txt"]);
    // out.txt has an h column (and rho, nn, which are read or ignored).
    d.ok(&["density", "out.txt", "--fixed-h", "-o", "again.txt"]);
    let a = Table::parse(&d.read("out.txt"));
    let b = Table::parse(&d.read("again.txt"));
    assert_eq!(b.strings("h"), a.strings("h"), "--fixed-h changed h");
    assert_eq!(
        b.strings("rho"),
        a.strings("rho"),
        "same h must give the same rho"
    );

    // A hand-written table with a constant h: h stays exactly that value.
    d.write("const.txt", small_table(200, Some(0.75)));
    d.ok(&["density", "const.txt", "--fixed-h", "-o", "const-out.txt"]);
    let c = Table::parse(&d.read("const-out.txt"));
    assert_eq!(c.rows.len(), 200);
    assert!(c.strings("h").iter().all(|&h| h == "0.75"));
    assert!(c.values("rho").iter().all(|&r| r > 0.0));
    // --neighbours does not matter with --fixed-h, even larger than the particle count.
    d.ok(&[
        "density",
        "const.txt",
        "--fixed-h",
        "-n",
        "500",
        "-o",
        "const-out2.txt",
    ]);
    assert_eq!(d.read("const-out2.txt"), d.read("const-out.txt"));
}

#[test]
fn sph_output_carries_input_fields() {
    let d = Dir::new("sph-carry");
    let snap = rich_snapshot(500);
    sph::write(&d.join("in.sph"), &snap).unwrap();
    d.ok(&["density", "in.sph", "-n", "32", "-o", "out.sph"]);
    let out = sph::read(&d.join("out.sph")).unwrap();
    let (p, q) = (&snap.particles, &out.particles);
    assert_eq!(q.len(), 500);
    // Header: everything kept but nnopt, which records the N_N used.
    let mut want_header = snap.header.clone();
    want_header.nnopt = 32;
    assert_eq!(out.header, want_header);
    assert_eq!(out.cooling, snap.cooling, "cooling columns lost");
    assert_eq!(q.position, p.position);
    assert_eq!(q.mass, p.mass);
    assert_eq!(q.velocity, p.velocity);
    assert_eq!(q.acceleration, p.acceleration);
    assert_eq!(q.internal_energy, p.internal_energy);
    assert_eq!(q.internal_energy_rate, p.internal_energy_rate);
    assert_eq!(q.potential, p.potential);
    assert_eq!(q.mean_molecular_weight, p.mean_molecular_weight);
    assert_eq!(q.star, p.star);
    assert_eq!(q.velocity_divergence, p.velocity_divergence);
    // h and rho are new.
    assert!(q.smoothing_length.iter().all(|&h| h > 0.0 && h != 0.123));
    assert!(q.density.iter().all(|&r| r > 0.0));

    // Text output from .sph input: x y z m as in the snapshot, nn = 32.
    d.ok(&["density", "in.sph", "-n", "32", "-o", "out.txt"]);
    let t = Table::parse(&d.read("out.txt"));
    assert_eq!(t.rows.len(), 500);
    assert!(t.strings("nn").iter().all(|&s| s == "32"));
    let x = t.values("x");
    assert!(x
        .iter()
        .zip(&p.position)
        .all(|(a, b)| a.to_bits() == b[0].to_bits()));
    let h = t.values("h");
    assert!(h
        .iter()
        .zip(&q.smoothing_length)
        .all(|(a, b)| a.to_bits() == b.to_bits()));

    // A text input written as .sph gets the default header with nnopt = N_N and no cooling.
    generate(&d, 300, "plain.txt");
    d.ok(&["density", "plain.txt", "-n", "40", "-o", "plain.sph"]);
    let plain = sph::read(&d.join("plain.sph")).unwrap();
    assert_eq!(
        plain.header,
        SphHeader {
            nnopt: 40,
            ..SphHeader::default()
        }
    );
    assert!(plain.cooling.is_none());
}

#[test]
fn other_neighbour_numbers() {
    let d = Dir::new("neighbours");
    generate(&d, 400, "in.txt");
    for n in ["2", "16", "100", "399"] {
        let o = d.ok(&["density", "in.txt", "--neighbours", n, "-q"]);
        let t = Table::parse(&stdout(&o));
        assert_eq!(t.rows.len(), 400);
        assert!(t.strings("nn").iter().all(|&s| s == n), "N_N = {n}");
        assert!(t.values("rho").iter().all(|&r| r > 0.0), "N_N = {n}");
    }
}

#[test]
fn every_kernel_runs() {
    let d = Dir::new("kernels");
    generate(&d, 2000, "in.txt");
    let mut outputs = Vec::new();
    for k in ["m4", "m4-table", "wendland-c4"] {
        let name = format!("out-{k}.txt");
        d.ok(&["density", "in.txt", "--kernel", k, "-o", &name]);
        let t = Table::parse(&d.read(&name));
        assert_eq!(t.rows.len(), 2000, "{k}");
        assert!(t.strings("nn").iter().all(|&s| s == "48"), "{k}");
        let rho = t.values("rho");
        assert!(rho.iter().all(|&r| r > 0.0 && r.is_finite()), "{k}");
        let mean = rho.iter().sum::<f64>() / rho.len() as f64;
        assert!(mean > 0.5 && mean < 1.5, "{k}: mean rho {mean}");
        outputs.push(d.read(&name));
    }
    // The default is m4.
    d.ok(&["density", "in.txt", "-o", "default.txt"]);
    assert_eq!(d.read("default.txt"), outputs[0]);
    // Wendland C4 is a different kernel: a different density.
    assert_ne!(outputs[0], outputs[2]);
}

#[test]
fn generate_lattices() {
    let d = Dir::new("lattices");
    for (kind, basis) in [("sc", 1), ("bcc", 2), ("fcc", 4), ("hcp", 2)] {
        let name = format!("{kind}.txt");
        d.ok(&[
            "generate",
            "lattice",
            "--lattice",
            kind,
            "--particles",
            "1000",
            "-o",
            &name,
        ]);
        let t = Table::parse(&d.read(&name));
        assert_eq!(t.header, "# x y z m", "{kind}");
        let n = t.rows.len();
        assert!(
            (500..=2000).contains(&n),
            "{kind}: {n} sites for 1000 asked"
        );
        assert_eq!(n % basis, 0, "{kind}: {n} sites");
        for c in ["x", "y", "z"] {
            assert!(
                t.values(c).iter().all(|&v| (0.0..=1.0).contains(&v)),
                "{kind}: {c} outside the unit box"
            );
        }
        // Density 1: total mass = volume = 1.
        let mass: f64 = t.values("m").iter().sum();
        assert!((mass - 1.0).abs() < 1e-9, "{kind}: total mass {mass}");
        // Density runs on it.
        let out = format!("{kind}-rho.txt");
        d.ok(&["density", &name, "-o", &out, "-q"]);
        assert_eq!(Table::parse(&d.read(&out)).rows.len(), n);
    }
    // The default lattice is fcc; a .sph output works too; a custom box is honoured.
    d.ok(&["generate", "lattice", "-N", "1000", "-o", "default.txt"]);
    assert_eq!(d.read("default.txt"), d.read("fcc.txt"));
    d.ok(&["generate", "lattice", "-N", "1000", "-o", "fcc.sph"]);
    assert_eq!(
        sph::read(&d.join("fcc.sph")).unwrap().particles.len(),
        Table::parse(&d.read("fcc.txt")).rows.len()
    );
    d.ok(&[
        "generate",
        "lattice",
        "--lattice",
        "sc",
        "-N",
        "64",
        "--box=-1,-1,-1,1,1,1",
        "-o",
        "box.txt",
    ]);
    let t = Table::parse(&d.read("box.txt"));
    assert_eq!(t.rows.len(), 64);
    assert!(t.values("x").iter().all(|&x| (-1.0..=1.0).contains(&x)));
    assert!(t.values("x").iter().any(|&x| x < 0.0));
}

#[test]
fn generate_uniform_options() {
    let d = Dir::new("generate-uniform");
    d.ok(&["generate", "uniform", "-N", "1000", "-o", "a.txt"]);
    d.ok(&["generate", "uniform", "-N", "1000", "-o", "b.txt"]);
    d.ok(&[
        "generate", "uniform", "-N", "1000", "--seed", "2", "-o", "c.txt",
    ]);
    assert_eq!(
        d.read("a.txt"),
        d.read("b.txt"),
        "same seed, different output"
    );
    assert_ne!(
        d.read("a.txt"),
        d.read("c.txt"),
        "different seeds, same output"
    );
    d.ok(&[
        "generate", "uniform", "-N", "500", "--box", "2", "-o", "box.txt",
    ]);
    let t = Table::parse(&d.read("box.txt"));
    assert_eq!(t.rows.len(), 500);
    assert!(t.values("x").iter().all(|&x| (0.0..=2.0).contains(&x)));
    assert!(t.values("x").iter().any(|&x| x > 1.0));
    let mass: f64 = t.values("m").iter().sum();
    assert!(
        (mass - 8.0).abs() < 1e-9,
        "total mass {mass} for a box of volume 8"
    );
    d.ok(&[
        "generate",
        "uniform",
        "-N",
        "500",
        "--box",
        "0,0,0,1,2,3",
        "-o",
        "box6.sph",
    ]);
    let s = sph::read(&d.join("box6.sph")).unwrap();
    assert_eq!(s.particles.len(), 500);
    assert!(s
        .particles
        .position
        .iter()
        .all(|p| p[1] <= 2.0 && p[2] <= 3.0));
    // Overwriting an existing file works.
    d.ok(&["generate", "uniform", "-N", "10", "-o", "a.txt"]);
    assert_eq!(Table::parse(&d.read("a.txt")).rows.len(), 10);
    d.assert_no_temp_files();
}

#[test]
fn text_input_variants() {
    let d = Dir::new("text-variants");
    let base = small_table(100, None);
    d.write("plain.txt", &base);
    d.ok(&["density", "plain.txt", "-n", "10", "-o", "plain-out.txt"]);
    let want = d.read("plain-out.txt");
    // Comma-separated, CRLF line ends, extra comments and blank lines, columns in another order
    // with extra unknown columns, Fortran D exponents: the same result.
    let rows: Vec<Vec<&str>> = base
        .lines()
        .skip(1)
        .map(|l| l.split_whitespace().collect())
        .collect();
    let mut csv = String::from("# x, y, z, m\n");
    let mut crlf = String::from("# x y z m\r\n");
    let mut reordered = String::from("# comment lines after the first are ignored\n");
    reordered.insert_str(0, "# m foo z y x\n");
    let mut fortran = String::from("# x y z m\n");
    for r in &rows {
        csv.push_str(&format!("{}, {},{} ,{}\n", r[0], r[1], r[2], r[3]));
        crlf.push_str(&format!("{} {} {} {}\r\n", r[0], r[1], r[2], r[3]));
        reordered.push_str(&format!(
            "{} whatever {} {} {}   # trailing comment\n\n",
            r[3], r[2], r[1], r[0]
        ));
        fortran.push_str(&format!("{} {} {} 1.0D+00\n", r[0], r[1], r[2]));
    }
    for (name, text) in [
        ("csv.txt", csv),
        ("crlf.txt", crlf),
        ("reordered.txt", reordered),
        ("fortran.txt", fortran),
    ] {
        d.write(name, text);
        let o = d.ok(&["density", name, "-n", "10", "-q"]);
        assert_eq!(stdout(&o), want, "{name}");
    }
    // Any extension other than .sph is a text table, as is no extension.
    d.write("noext", &base);
    let o = d.ok(&["density", "noext", "-n", "10", "-q"]);
    assert_eq!(stdout(&o), want);
}

#[test]
fn input_may_be_overwritten_by_output() {
    let d = Dir::new("in-place");
    generate(&d, 500, "in.txt");
    d.ok(&["density", "in.txt", "-o", "ref.txt"]);
    d.ok(&["density", "in.txt", "-o", "in.txt"]);
    assert_eq!(d.read("in.txt"), d.read("ref.txt"));
    d.assert_no_temp_files();
}

#[test]
fn bench_density_json() {
    let d = Dir::new("bench-json");
    let o = d.ok(&[
        "bench",
        "density",
        "-N",
        "20000",
        "--repeat",
        "1",
        "--threads",
        "2",
        "--json",
    ]);
    let text = stdout(&o);
    let last = text.lines().last().expect("no output");
    let obj = parse_flat_json(last);
    let get = |k: &str| -> &str {
        obj.iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
            .unwrap_or_else(|| panic!("no key {k} in {last}"))
    };
    assert_eq!(get("particles"), "20000");
    assert_eq!(get("threads"), "2");
    assert_eq!(get("neighbours"), "48");
    let secs: Vec<f64> = [
        "index_seconds",
        "h_seconds",
        "density_seconds",
        "total_seconds",
    ]
    .iter()
    .map(|k| {
        get(k)
            .parse::<f64>()
            .unwrap_or_else(|_| panic!("{k} = {} is not a number", get(k)))
    })
    .collect();
    assert!(secs.iter().all(|&s| s >= 0.0 && s.is_finite()), "{last}");
    assert!(
        secs[1] > 0.0 && secs[2] > 0.0,
        "h and density take time: {last}"
    );
    assert!(
        (secs[0] + secs[1] + secs[2] - secs[3]).abs() <= 1e-9 * secs[3].max(1.0),
        "total is not the sum: {last}"
    );
    // The human-readable lines come before it.
    assert!(text.contains("particles            20000"), "{text}");
    // Without --json the last line is not JSON.
    let o = d.ok(&["bench", "density", "-N", "2000", "--repeat", "2", "-q"]);
    assert!(!stdout(&o).contains('{'));
    assert!(
        o.stderr.is_empty(),
        "-q bench printed to stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn bench_density_from_input_and_fixed_h() {
    let d = Dir::new("bench-input");
    generate(&d, 3000, "in.txt");
    let o = d.ok(&[
        "bench", "density", "--input", "in.txt", "--repeat", "1", "--json", "-n", "32",
    ]);
    let text = stdout(&o);
    let obj = parse_flat_json(text.lines().last().unwrap());
    assert!(
        obj.iter().any(|(k, v)| k == "particles" && v == "3000"),
        "{text}"
    );
    assert!(
        obj.iter().any(|(k, v)| k == "neighbours" && v == "32"),
        "{text}"
    );
    // --fixed-h with generated particles: h is set for N_N, so the h stage costs nothing.
    let o = d.ok(&[
        "bench",
        "density",
        "-N",
        "5000",
        "--repeat",
        "1",
        "--fixed-h",
        "--json",
    ]);
    let obj = parse_flat_json(stdout(&o).lines().last().unwrap());
    assert!(
        obj.iter()
            .any(|(k, v)| k == "h_seconds" && v.parse::<f64>().unwrap() == 0.0),
        "{obj:?}"
    );
    assert!(
        obj.iter().any(|(k, v)| k == "fixed_h" && v == "true"),
        "{obj:?}"
    );
    // --fixed-h with an input lacking h is refused.
    d.fails(
        &[
            "bench",
            "density",
            "--input",
            "in.txt",
            "--fixed-h",
            "--repeat",
            "1",
        ],
        1,
        &["in.txt", "'h' column"],
    );
    d.fails(
        &["bench", "density", "--input", "missing.txt"],
        1,
        &["missing.txt", "No such file"],
    );
    d.fails(
        &["bench", "density", "-N", "100", "--repeat", "0"],
        1,
        &["--repeat"],
    );
    d.fails(
        &["bench", "density", "-N", "10"],
        1,
        &["10 particles", "N_N = 48"],
    );
    d.fails(
        &["bench", "density", "--input", "in.txt", "-N", "5"],
        2,
        &["cannot be used with"],
    );
}

#[test]
fn help_and_version() {
    let d = Dir::new("help");
    for args in [
        &["--help"][..],
        &["-h"],
        &["density", "--help"],
        &["generate", "--help"],
        &["bench", "--help"],
        &["bench", "density", "--help"],
        &["help"],
        &["help", "density"],
    ] {
        let o = d.ok(args);
        let s = stdout(&o);
        assert!(s.contains("Usage:"), "{args:?}: {s}");
    }
    assert!(stdout(&d.ok(&["density", "--help"])).contains("--fixed-h"));
    assert!(stdout(&d.ok(&["generate", "--help"])).contains("--lattice"));
    assert!(stdout(&d.ok(&["bench", "density", "--help"])).contains("--json"));
    let v = stdout(&d.ok(&["--version"]));
    assert!(v.starts_with("starsph "), "{v}");
    // No subcommand: usage error.
    let o = d.run(&[]);
    assert_eq!(o.status.code(), Some(2));
    assert_no_panic(&o);
}

#[test]
fn quiet_and_verbose() {
    let d = Dir::new("quiet");
    let o = d.ok(&["-q", "generate", "uniform", "-N", "500", "-o", "in.txt"]);
    assert!(o.stderr.is_empty() && o.stdout.is_empty());
    let o = d.ok(&["density", "in.txt", "-o", "out.txt", "-q"]);
    assert!(
        o.stderr.is_empty(),
        "stderr: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(o.stdout.is_empty());
    let o = d.ok(&["density", "in.txt", "--quiet"]);
    assert!(o.stderr.is_empty());
    assert_eq!(stdout(&o), d.read("out.txt"));
    // Default: a summary on stderr, nothing on stdout with -o.
    let o = d.ok(&["density", "in.txt", "-o", "out2.txt"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("500 particles") && e.contains("N_N = 48") && e.contains("wrote out2.txt"),
        "{e}"
    );
    assert!(o.stdout.is_empty());
    // -v adds the stage timings.
    let o = d.ok(&["-v", "density", "in.txt", "-o", "out3.txt"]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(e.contains("index") && e.contains("wall"), "{e}");
    // -q and -v conflict.
    d.fails(
        &["-q", "-v", "density", "in.txt"],
        2,
        &["cannot be used with"],
    );
    // Errors still print with -q.
    d.fails(&["-q", "density", "missing.txt"], 1, &["missing.txt"]);
}

// ---------------------------------------------------------------------------------------------
// B. Bad input
// ---------------------------------------------------------------------------------------------

#[test]
fn missing_input_file() {
    let d = Dir::new("missing");
    d.density_fails(
        &["does-not-exist.txt"],
        &["does-not-exist.txt", "No such file or directory"],
    );
    d.density_fails(
        &["does-not-exist.sph"],
        &["does-not-exist.sph", "No such file or directory"],
    );
}

#[test]
fn directory_as_input() {
    let d = Dir::new("dir-input");
    fs::create_dir(d.join("adir.txt")).unwrap();
    fs::create_dir(d.join("adir.sph")).unwrap();
    d.density_fails(&["adir.txt"], &["adir.txt", "directory"]);
    d.density_fails(&["adir.sph"], &["adir.sph"]);
}

#[cfg(unix)]
#[test]
fn unreadable_input() {
    use std::os::unix::fs::PermissionsExt;
    let d = Dir::new("unreadable");
    let p = d.write("secret.txt", small_table(100, None));
    fs::set_permissions(&p, fs::Permissions::from_mode(0o000)).unwrap();
    // Root can read anything; only check where the permission actually bites.
    if fs::read(&p).is_err() {
        d.density_fails(&["secret.txt"], &["secret.txt", "Permission denied"]);
    }
    fs::set_permissions(&p, fs::Permissions::from_mode(0o644)).unwrap();
}

#[test]
fn empty_and_header_only_files() {
    let d = Dir::new("empty");
    d.write("empty.txt", "");
    d.density_fails(&["empty.txt"], &["empty.txt", "empty file"]);
    d.write("empty.sph", "");
    d.density_fails(&["empty.sph"], &["empty.sph", "empty file"]);
    d.write("header-only.txt", "# x y z m\n");
    d.density_fails(&["header-only.txt"], &["header-only.txt", "no data lines"]);
    d.write("blank.txt", "\n\n   \n");
    d.density_fails(&["blank.txt"], &["blank.txt", "no header"]);
    d.write("no-header.txt", "1 2 3 4\n");
    d.density_fails(
        &["no-header.txt"],
        &["no-header.txt", "line 1", "before the header"],
    );
}

#[test]
fn header_lacking_columns() {
    let d = Dir::new("header");
    for (missing, header) in [
        ("x", "# y z m"),
        ("y", "# x z m h"),
        ("z", "# x y m"),
        ("m", "# x y z h rho"),
    ] {
        let ncols = header.split_whitespace().count() - 1;
        let row = vec!["1"; ncols].join(" ");
        let name = format!("no-{missing}.txt");
        d.write(&name, format!("{header}\n{row}\n"));
        let e = d.density_fails(
            &[&name],
            &[&name, "line 1", &format!("lacks column {missing}")],
        );
        assert!(!e.contains("columns"), "{e}");
    }
    d.write("no-xm.txt", "# y z\n1 2\n");
    d.density_fails(
        &["no-xm.txt"],
        &["no-xm.txt", "line 1", "lacks columns x m"],
    );
    d.write("dup.txt", "# x y z m x\n1 2 3 4 5\n");
    d.density_fails(
        &["dup.txt"],
        &["dup.txt", "line 1", "duplicate column name `x`"],
    );
    d.write("late-header.txt", "\n\n# x y\n1 2\n");
    d.density_fails(
        &["late-header.txt"],
        &["late-header.txt", "line 3", "lacks columns z m"],
    );
}

#[test]
fn wrong_number_of_fields() {
    let d = Dir::new("fields");
    let mut t = small_table(60, None);
    t.push_str("1 2 3\n");
    d.write("short.txt", &t);
    d.density_fails(
        &["short.txt", "-n", "10"],
        &["short.txt", "line 62", "expected 4 fields, found 3"],
    );
    let mut t = small_table(10, None);
    t.push_str("1 2 3 4 5\n");
    t.push_str(
        &small_table(50, None)
            .lines()
            .skip(1)
            .collect::<Vec<_>>()
            .join("\n"),
    );
    d.write("long.txt", &t);
    d.density_fails(
        &["long.txt", "-n", "10"],
        &["long.txt", "line 12", "expected 4 fields, found 5"],
    );
    d.write("csv-empty.txt", "# x,y,z,m\n1,2,3,4\n1,,3,4\n");
    d.density_fails(&["csv-empty.txt"], &["csv-empty.txt", "line 3", "column y"]);
}

#[test]
fn non_number_field() {
    let d = Dir::new("nan-field");
    let mut t = small_table(60, None);
    t.push_str("1 2 abc 1\n");
    d.write("bad.txt", &t);
    d.density_fails(
        &["bad.txt", "-n", "10"],
        &["bad.txt", "line 62", "column z", "`abc`", "is not a number"],
    );
    d.write("bad-m.txt", "# x y z m\n0 0 0 1\n0 0 1 1.0.0\n");
    d.density_fails(
        &["bad-m.txt"],
        &["bad-m.txt", "line 3", "column m", "`1.0.0`"],
    );
    d.write("binary.txt", b"# x y z m\n0 0 0 1\n\xff\xfe 0 0 1\n");
    d.density_fails(&["binary.txt"], &["binary.txt", "line 3", "UTF-8"]);
}

#[test]
fn nan_and_infinite_values() {
    let d = Dir::new("nan-inf");
    for (name, v, col) in [
        ("nan-x.txt", "nan", "x"),
        ("nan-m.txt", "NaN", "m"),
        ("inf-y.txt", "inf", "y"),
        ("neg-inf-z.txt", "-inf", "z"),
        ("infinity-m.txt", "infinity", "m"),
        ("overflow-x.txt", "1e999", "x"),
        ("nan-h.txt", "nan", "h"),
    ] {
        let mut t = String::from("# x y z m h\n");
        for k in 0..60 {
            t.push_str(&format!("{} {} {} 1 1\n", k % 4, (k / 4) % 4, k / 16));
        }
        let vals: Vec<String> = ["x", "y", "z", "m", "h"]
            .iter()
            .map(|c| {
                if *c == col {
                    v.to_string()
                } else {
                    "0.5".into()
                }
            })
            .collect();
        t.push_str(&vals.join(" "));
        t.push('\n');
        d.write(name, &t);
        d.density_fails(
            &[name, "-n", "10"],
            &[name, "line 62", &format!("column {col}"), "not finite"],
        );
    }
}

#[test]
fn zero_and_negative_mass() {
    let d = Dir::new("mass");
    for (name, m) in [
        ("zero.txt", "0"),
        ("neg.txt", "-1e-3"),
        ("negzero.txt", "-0"),
    ] {
        let mut t = small_table(60, None);
        // Particle 37 (0-based), i.e. data line 38, file line 39.
        let mut lines: Vec<String> = t.lines().map(str::to_string).collect();
        let mut f: Vec<String> = lines[38].split_whitespace().map(str::to_string).collect();
        f[3] = m.to_string();
        lines[38] = f.join(" ");
        t = lines.join("\n") + "\n";
        d.write(name, &t);
        d.density_fails(
            &[name, "-n", "10"],
            &[name, "line 39", "particle 37", "m = ", "mass must be > 0"],
        );
        d.density_fails(&[name, "-n", "10", "--fixed-h"], &[name, "'h' column"]);
    }
    // The same in a .sph input.
    let mut snap = rich_snapshot(100);
    snap.particles.mass[42] = 0.0;
    sph::write(&d.join("zero.sph"), &snap).unwrap();
    d.density_fails(
        &["zero.sph"],
        &["zero.sph", "particle 42", "m = 0", "mass must be > 0"],
    );
    snap.particles.mass[42] = f64::NAN;
    sph::write(&d.join("nan.sph"), &snap).unwrap();
    d.density_fails(
        &["nan.sph"],
        &["nan.sph", "particle 42", "m = NaN", "not a finite number"],
    );
    snap.particles.mass[42] = 0.01;
    snap.particles.position[7][1] = f64::INFINITY;
    sph::write(&d.join("inf.sph"), &snap).unwrap();
    d.density_fails(&["inf.sph"], &["inf.sph", "particle 7", "y = inf"]);
}

#[test]
fn bad_smoothing_length_with_fixed_h() {
    let d = Dir::new("bad-h");
    for (name, h) in [("zero-h.txt", "0"), ("neg-h.txt", "-0.5")] {
        let mut t = String::from("# x y z m h\n");
        for k in 0..60 {
            let hk = if k == 13 { h } else { "0.8" };
            t.push_str(&format!("{} {} {} 1 {hk}\n", k % 4, (k / 4) % 4, k / 16));
        }
        d.write(name, &t);
        d.density_fails(
            &[name, "--fixed-h"],
            &[name, "particle 13", "h = ", "smoothing length must be > 0"],
        );
        // Without --fixed-h the h column is ignored and the density is computed.
        d.ok(&["density", name, "-n", "10", "-q", "-o", "fine.txt"]);
    }
    // A .sph with h = 0 for one particle.
    let mut snap = rich_snapshot(100);
    snap.particles.smoothing_length[99] = 0.0;
    sph::write(&d.join("zero-h.sph"), &snap).unwrap();
    d.density_fails(
        &["zero-h.sph", "--fixed-h"],
        &["zero-h.sph", "particle 99", "h = 0"],
    );
    d.ok(&["density", "zero-h.sph", "-q", "-o", "fine.sph"]);
}

#[test]
fn fixed_h_without_h_column() {
    let d = Dir::new("fixed-h-no-h");
    generate(&d, 200, "in.txt");
    d.density_fails(
        &["in.txt", "--fixed-h"],
        &["in.txt", "--fixed-h", "no 'h' column"],
    );
}

#[test]
fn bad_neighbour_numbers() {
    let d = Dir::new("bad-nn");
    generate(&d, 100, "in.txt");
    d.density_fails(
        &["in.txt", "--neighbours", "1"],
        &["neighbours", "N_N = 1", "at least 2"],
    );
    d.density_fails(
        &["in.txt", "-n", "0"],
        &["neighbours", "N_N = 0", "at least 2"],
    );
    // 100 particles allow N_N up to 99.
    d.density_fails(
        &["in.txt", "-n", "100"],
        &["100 particles", "N_N = 100", "at least 101 particles"],
    );
    d.density_fails(&["in.txt", "-n", "5000"], &["100 particles", "N_N = 5000"]);
    d.ok(&["density", "in.txt", "-n", "99", "-q", "-o", "ok.txt"]);
    assert!(Table::parse(&d.read("ok.txt"))
        .strings("nn")
        .iter()
        .all(|&s| s == "99"));
    // Not a number, negative: clap refuses (exit 2), without output.
    d.fails(
        &["density", "in.txt", "-n", "many", "-o", "x.txt"],
        2,
        &["many"],
    );
    d.fails(&["density", "in.txt", "-n=-3", "-o", "x.txt"], 2, &["-3"]);
    assert!(!d.exists("x.txt"));
    // A single particle cannot have a neighbour at all.
    d.write("one.txt", "# x y z m\n0 0 0 1\n");
    d.density_fails(&["one.txt", "-n", "2"], &["1 particles", "N_N = 2"]);
}

/// A valid .sph of `n` particles (no cooling) and its bytes.
fn valid_sph(d: &Dir, n: usize, name: &str) -> Vec<u8> {
    let mut snap = rich_snapshot(n);
    snap.cooling = None;
    sph::write(&d.join(name), &snap).unwrap();
    fs::read(d.join(name)).unwrap()
}

#[test]
fn truncated_sph() {
    let d = Dir::new("truncated-sph");
    let bytes = valid_sph(&d, 100, "good.sph");
    // Header record 4+164+4 = 172 bytes; particle records 148 bytes; the trailer 12 bytes.
    assert_eq!(bytes.len(), 172 + 100 * 148 + 12);
    d.ok(&["density", "good.sph", "-q", "-o", "good-out.sph"]);
    // In the middle of particle 50 (0-based), i.e. record 52.
    let cut = 172 + 50 * 148 + 70;
    d.write("mid.sph", &bytes[..cut]);
    d.density_fails(
        &["mid.sph"],
        &[
            "mid.sph",
            "record 52",
            "file ends inside the particle record",
        ],
    );
    // Right at a record boundary: the next record's length marker is missing.
    d.write("boundary.sph", &bytes[..172 + 20 * 148]);
    d.density_fails(
        &["boundary.sph"],
        &[
            "boundary.sph",
            "record 22",
            "file ends before the particle record",
        ],
    );
    // Inside the header.
    d.write("header.sph", &bytes[..100]);
    d.density_fails(&["header.sph"], &["header.sph", "record 1", "header"]);
    // Only two bytes.
    d.write("tiny.sph", &bytes[..2]);
    d.density_fails(&["tiny.sph"], &["tiny.sph", "record 1"]);
    // The final ntot record missing.
    d.write("no-trailer.sph", &bytes[..bytes.len() - 12]);
    d.density_fails(
        &["no-trailer.sph"],
        &["no-trailer.sph", "record 102", "final ntot"],
    );
    // Extra data after the end.
    let mut extra = bytes.clone();
    extra.extend_from_slice(&[0u8; 8]);
    d.write("extra.sph", &extra);
    d.density_fails(
        &["extra.sph"],
        &["extra.sph", "record 103", "unexpected data"],
    );
}

#[test]
fn corrupt_sph_record_markers() {
    let d = Dir::new("corrupt-sph");
    let bytes = valid_sph(&d, 100, "good.sph");
    let set_u32 =
        |b: &mut Vec<u8>, at: usize, v: u32| b[at..at + 4].copy_from_slice(&v.to_le_bytes());

    // Leading marker of record 11 (particle 9).
    let mut b = bytes.clone();
    set_u32(&mut b, 172 + 9 * 148, 0xdead_beef);
    d.write("lead.sph", &b);
    d.density_fails(
        &["lead.sph"],
        &[
            "lead.sph",
            "record 11",
            "length marker says 3735928559 bytes, expected 140",
        ],
    );

    // Trailing marker of record 2.
    let mut b = bytes.clone();
    set_u32(&mut b, 172 + 144, 141);
    d.write("trail.sph", &b);
    d.density_fails(
        &["trail.sph"],
        &["trail.sph", "record 2", "trailing length marker says 141"],
    );

    // Header marker, big-endian.
    let mut b = bytes.clone();
    b[0..4].copy_from_slice(&164u32.to_be_bytes());
    d.write("big-endian.sph", &b);
    d.density_fails(
        &["big-endian.sph"],
        &["big-endian.sph", "record 1", "big-endian"],
    );

    // ntot larger than the file holds: fails at the record where the data end.
    let mut b = bytes.clone();
    set_u32(&mut b, 4, 1_000_000_000);
    d.write("huge-ntot.sph", &b);
    d.density_fails(&["huge-ntot.sph"], &["huge-ntot.sph", "record 102"]);

    // Negative ntot.
    let mut b = bytes.clone();
    set_u32(&mut b, 4, (-5i32) as u32);
    d.write("neg-ntot.sph", &b);
    d.density_fails(
        &["neg-ntot.sph"],
        &["neg-ntot.sph", "record 1", "ntot = -5 is negative"],
    );

    // Final ntot disagreeing with the header.
    let mut b = bytes.clone();
    let n = b.len();
    set_u32(&mut b, n - 8, 99);
    d.write("trailer-mismatch.sph", &b);
    d.density_fails(
        &["trailer-mismatch.sph"],
        &[
            "trailer-mismatch.sph",
            "record 102",
            "ntot = 99",
            "header says 100",
        ],
    );

    // ncooling set without the cooling columns: particle records have the wrong length.
    let mut b = bytes.clone();
    set_u32(&mut b, 4 + 124, 1);
    d.write("cooling.sph", &b);
    d.density_fails(
        &["cooling.sph"],
        &["cooling.sph", "record 2", "says 140 bytes, expected 156"],
    );

    // A text table named .sph is not a snapshot.
    d.write("text.sph", small_table(100, None));
    d.density_fails(&["text.sph"], &["text.sph", "record 1"]);
}

#[test]
fn unknown_flags_and_bad_option_values() {
    let d = Dir::new("flags");
    generate(&d, 100, "in.txt");
    let e = d.fails(
        &["density", "in.txt", "--bogus", "-o", "x.txt"],
        2,
        &["--bogus"],
    );
    assert!(e.contains("unexpected argument"), "{e}");
    d.fails(&["--bogus"], 2, &["--bogus"]);
    d.fails(&["frobnicate"], 2, &["frobnicate"]);
    d.fails(&["density"], 2, &["<INPUT>"]);
    d.fails(
        &["density", "in.txt", "--kernel", "bogus", "-o", "x.txt"],
        2,
        &["bogus", "m4", "m4-table", "wendland-c4"],
    );
    d.fails(
        &["density", "in.txt", "--threads", "many", "-o", "x.txt"],
        2,
        &["many"],
    );
    d.fails(
        &["density", "in.txt", "--threads=-1", "-o", "x.txt"],
        2,
        &["-1"],
    );
    assert!(!d.exists("x.txt"));
    // --threads 0 is refused by the program itself.
    d.density_fails(&["in.txt", "--threads", "0"], &["--threads", "at least 1"]);
}

#[test]
fn generate_bad_arguments() {
    let d = Dir::new("generate-bad");
    for dist in ["uniform", "lattice"] {
        d.fails(
            &["generate", dist, "--particles", "0", "-o", "g.txt"],
            1,
            &["particles", "at least one particle"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box", "1,2", "-o", "g.txt"],
            2,
            &["--box", "1,2", "x0,y0,z0,x1,y1,z1"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box", "abc", "-o", "g.txt"],
            2,
            &["--box", "'abc' is not a number"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box=0", "-o", "g.txt"],
            2,
            &["--box", "above its lower bound"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box=-1", "-o", "g.txt"],
            2,
            &["--box", "above its lower bound"],
        );
        d.fails(
            &[
                "generate",
                dist,
                "-N",
                "10",
                "--box",
                "0,0,0,1,1,0",
                "-o",
                "g.txt",
            ],
            2,
            &["--box", "above its lower bound"],
        );
        d.fails(
            &[
                "generate",
                dist,
                "-N",
                "10",
                "--box",
                "0,0,0,1,1,inf",
                "-o",
                "g.txt",
            ],
            2,
            &["--box", "finite"],
        );
        d.fails(
            &["generate", dist, "-N", "10", "--box", "nan", "-o", "g.txt"],
            2,
            &["--box"],
        );
        d.fails(&["generate", dist, "-N", "10"], 2, &["--output"]);
        d.fails(&["generate", dist, "-o", "g.txt"], 2, &["--particles"]);
    }
    d.fails(
        &[
            "generate",
            "lattice",
            "-N",
            "10",
            "--lattice",
            "diamond",
            "-o",
            "g.txt",
        ],
        2,
        &["diamond", "sc, bcc, fcc, hcp"],
    );
    d.fails(
        &["generate", "gaussian", "-N", "10", "-o", "g.txt"],
        2,
        &["gaussian"],
    );
    assert!(!d.exists("g.txt"));
    // An existing output is kept when generation fails.
    d.write("keep.txt", "precious\n");
    d.fails(
        &["generate", "uniform", "-N", "0", "-o", "keep.txt"],
        1,
        &["particles"],
    );
    assert_eq!(d.read("keep.txt"), "precious\n");
    d.assert_no_temp_files();
}

#[test]
fn unwritable_outputs() {
    let d = Dir::new("unwritable");
    generate(&d, 100, "in.txt");
    // Output into a folder that does not exist.
    d.fails(
        &["density", "in.txt", "-o", "no/such/dir/out.txt"],
        1,
        &["cannot write", "no/such/dir/out.txt"],
    );
    d.fails(
        &["generate", "uniform", "-N", "10", "-o", "no/such/dir/g.sph"],
        1,
        &["no/such/dir/g.sph"],
    );
    // Output over a folder: refused, the folder and its contents survive, no temp file left.
    fs::create_dir(d.join("outdir.txt")).unwrap();
    fs::write(d.join("outdir.txt").join("inside"), "x").unwrap();
    d.fails(
        &["density", "in.txt", "-o", "outdir.txt"],
        1,
        &["outdir.txt"],
    );
    assert!(d.join("outdir.txt").join("inside").exists());
    d.assert_no_temp_files();
}

// ---------------------------------------------------------------------------------------------
// Known problems (ignored until fixed; run with `cargo test -p starsph-cli -- --ignored`)
// ---------------------------------------------------------------------------------------------

/// `Error::Io` both formats its source in its message and returns it from `source()`, so the
/// CLI's `{:#}` chain prints the operating-system message twice:
/// `error: cannot read particles from x.txt: x.txt: No such file or directory (os error 2): No such file or directory (os error 2)`.
#[test]
fn io_error_message_not_repeated() {
    let d = Dir::new("io-error-repeat");
    let e = d.fails(
        &["density", "x.txt"],
        1,
        &["x.txt", "No such file or directory"],
    );
    assert_eq!(e.matches("No such file or directory").count(), 1, "{e}");
}

/// `--box -1,-1,-1,1,1,1` is taken for an unknown flag `-1`; only `--box=-1,...` works.
#[test]
fn negative_box_without_equals_sign() {
    let d = Dir::new("negative-box");
    d.ok(&[
        "generate",
        "uniform",
        "-N",
        "10",
        "--box",
        "-1,-1,-1,1,1,1",
        "-o",
        "g.txt",
    ]);
    // And a bad negative box is reported as a bad box, not as an unknown argument.
    d.fails(
        &[
            "generate", "uniform", "-N", "10", "--box", "-1", "-o", "g.txt",
        ],
        2,
        &["above its lower bound"],
    );
}

/// A small periodic lattice run: 2 outputs, then the bad-parameter cases of `starsph run`, each an
/// error naming the key, exit 1, and no output folder created.
#[test]
fn run_small_lattice_and_bad_parameters() {
    let d = Dir::new("run");
    let good = r#"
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
    d.write("good.toml", good);
    d.ok(&["run", "good.toml", "-o", "out", "-q"]);
    for f in [
        "out/out0000.sph",
        "out/out0001.sph",
        "out/out0002.sph",
        "out/energy.csv",
    ] {
        assert!(d.exists(f), "{f} missing");
    }
    let csv = d.read("out/energy.csv");
    assert!(
        csv.starts_with("step,t,dt,ekin,eint,epot,etot,px,py,pz,lx,ly,lz\n"),
        "{csv}"
    );
    let snap = starsph::io::sph::read(&d.join("out/out0002.sph")).unwrap();
    assert!(
        (snap.header.t - 0.02).abs() < 1e-12 && snap.header.nnopt == 32 && snap.header.nout == 2
    );

    for (name, from, to, needle) in [
        (
            "unknown-key.toml",
            "gamma = 1.4",
            "gamma = 1.4\ngama = 2",
            "gama",
        ),
        (
            "wrong-type.toml",
            "end_time = 0.02",
            "end_time = \"soon\"",
            "line 3",
        ),
        (
            "negative-end.toml",
            "end_time = 0.02",
            "end_time = -1.0",
            "run.end_time",
        ),
        ("gamma.toml", "gamma = 1.4", "gamma = 1.0", "eos.gamma"),
        (
            "u.toml",
            "internal_energy = 1.0",
            "internal_energy = -1.0",
            "initial.internal_energy",
        ),
        (
            "thin.toml",
            "hi = [1.0, 1.0, 1.0]",
            "hi = [1.0, 1.0, 0.1]",
            "parameter box: the shortest periodic edge",
        ),
        (
            "few.toml",
            "particles = 500",
            "particles = 20",
            "needs at least 33 particles",
        ),
    ] {
        d.write(name, good.replace(from, to));
        let out_dir = format!("out-{name}");
        d.fails(&["run", name, "-o", &out_dir], 1, &[needle]);
        assert!(
            !d.exists(&out_dir),
            "{name}: the failed run created {out_dir}"
        );
    }
    d.fails(&["run", "missing.toml"], 1, &["missing.toml"]);
}
