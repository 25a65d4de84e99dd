//! End-to-end tests of `starsph convert` and of `[output] format = "hdf5"`: `.sph` → `.hdf5` →
//! `.sph` byte-identical, text tables, `info`, `render` and `density` of an `.hdf5` as of its
//! `.sph`, the refusals (an HDF5 file in a build without the feature,
//! a file that is not HDF5, an output that is the input), a run writing HDF5 snapshots equal to
//! the `.sph` run's, and (with `STARSPH_REQUIRE_YT=1`) yt loading a snapshot.

mod common;

use common::{rich_snapshot, small_table, Dir};
use starsph::io::sph;

#[test]
fn convert_sph_to_text_and_back() {
    let d = Dir::new("convert-text");
    sph::write(&d.join("a.sph"), &rich_snapshot(12)).unwrap();
    d.ok(&["convert", "a.sph", "a.txt", "-q"]);
    let text = d.read("a.txt");
    assert!(text.starts_with("# x y z m h rho vx vy vz u\n"), "{text}");
    assert_eq!(text.lines().count(), 13);
    d.ok(&["convert", "a.txt", "b.sph", "-q"]);
    let back = sph::read(&d.join("b.sph")).unwrap();
    let orig = rich_snapshot(12).particles;
    assert_eq!(back.particles.position, orig.position);
    assert_eq!(back.particles.mass, orig.mass);
    assert_eq!(back.particles.velocity, orig.velocity);
    assert_eq!(back.particles.internal_energy, orig.internal_energy);
    d.write("t.txt", small_table(5, Some(0.1)));
    d.ok(&["convert", "t.txt", "t.sph", "-q"]);
    assert_eq!(sph::read(&d.join("t.sph")).unwrap().particles.len(), 5);
    // The output may not be the input; a missing input names itself; nothing is written.
    d.fails(
        &["convert", "a.sph", "a.sph"],
        1,
        &["a.sph", "destroy the input"],
    );
    d.fails(&["convert", "none.sph", "x.txt"], 1, &["none.sph"]);
    assert!(!d.exists("x.txt"));
    d.assert_no_temp_files();
}

#[cfg(not(feature = "hdf5"))]
#[test]
fn hdf5_without_the_feature_says_how_to_build() {
    let d = Dir::new("convert-nofeature");
    sph::write(&d.join("a.sph"), &rich_snapshot(3)).unwrap();
    d.fails(
        &["convert", "a.sph", "a.hdf5"],
        1,
        &["a.hdf5", "--features hdf5"],
    );
    assert!(!d.exists("a.hdf5"));
    d.write("b.h5", "not read");
    d.fails(
        &["convert", "b.h5", "b.sph"],
        1,
        &["b.h5", "--features hdf5"],
    );
    assert!(!d.exists("b.sph"));
    let params = format!("{}\n[output]\nformat = \"hdf5\"\n", common::LATTICE_RUN);
    d.write("h.toml", params);
    d.fails(
        &["run", "h.toml", "-o", "out", "-q"],
        1,
        &["output.format", "hdf5"],
    );
    assert!(!d.exists("out"));
}

#[cfg(not(feature = "hdf5"))]
#[test]
fn reading_hdf5_without_the_feature_fails_by_name_in_every_command() {
    let d = Dir::new("read-nofeature");
    d.write("b.h5", "not read");
    for args in [
        &["info", "b.h5"][..],
        &["render", "b.h5", "-o", "map.txt"],
        &["density", "b.h5", "-o", "d.txt"],
        &[
            "interpolate",
            "b.h5",
            "--grid",
            "1,1,1",
            "--box",
            "0,1,0,1,0,1",
        ],
    ] {
        d.fails(args, 1, &["b.h5", "--features hdf5"]);
    }
    assert!(!d.exists("map.txt") && !d.exists("d.txt"));
}

/// `starsph info --json` of `file` without its `file` and `format` lines.
#[cfg(feature = "hdf5")]
fn info_numbers(d: &Dir, file: &str) -> Vec<String> {
    common::stdout(&d.ok(&["info", file, "--json"]))
        .lines()
        .filter(|l| !l.contains("\"file\"") && !l.contains("\"format\""))
        .map(str::to_string)
        .collect()
}

#[cfg(feature = "hdf5")]
#[test]
fn info_render_and_density_read_an_hdf5_snapshot_as_its_sph() {
    let d = Dir::new("read-hdf5");
    sph::write(&d.join("a.sph"), &rich_snapshot(60)).unwrap();
    d.ok(&["convert", "a.sph", "a.hdf5", "-q"]);
    d.ok(&["convert", "a.sph", "a.h5", "-q"]);
    let info = info_numbers(&d, "a.sph");
    assert!(
        info.iter().any(|l| l.contains("\"particles\": 60")),
        "{info:?}"
    );
    for h5 in ["a.hdf5", "a.h5"] {
        assert_eq!(info_numbers(&d, h5), info, "{h5}");
        let text = common::stdout(&d.ok(&["info", h5]));
        assert!(text.contains("HDF5 snapshot"), "{text}");
    }
    for (input, map, dens) in [
        ("a.sph", "sph.txt", "dsph.txt"),
        ("a.hdf5", "hdf5.txt", "dhdf5.txt"),
    ] {
        d.ok(&["render", input, "--pixels", "24", "-o", map, "-q"]);
        d.ok(&["density", input, "-n", "20", "-o", dens, "-q"]);
    }
    let map = d.read("sph.txt");
    assert!(map.lines().count() > 24, "{map}");
    assert_eq!(d.read("hdf5.txt"), map);
    assert_eq!(d.read("dhdf5.txt"), d.read("dsph.txt"));
    d.assert_no_temp_files();
}

