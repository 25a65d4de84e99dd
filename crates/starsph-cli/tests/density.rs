//! End-to-end tests of `starsph density` on valid input: the text table and snapshot outputs,
//! determinism over thread counts, `--fixed-h`, neighbour numbers, kernels and the accepted text
//! variants.

mod common;

use common::{generate, rich_snapshot, small_table, stdout, Dir, Table};
use starsph::io::{sph, SphHeader};
use std::fs;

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
