//! End-to-end tests of `starsph density` on bad input files (text tables and `.sph` snapshots):
//! each must fail with exit code 1 and an error naming the file, the line or record and the
//! problem, and leave no output behind.

mod common;

use common::{generate, rich_snapshot, small_table, Dir};
use starsph::io::sph;
use std::fs;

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

#[test]
fn density_that_overflows_is_an_error_naming_the_particle() {
    let d = Dir::new("density-overflow");
    // m = 10³⁰⁰ with h = 10⁻¹⁰²: ρ ~ m/h³ is not representable. An error, not inf in a table.
    d.write(
        "heavy.txt",
        "# x y z m h\n0 0 0 1e300 1e-102\n1e-100 0 0 1e300 1e-102\n",
    );
    d.fails(
        &["density", "heavy.txt", "--fixed-h", "-o", "rho.txt"],
        1,
        &["heavy.txt", "line 2", "computed rho = inf", "overflowed"],
    );
    assert!(!d.exists("rho.txt"));
    // A coordinate whose square overflows is blamed on the coordinate, not on h.
    d.write("far.txt", "# x y z m h\n0 0 0 1 0.1\n0 -1e200 0 1 0.1\n");
    d.fails(
        &["density", "far.txt", "--fixed-h"],
        1,
        &["far.txt", "line 3", "y = -1e200", "beyond ±1e150"],
    );
}
