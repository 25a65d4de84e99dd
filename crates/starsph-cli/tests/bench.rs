//! End-to-end tests of `starsph bench density`, `bench gravity` and `bench hydro --eos`: the JSON
//! line, its timings, and the refused arguments.

mod common;

use common::{generate, json_value, parse_flat_json, stdout, Dir};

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
fn bench_gravity_json() {
    let d = Dir::new("gravity-bench");
    let out = d.ok(&[
        "bench",
        "gravity",
        "-N",
        "20000",
        "--repeat",
        "1",
        "--threads",
        "2",
        "--targets",
        "200",
        "--json",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().expect("no output");
    assert_eq!(json_value(last, "particles"), "20000");
    assert_eq!(json_value(last, "threads"), "2");
    assert_eq!(json_value(last, "theta"), "0.5");
    assert_eq!(json_value(last, "direct_targets"), "200");
    for key in [
        "tree_seconds",
        "direct_seconds",
        "build_seconds",
        "walk_seconds",
    ] {
        let v: f64 = json_value(last, key)
            .parse()
            .unwrap_or_else(|_| panic!("{key} in {last}"));
        assert!(v > 0.0 && v.is_finite(), "{key} = {v}");
    }
    let rms: f64 = json_value(last, "rms_error").parse().unwrap();
    assert!(rms > 0.0 && rms < 1e-3, "rms error {rms}");
    let e_pot: f64 = json_value(last, "potential_energy").parse().unwrap();
    assert!((e_pot + 0.75).abs() < 0.02, "E_pot = {e_pot}");
    assert!(text.contains("rms relative error"), "{text}");
    // The momentum correction (default) leaves |Σ m a| / Σ m|a| at f64 round-off; without it the
    // tree's far field leaves ~10⁻⁵ (3000 particles) to ~3·10⁻⁶ (10⁵).
    assert_eq!(json_value(last, "momentum_correction"), "true");
    let net: f64 = json_value(last, "net_force").parse().unwrap();
    assert!(net < 1e-12, "net force {net}");
    let out = d.ok(&[
        "bench",
        "gravity",
        "-N",
        "3000",
        "--repeat",
        "1",
        "--targets",
        "0",
        "--no-momentum-correction",
        "--json",
        "-q",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    let last = text.lines().last().unwrap();
    assert_eq!(json_value(last, "momentum_correction"), "false");
    let net: f64 = json_value(last, "net_force").parse().unwrap();
    assert!(
        net > 1e-7 && net < 1e-3,
        "net force without the correction {net}"
    );
    // --direct times the full direct sum; --targets 0 leaves the error out.
    let out = d.ok(&[
        "bench", "gravity", "-N", "3000", "--repeat", "1", "--direct", "--json", "-q",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        json_value(text.lines().last().unwrap(), "direct_targets"),
        "3000"
    );
    let out = d.ok(&[
        "bench",
        "gravity",
        "-N",
        "3000",
        "--repeat",
        "1",
        "--targets",
        "0",
        "--json",
        "-q",
    ]);
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        json_value(text.lines().last().unwrap(), "rms_error"),
        "null"
    );
}

#[test]
fn bench_hydro_with_the_gas_and_radiation() {
    let d = Dir::new("bench-hydro-eos");
    let o = d.ok(&[
        "bench",
        "hydro",
        "-N",
        "3000",
        "--repeat",
        "1",
        "-t",
        "1",
        "--eos",
        "gas-radiation",
        "--json",
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(
        stderr.contains("gas-radiation equation of state"),
        "{stderr}"
    );
    let text = stdout(&o);
    let obj = parse_flat_json(text.lines().last().expect("no output"));
    for key in ["eos_seconds", "step_seconds"] {
        let v: f64 = obj
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.parse().unwrap())
            .unwrap_or_else(|| panic!("no key {key}"));
        assert!(v.is_finite() && v >= 0.0, "{key} = {v}");
    }
    d.fails(
        &["bench", "hydro", "-N", "3000", "--eos", "polytropic"],
        2,
        &["polytropic", "gas-radiation"],
    );
}