#[cfg(feature = "hdf5")]
#[test]
fn sph_to_hdf5_to_sph_is_byte_identical() {
    let d = Dir::new("convert-hdf5");
    sph::write(&d.join("a.sph"), &rich_snapshot(20)).unwrap();
    for ext in ["hdf5", "h5"] {
        let h5 = format!("a.{ext}");
        let back = format!("back-{ext}.sph");
        d.ok(&["convert", "a.sph", &h5, "-q"]);
        d.ok(&["convert", &h5, &back, "-q"]);
        assert_eq!(
            std::fs::read(d.join("a.sph")).unwrap(),
            std::fs::read(d.join(&back)).unwrap(),
            "{ext}"
        );
    }
    // HDF5 to a text table and to HDF5 again.
    d.ok(&["convert", "a.hdf5", "a.txt", "-q"]);
    assert_eq!(d.read("a.txt").lines().count(), 21);
    d.ok(&["convert", "a.hdf5", "c.hdf5", "-q"]);
    let c = starsph::io::hdf5::read(&d.join("c.hdf5")).unwrap();
    assert_eq!(c, rich_snapshot(20));
    d.assert_no_temp_files();
}

#[cfg(feature = "hdf5")]
#[test]
fn a_file_that_is_not_hdf5_is_refused_with_its_name() {
    let d = Dir::new("convert-bad");
    d.write("bad.hdf5", "# x y z m\n0 0 0 1\n");
    d.fails(
        &["convert", "bad.hdf5", "out.sph"],
        1,
        &["bad.hdf5", "not a readable HDF5 file"],
    );
    assert!(!d.exists("out.sph"));
    d.fails(
        &["convert", "bad.hdf5", "bad.hdf5"],
        1,
        &["destroy the input"],
    );
    d.assert_no_temp_files();
}

#[cfg(feature = "hdf5")]
#[test]
fn a_run_with_hdf5_output_writes_the_particles_of_the_sph_run() {
    let d = Dir::new("run-hdf5");
    d.write("sph.toml", common::LATTICE_RUN);
    let params = format!("{}\n[output]\nformat = \"hdf5\"\n", common::LATTICE_RUN);
    d.write("h5.toml", params);
    d.ok(&["run", "sph.toml", "-o", "out-sph", "-q", "-t", "1"]);
    d.ok(&["run", "h5.toml", "-o", "out-h5", "-q", "-t", "1"]);
    for k in 0..3 {
        let h5 = d.join(&format!("out-h5/out000{k}.hdf5"));
        let snap = starsph::io::hdf5::read(&h5).unwrap();
        let reference = sph::read(&d.join(&format!("out-sph/out000{k}.sph"))).unwrap();
        assert_eq!(snap, reference, "snapshot {k}");
        assert!(!d.exists(&format!("out-h5/out000{k}.sph")));
    }
    // The HDF5 snapshots count as the run's outputs: a second run is refused, --overwrite
    // replaces them.
    d.fails(
        &["run", "h5.toml", "-o", "out-h5", "-q"],
        1,
        &["out0000.hdf5"],
    );
    d.ok(&["run", "h5.toml", "-o", "out-h5", "-q", "--overwrite"]);
    assert!(d.exists("out-h5/out0002.hdf5"));
}

/// yt loads a converted snapshot: particle count, total mass in M☉ and a density projection
/// (`tests/yt_load.py`). Runs only with `STARSPH_REQUIRE_YT=1`, and then fails when python3, h5py
/// or yt is missing.
#[cfg(feature = "hdf5")]
#[test]
fn yt_loads_a_snapshot() {
    if std::env::var("STARSPH_REQUIRE_YT").as_deref() != Ok("1") {
        eprintln!("skipped: set STARSPH_REQUIRE_YT=1 to load a snapshot with yt");
        return;
    }
    let d = Dir::new("yt");
    let mut snap = rich_snapshot(400);
    // A physical state: positive densities, masses summing to 2 M☉.
    let n = snap.particles.len();
    for i in 0..n {
        snap.particles.density[i] = 1.0 + (i % 7) as f64;
        snap.particles.mass[i] = 2.0 / n as f64;
    }
    sph::write(&d.join("s.sph"), &snap).unwrap();
    d.ok(&["convert", "s.sph", "s.hdf5", "-q"]);
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/yt_load.py");
    let out = std::process::Command::new("python3")
        .arg(&script)
        .args(["s.hdf5", "400", "2.0", "proj.png"])
        .current_dir(&d.path)
        .output()
        .expect("python3 is needed for the yt check (STARSPH_REQUIRE_YT=1)");
    assert!(
        out.status.success(),
        "yt check failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(std::fs::metadata(d.join("proj.png")).unwrap().len() > 0);
}
