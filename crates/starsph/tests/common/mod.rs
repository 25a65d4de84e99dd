//! Shared by the example tests: run an example's TOML as shipped into a scratch folder and read
//! back its last snapshot.

use starsph::hydro::Formulation;
use starsph::io::{sph, SphSnapshot};
use starsph::params::RunParameters;
use starsph::simulation::{run, snapshot_name, RunSummary};
use std::path::PathBuf;

/// `examples/<name>/<name>.toml`.
pub fn example(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(format!("../../examples/{name}/{name}.toml"))
}

/// Runs `examples/<name>/<name>.toml` with `[sph] formulation` set to `formulation` (`None`: as
/// shipped); returns the run's summary, its last snapshot and the wall time in seconds. The
/// scratch folder is removed.
pub fn run_example_as(
    name: &str,
    formulation: Option<Formulation>,
) -> (RunSummary, SphSnapshot, f64) {
    let path = example(name);
    let mut params = RunParameters::read(&path).unwrap();
    if formulation.is_some() {
        params.sph.formulation = formulation;
    }
    let tag = formulation.map_or("shipped".to_string(), |f| f.to_string());
    let out = std::env::temp_dir().join(format!("starsph-{name}-{tag}-{}", std::process::id()));
    let start = std::time::Instant::now();
    let summary = run(
        &params,
        path.parent().unwrap(),
        &out,
        &Default::default(),
        |_, _| {},
    )
    .unwrap();
    let wall = start.elapsed().as_secs_f64();
    let snap = sph::read(&out.join(snapshot_name(summary.snapshots - 1))).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
    (summary, snap, wall)
}
