//! Snapshot formats (`docs/FORMATS.md` §1 and §3): round trips, the exact byte layout of
//! `out*.sph`, every corruption the reader must report, text-table parse errors, and the atomic
//! writer.

use std::path::{Path, PathBuf};

use starsph::io::sph::{self, Cooling, SphHeader, SphSnapshot};
use starsph::io::{self, text, Format};
use starsph::{Error, Particles};

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> TempDir {
        use std::sync::atomic::{AtomicUsize, Ordering};
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir = std::env::temp_dir().join(format!("starsph-io-{}-{tag}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        TempDir(dir)
    }

    fn path(&self, name: &str) -> PathBuf {
        self.0.join(name)
    }

    fn entries(&self) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(&self.0)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        names
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Deterministic pseudo-random numbers (splitmix64).
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [lo, hi).
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `n` particles with every field set to distinct, awkward values.
fn sample_particles(n: usize, seed: u64) -> Particles {
    let mut rng = Rng(seed);
    let mut p = Particles::zeroed(n);
    for i in 0..n {
        let mut v3 = || {
            [
                rng.uniform(-1e3, 1e3),
                rng.uniform(-1.0, 1.0) * 1e-20,
                rng.uniform(-1.0, 1.0),
            ]
        };
        p.position[i] = v3();
        p.velocity[i] = v3();
        p.acceleration[i] = v3();
        p.mass[i] = rng.uniform(1e-9, 1.0);
        p.smoothing_length[i] = rng.uniform(1e-3, 10.0);
        p.density[i] = rng.uniform(1e-12, 1e3);
        p.internal_energy[i] = if i % 5 == 0 {
            0.0
        } else {
            rng.uniform(0.0, 1e6)
        };
        p.internal_energy_rate[i] = rng.uniform(-1.0, 1.0);
        p.potential[i] = -rng.uniform(0.0, 100.0);
        p.mean_molecular_weight[i] = rng.uniform(0.5, 2.0);
        p.star[i] = (i % 3) as i32 - 1;
        p.velocity_divergence[i] = rng.uniform(-1.0, 1.0);
    }
    if n > 2 {
        p.position[1] = [-0.0, f64::MIN_POSITIVE / 4.0, f64::MAX];
        p.velocity_divergence[2] = f64::NAN;
    }
    p
}

fn sample_header() -> SphHeader {
    SphHeader {
        nnopt: 48,
        hco: 0.25,
        hfloor: 1e-4,
        sep0: 3.5,
        tf: 1000.0,
        dtout: 10.0,
        nout: 17,
        nit: 123_456,
        t: 170.125,
        nav: 3,
        alpha: 1.0,
        beta: 2.0,
        tjumpahead: 1e30,
        ngr: 3,
        nrelax: 0,
        trelax: 1e30,
        dt: 0.015625,
        omega2: 0.0,
        erad: 2.5e-3,
        ndisplace: 1,
        displacex: 0.1,
        displacey: -0.2,
        displacez: 0.3,
    }
}

/// Every real of the store as bits, so that NaN and −0 compare exactly.
fn bits(p: &Particles) -> Vec<u64> {
    let mut out = Vec::new();
    for v in [&p.position, &p.velocity, &p.acceleration] {
        out.extend(v.iter().flatten().map(|x| x.to_bits()));
    }
    for v in [
        &p.mass,
        &p.smoothing_length,
        &p.density,
        &p.internal_energy,
        &p.internal_energy_rate,
        &p.potential,
        &p.mean_molecular_weight,
        &p.velocity_divergence,
    ] {
        out.extend(v.iter().map(|x| x.to_bits()));
    }
    out.extend(p.star.iter().map(|&s| s as u32 as u64));
    out
}

fn record_of(err: &Error) -> usize {
    match err {
        Error::Record { record, .. } => *record,
        other => panic!("expected Error::Record, got {other:?}"),
    }
}

fn message_of(err: &Error) -> String {
    match err {
        Error::Record { message, .. }
        | Error::Parse { message, .. }
        | Error::File { message, .. } => message.clone(),
        other => panic!("unexpected error {other:?}"),
    }
}

const HEADER_RECORD: usize = 4 + 164 + 4;
const PARTICLE_RECORD: usize = 4 + 140 + 4;
const TRAILER_RECORD: usize = 4 + 4 + 4;

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn i32_at(b: &[u8], at: usize) -> i32 {
    i32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

fn write_sample(dir: &TempDir, n: usize, cooling: bool) -> (PathBuf, SphSnapshot) {
    let particles = sample_particles(n, 7 + n as u64);
    let cooling = cooling.then(|| Cooling {
        ueq: (0..n).map(|i| 1.0 + i as f64 * 0.5).collect(),
        tthermal: (0..n).map(|i| 1e3 / (1.0 + i as f64)).collect(),
    });
    let snap = SphSnapshot {
        header: sample_header(),
        particles,
        cooling,
    };
    let path = dir.path(&format!(
        "out{n:04}{}.sph",
        if snap.cooling.is_some() { "c" } else { "" }
    ));
    sph::write(&path, &snap).unwrap();
    (path, snap)
}

#[test]
fn sph_round_trip_is_bit_exact() {
    let dir = TempDir::new("rt");
    for cooling in [false, true] {
        for n in [0, 1, 2, 50] {
            let (path, snap) = write_sample(&dir, n, cooling);
            let back = sph::read(&path).unwrap();
            assert_eq!(back.header, snap.header);
            assert_eq!(back.particles.len(), n);
            back.particles.check_lengths().unwrap();
            assert_eq!(
                bits(&back.particles),
                bits(&snap.particles),
                "n = {n}, cooling = {cooling}"
            );
            assert!(back.particles.neighbour_count.iter().all(|&c| c == 0));
            let bits_of = |c: &Option<Cooling>| {
                c.as_ref().map(|c| {
                    c.ueq
                        .iter()
                        .chain(&c.tthermal)
                        .map(|x| x.to_bits())
                        .collect::<Vec<_>>()
                })
            };
            assert_eq!(bits_of(&back.cooling), bits_of(&snap.cooling));
            assert_eq!(back.cooling.is_some(), cooling);
        }
    }
}

#[test]
fn sph_byte_layout_of_two_particles() {
    let dir = TempDir::new("layout");
    let (path, snap) = write_sample(&dir, 2, false);
    let b = std::fs::read(&path).unwrap();
    assert_eq!(
        b.len(),
        HEADER_RECORD + 2 * PARTICLE_RECORD + TRAILER_RECORD
    );
    assert_eq!(b.len(), 4 + 164 + 4 + 2 * (4 + 140 + 4) + 4 + 4 + 4);

    // Header record: markers and the fields at their FORMATS.md offsets (payload starts at 4).
    assert_eq!(u32_at(&b, 0), 164);
    assert_eq!(u32_at(&b, 168), 164);
    let h = 4;
    let hd = &snap.header;
    assert_eq!(i32_at(&b, h), 2, "ntot");
    assert_eq!(i32_at(&b, h + 4), hd.nnopt);
    assert_eq!(f64_at(&b, h + 8), hd.hco);
    assert_eq!(f64_at(&b, h + 16), hd.hfloor);
    assert_eq!(f64_at(&b, h + 24), hd.sep0);
    assert_eq!(f64_at(&b, h + 32), hd.tf);
    assert_eq!(f64_at(&b, h + 40), hd.dtout);
    assert_eq!(i32_at(&b, h + 48), hd.nout);
    assert_eq!(i32_at(&b, h + 52), hd.nit);
    assert_eq!(f64_at(&b, h + 56), hd.t);
    assert_eq!(i32_at(&b, h + 64), hd.nav);
    assert_eq!(f64_at(&b, h + 68), hd.alpha);
    assert_eq!(f64_at(&b, h + 76), hd.beta);
    assert_eq!(f64_at(&b, h + 84), hd.tjumpahead);
    assert_eq!(i32_at(&b, h + 92), hd.ngr);
    assert_eq!(i32_at(&b, h + 96), hd.nrelax);
    assert_eq!(f64_at(&b, h + 100), hd.trelax);
    assert_eq!(f64_at(&b, h + 108), hd.dt);
    assert_eq!(f64_at(&b, h + 116), hd.omega2);
    assert_eq!(i32_at(&b, h + 124), 0, "ncooling");
    assert_eq!(f64_at(&b, h + 128), hd.erad);
    assert_eq!(i32_at(&b, h + 136), hd.ndisplace);
    assert_eq!(f64_at(&b, h + 140), hd.displacex);
    assert_eq!(f64_at(&b, h + 148), hd.displacey);
    assert_eq!(f64_at(&b, h + 156), hd.displacez);

    // Particle records.
    let p = &snap.particles;
    for i in 0..2 {
        let start = HEADER_RECORD + i * PARTICLE_RECORD;
        assert_eq!(u32_at(&b, start), 140);
        assert_eq!(u32_at(&b, start + 144), 140);
        let q = start + 4;
        let reals: Vec<f64> = (0..16).map(|k| f64_at(&b, q + 8 * k)).collect();
        let want = [
            p.position[i][0],
            p.position[i][1],
            p.position[i][2],
            p.mass[i],
            p.smoothing_length[i],
            p.density[i],
            p.velocity[i][0],
            p.velocity[i][1],
            p.velocity[i][2],
            p.acceleration[i][0],
            p.acceleration[i][1],
            p.acceleration[i][2],
            p.internal_energy[i],
            p.internal_energy_rate[i],
            p.potential[i],
            p.mean_molecular_weight[i],
        ];
        assert_eq!(
            reals.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            want.map(f64::to_bits).to_vec()
        );
        assert_eq!(i32_at(&b, q + 128), p.star[i], "cc");
        assert_eq!(
            f64_at(&b, q + 132).to_bits(),
            p.velocity_divergence[i].to_bits(),
            "divv"
        );
    }

    // Final record: ntot again.
    let t = HEADER_RECORD + 2 * PARTICLE_RECORD;
    assert_eq!(u32_at(&b, t), 4);
    assert_eq!(i32_at(&b, t + 4), 2);
    assert_eq!(u32_at(&b, t + 8), 4);
}

#[test]
fn sph_byte_layout_with_cooling() {
    let dir = TempDir::new("layoutc");
    let (path, snap) = write_sample(&dir, 3, true);
    let b = std::fs::read(&path).unwrap();
    assert_eq!(b.len(), HEADER_RECORD + 3 * (4 + 156 + 4) + TRAILER_RECORD);
    assert_eq!(i32_at(&b, 4 + 124), 1, "ncooling");
    let q = HEADER_RECORD + (4 + 156 + 4) + 4; // payload of particle 1
    assert_eq!(u32_at(&b, q - 4), 156);
    let c = snap.cooling.as_ref().unwrap();
    assert_eq!(f64_at(&b, q + 140), c.ueq[1]);
    assert_eq!(f64_at(&b, q + 148), c.tthermal[1]);
}

#[test]
fn sph_default_header() {
    let h = SphHeader::default();
    assert_eq!(h.tjumpahead, 1e30);
    assert_eq!((h.alpha, h.beta, h.nav), (1.0, 2.0, 3));
    assert_eq!(h.omega2, 0.0);
    assert_eq!(h.t, 0.0);
}

#[test]
fn sph_empty_file() {
    let dir = TempDir::new("empty");
    let path = dir.path("out.sph");
    std::fs::write(&path, b"").unwrap();
    match sph::read(&path) {
        Err(Error::File { message, path: p }) => {
            assert_eq!(message, "empty file");
            assert_eq!(p, path);
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn sph_missing_file_is_io_error() {
    let dir = TempDir::new("missing");
    let path = dir.path("nope.sph");
    assert!(matches!(sph::read(&path), Err(Error::Io { path: p, .. }) if p == path));
}

/// The record (1-based) holding byte `offset` of a file of `n` particles with `rec` bytes each.
fn record_at(offset: usize, n: usize, rec: usize) -> usize {
    if offset < HEADER_RECORD {
        1
    } else if offset < HEADER_RECORD + n * rec {
        2 + (offset - HEADER_RECORD) / rec
    } else {
        n + 2
    }
}

#[test]
fn sph_truncated_at_every_offset() {
    let dir = TempDir::new("trunc");
    for cooling in [false, true] {
        let n = 3;
        let (path, _) = write_sample(&dir, n, cooling);
        let full = std::fs::read(&path).unwrap();
        let rec = if cooling {
            4 + 156 + 4
        } else {
            PARTICLE_RECORD
        };
        let cut = dir.path("cut.sph");
        for len in 1..full.len() {
            std::fs::write(&cut, &full[..len]).unwrap();
            let err = sph::read(&cut).unwrap_err();
            assert_eq!(
                record_of(&err),
                record_at(len, n, rec),
                "cut at {len} bytes: {err}"
            );
        }
    }
}

#[test]
fn sph_length_marker_corruption() {
    let dir = TempDir::new("marker");
    let n = 4;
    let (path, _) = write_sample(&dir, n, false);
    let full = std::fs::read(&path).unwrap();
    let bad = dir.path("bad.sph");
    let with = |at: usize, value: u32| {
        let mut b = full.clone();
        b[at..at + 4].copy_from_slice(&value.to_le_bytes());
        std::fs::write(&bad, &b).unwrap();
        sph::read(&bad).unwrap_err()
    };

    // Leading marker of the header.
    let e = with(0, 160);
    assert_eq!(record_of(&e), 1);
    assert!(message_of(&e).contains("expected 164"), "{e}");
    // A big-endian file gets a hint.
    let e = with(0, 164u32.swap_bytes());
    assert!(message_of(&e).contains("big-endian"), "{e}");
    // Trailing marker of the header.
    let e = with(168, 165);
    assert_eq!(record_of(&e), 1);
    assert!(message_of(&e).contains("trailing"), "{e}");
    // Leading marker of particle record 3 (second particle).
    let e = with(HEADER_RECORD + PARTICLE_RECORD, 0xFFFF_FFFF);
    assert_eq!(record_of(&e), 3);
    // Trailing marker of the last particle record.
    let e = with(HEADER_RECORD + n * PARTICLE_RECORD - 4, 141);
    assert_eq!(record_of(&e), n + 1);
    // Final record's leading marker.
    let e = with(HEADER_RECORD + n * PARTICLE_RECORD, 8);
    assert_eq!(record_of(&e), n + 2);
}

#[test]
fn sph_wrong_payload_length() {
    // Consistent markers, but 148-byte particle records: record 2 is reported.
    let dir = TempDir::new("payload");
    let (path, _) = write_sample(&dir, 2, false);
    let full = std::fs::read(&path).unwrap();
    let mut b = full[..HEADER_RECORD].to_vec();
    for _ in 0..2 {
        b.extend_from_slice(&148u32.to_le_bytes());
        b.extend_from_slice(&[0u8; 148]);
        b.extend_from_slice(&148u32.to_le_bytes());
    }
    b.extend_from_slice(&full[full.len() - TRAILER_RECORD..]);
    let bad = dir.path("bad.sph");
    std::fs::write(&bad, &b).unwrap();
    let e = sph::read(&bad).unwrap_err();
    assert_eq!(record_of(&e), 2);
    assert!(
        message_of(&e).contains("148") && message_of(&e).contains("140"),
        "{e}"
    );

    // A cooling header with 140-byte records.
    let mut b = full.clone();
    b[4 + 124..4 + 128].copy_from_slice(&1i32.to_le_bytes());
    std::fs::write(&bad, &b).unwrap();
    let e = sph::read(&bad).unwrap_err();
    assert_eq!(record_of(&e), 2);
    assert!(message_of(&e).contains("expected 156"), "{e}");
}

#[test]
fn sph_ntot_checks() {
    let dir = TempDir::new("ntot");
    let n = 3;
    let (path, _) = write_sample(&dir, n, false);
    let full = std::fs::read(&path).unwrap();
    let bad = dir.path("bad.sph");
    let read_with = |b: &[u8]| {
        std::fs::write(&bad, b).unwrap();
        sph::read(&bad).unwrap_err()
    };

    // Negative ntot.
    let mut b = full.clone();
    b[4..8].copy_from_slice(&(-5i32).to_le_bytes());
    let e = read_with(&b);
    assert_eq!(record_of(&e), 1);
    assert!(message_of(&e).contains("negative"), "{e}");

    // Huge ntot: no huge allocation; the final record is then read as a particle record.
    let mut b = full.clone();
    b[4..8].copy_from_slice(&i32::MAX.to_le_bytes());
    let e = read_with(&b);
    assert_eq!(record_of(&e), n + 2);

    // Mismatching final ntot.
    let mut b = full.clone();
    let at = full.len() - 8;
    b[at..at + 4].copy_from_slice(&4i32.to_le_bytes());
    let e = read_with(&b);
    assert_eq!(record_of(&e), n + 2);
    assert!(message_of(&e).contains("ntot = 4"), "{e}");

    // Missing final record.
    let e = read_with(&full[..full.len() - TRAILER_RECORD]);
    assert_eq!(record_of(&e), n + 2);

    // ntot smaller than the particle count: the next particle record is not a final record.
    let mut b = full.clone();
    b[4..8].copy_from_slice(&2i32.to_le_bytes());
    let e = read_with(&b);
    assert_eq!(record_of(&e), 4);

    // Trailing garbage after the final record.
    let mut b = full.clone();
    b.extend_from_slice(b"junk");
    let e = read_with(&b);
    assert_eq!(record_of(&e), n + 3);
    assert!(message_of(&e).contains("4 bytes"), "{e}");
}

#[test]
fn sph_never_panics_on_corrupt_bytes() {
    let dir = TempDir::new("fuzz");
    let (path, _) = write_sample(&dir, 3, true);
    let full = std::fs::read(&path).unwrap();
    let bad = dir.path("bad.sph");
    let mut rng = Rng(99);
    for trial in 0..400 {
        let mut b = full.clone();
        let flips = 1 + trial % 4;
        for _ in 0..flips {
            let at = (rng.next_u64() % b.len() as u64) as usize;
            b[at] ^= 1 << (rng.next_u64() % 8);
        }
        if trial % 7 == 0 {
            b.truncate((rng.next_u64() % b.len() as u64) as usize);
        }
        std::fs::write(&bad, &b).unwrap();
        // Either a clean read (a flipped value bit) or an error; never a panic.
        let _ = sph::read(&bad);
    }
    // Pure noise.
    for len in [1usize, 3, 4, 7, 100, 172, 1000] {
        let noise: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
        std::fs::write(&bad, &noise).unwrap();
        assert!(sph::read(&bad).is_err());
    }
}

#[test]
fn sph_write_rejects_inconsistent_lengths() {
    let dir = TempDir::new("wlen");
    let path = dir.path("out.sph");
    let mut snap = SphSnapshot {
        particles: Particles::zeroed(3),
        ..Default::default()
    };
    snap.cooling = Some(Cooling {
        ueq: vec![0.0; 3],
        tthermal: vec![0.0; 2],
    });
    assert!(matches!(
        sph::write(&path, &snap),
        Err(Error::LengthMismatch {
            what: "cooling.tthermal",
            found: 2,
            expected: 3
        })
    ));
    snap.cooling = None;
    snap.particles.density.pop();
    assert!(matches!(
        sph::write(&path, &snap),
        Err(Error::LengthMismatch {
            what: "density",
            ..
        })
    ));
    assert!(dir.entries().is_empty(), "{:?}", dir.entries());
}

#[test]
fn text_density_table_round_trip() {
    let dir = TempDir::new("txt");
    let mut p = sample_particles(300, 3);
    p.velocity_divergence[2] = 0.0; // not written; keep the sample finite
    for (i, c) in p.neighbour_count.iter_mut().enumerate() {
        *c = i as u32;
    }
    let path = dir.path("dens.txt");
    text::write_density_table(&path, &p).unwrap();
    let content = std::fs::read_to_string(&path).unwrap();
    let mut lines = content.lines();
    assert_eq!(lines.next(), Some("# x y z m h rho nn"));
    assert_eq!(lines.next().unwrap().split(' ').count(), 7);
    assert!(content.ends_with("299\n"));

    let t = text::read(&path).unwrap();
    assert!(t.has_h);
    assert_eq!(t.columns, ["x", "y", "z", "m", "h", "rho", "nn"]);
    let q = &t.particles;
    q.check_lengths().unwrap();
    assert_eq!(q.len(), p.len());
    for i in 0..p.len() {
        for k in 0..3 {
            assert_eq!(
                q.position[i][k].to_bits(),
                p.position[i][k].to_bits(),
                "particle {i} x{k}"
            );
        }
        assert_eq!(q.mass[i].to_bits(), p.mass[i].to_bits());
        assert_eq!(
            q.smoothing_length[i].to_bits(),
            p.smoothing_length[i].to_bits()
        );
        assert_eq!(q.density[i].to_bits(), p.density[i].to_bits());
    }
}

#[test]
fn text_writer_to_memory_uses_printf_g17() {
    let mut p = Particles::from_positions_masses(
        vec![[0.1, 1.0, 1e-5], [123456.0, 1e20, -2.5]],
        vec![1.0, 0.5],
    )
    .unwrap();
    p.smoothing_length = vec![0.25, 1e17];
    p.density = vec![1.0 / 3.0, 0.0];
    p.neighbour_count = vec![40, 7];
    let mut out = Vec::new();
    text::write_density_table_to(&mut out, &p).unwrap();
    assert_eq!(
        String::from_utf8(out).unwrap(),
        "# x y z m h rho nn\n\
         0.10000000000000001 1 1.0000000000000001e-05 1 0.25 0.33333333333333331 40\n\
         123456 1e+20 -2.5 0.5 1e+17 0 7\n"
    );
}

#[test]
fn text_reads_any_column_order_and_separators() {
    let dir = TempDir::new("order");
    let path = dir.path("t.csv");
    std::fs::write(
        &path,
        "\n# m, vx, z, label, y, x, u, vy, vz, rho\n# a second comment line is ignored\n\
         1.0, 0.5, 3, abc, 2, 1, 7.5, -1, 1e-3, 9 # trailing comment\n\
         \n\
         -2.0, 0, 6, def, 5, 4, 0, 0, 0, 1.0D+01\n",
    )
    .unwrap();
    let t = text::read(&path).unwrap();
    assert!(!t.has_h);
    let p = &t.particles;
    assert_eq!(p.len(), 2);
    assert_eq!(p.position, vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]);
    assert_eq!(
        p.mass,
        vec![1.0, -2.0],
        "m <= 0 is left to Particles::validate"
    );
    assert_eq!(p.velocity[0], [0.5, -1.0, 1e-3]);
    assert_eq!(p.internal_energy, vec![7.5, 0.0]);
    assert_eq!(p.density, vec![9.0, 10.0]);
    assert_eq!(p.smoothing_length, vec![0.0, 0.0]);

    let path = dir.path("t.txt");
    std::fs::write(&path, "#x y z m h\n0 0 0 1 0.5\n\t1  1\t1 1 0.5\r\n").unwrap();
    let t = text::read(&path).unwrap();
    assert!(t.has_h);
    assert_eq!(t.particles.smoothing_length, vec![0.5, 0.5]);
    assert_eq!(t.particles.position[1], [1.0, 1.0, 1.0]);
}

/// Writes `content` and returns the read error.
fn text_error(dir: &TempDir, content: &str) -> Error {
    let path = dir.path("bad.txt");
    std::fs::write(&path, content).unwrap();
    text::read(&path).unwrap_err()
}

fn parse_line(err: &Error) -> usize {
    match err {
        Error::Parse { line, .. } => *line,
        other => panic!("expected Error::Parse, got {other:?}"),
    }
}

#[test]
fn text_parse_errors() {
    let dir = TempDir::new("txterr");

    let missing = dir.path("missing.txt");
    assert!(matches!(text::read(&missing), Err(Error::Io { path, .. }) if path == missing));

    let e = text_error(&dir, "");
    assert!(
        matches!(&e, Error::File { message, .. } if message == "empty file"),
        "{e}"
    );
    let e = text_error(&dir, "# x y z m\n# nothing else\n\n");
    assert!(
        matches!(&e, Error::File { message, .. } if message.contains("no data lines")),
        "{e}"
    );
    let e = text_error(&dir, "\n\n  \n");
    assert!(
        matches!(&e, Error::File { message, .. } if message.contains("no header comment")),
        "{e}"
    );

    let e = text_error(&dir, "1 2 3 4\n# x y z m\n");
    assert_eq!(parse_line(&e), 1);
    assert!(message_of(&e).contains("before the header"), "{e}");

    let e = text_error(&dir, "\n# x y m h\n1 2 3 4\n");
    assert_eq!(parse_line(&e), 2);
    assert!(message_of(&e).contains("lacks column z"), "{e}");
    let e = text_error(&dir, "# rho h\n1 2\n");
    assert!(message_of(&e).contains("lacks columns x y z m"), "{e}");

    let e = text_error(&dir, "# x y z m x\n1 2 3 4 5\n");
    assert_eq!(parse_line(&e), 1);
    assert!(message_of(&e).contains("duplicate column name `x`"), "{e}");

    let e = text_error(&dir, "# x y z m\n1 2 3 4\n\n1 2 3\n");
    assert_eq!(parse_line(&e), 4);
    assert!(message_of(&e).contains("expected 4 fields, found 3"), "{e}");

    let e = text_error(&dir, "# x y z m\n1 2 3 4\n1 2 3 4 5\n");
    assert_eq!(parse_line(&e), 3);
    assert!(message_of(&e).contains("expected 4 fields, found 5"), "{e}");

    let e = text_error(&dir, "# x y z m\n1 2 3 4\n1 2 1.5e 4\n");
    assert_eq!(parse_line(&e), 3);
    assert!(message_of(&e).contains("`1.5e`"), "{e}");
    assert!(message_of(&e).contains("column z"), "{e}");

    let e = text_error(&dir, "# x y z m\n1 2 3 4\n1 2 3 nan\n");
    assert_eq!(parse_line(&e), 3);
    assert!(
        message_of(&e).contains("column m") && message_of(&e).contains("not finite"),
        "{e}"
    );

    let e = text_error(&dir, "# x y z m h\n1 2 3 4 inf\n");
    assert_eq!(parse_line(&e), 2);
    assert!(message_of(&e).contains("column h"), "{e}");

    let e = text_error(&dir, "# x,y,z,m\n1,,3,4\n");
    assert_eq!(parse_line(&e), 2);
    assert!(message_of(&e).contains("``"), "{e}");

    let path = dir.path("latin1.txt");
    std::fs::write(&path, b"# x y z m\n1 2 3 \xff\n").unwrap();
    assert_eq!(parse_line(&text::read(&path).unwrap_err()), 2);
}

/// Regression: `-o /dev/null` once replaced the machine's /dev/null with a regular file (rename
/// over a device). A named pipe stands in for the device here.
#[test]
fn atomic_write_writes_devices_and_pipes_in_place() {
    let dir = TempDir::new("fifo");
    let fifo = dir.path("pipe");
    let made = std::process::Command::new("mkfifo").arg(&fifo).status();
    if !matches!(made, Ok(s) if s.success()) {
        eprintln!("mkfifo not available; skipped");
        return;
    }
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read(&fifo).unwrap())
    };
    io::atomic_write(&fifo, |w| std::io::Write::write_all(w, b"through the pipe")).unwrap();
    assert_eq!(reader.join().unwrap(), b"through the pipe");
    use std::os::unix::fs::FileTypeExt;
    assert!(
        std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo(),
        "the pipe was replaced"
    );
    let leftovers: Vec<_> = std::fs::read_dir(dir.path("."))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty());
}

#[test]
fn atomic_write_replaces_only_on_success() {
    let dir = TempDir::new("atomic");
    let path = dir.path("out.txt");
    io::atomic_write(&path, |w| {
        use std::io::Write;
        w.write_all(b"first\n")
    })
    .unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "first\n");
    assert_eq!(dir.entries(), ["out.txt"]);

    let err = io::atomic_write(&path, |w| {
        use std::io::Write;
        w.write_all(b"partial")?;
        Err(std::io::Error::other("closure failed"))
    })
    .unwrap_err();
    match &err {
        Error::Io {
            path: p,
            error: source,
        } => {
            assert_eq!(p, &path);
            assert_eq!(source.to_string(), "closure failed");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(
        std::fs::read_to_string(&path).unwrap(),
        "first\n",
        "existing output untouched"
    );
    assert_eq!(dir.entries(), ["out.txt"], "no temporary file left");

    io::atomic_write(&path, |w| {
        use std::io::Write;
        w.write_all(b"second\n")
    })
    .unwrap();
    assert_eq!(std::fs::read_to_string(&path).unwrap(), "second\n");
    assert_eq!(dir.entries(), ["out.txt"]);

    let nowhere = dir.path("no/such/dir/out.sph");
    assert!(
        matches!(io::atomic_write(&nowhere, |_| Ok(())), Err(Error::Io { path, .. }) if path == nowhere)
    );
}

#[test]
fn writers_leave_no_temporary_files() {
    let dir = TempDir::new("wtmp");
    let (_, snap) = write_sample(&dir, 5, false);
    text::write_density_table(&dir.path("d.txt"), &snap.particles).unwrap();
    assert_eq!(dir.entries(), ["d.txt", "out0005.sph"]);
}

#[test]
fn read_input_dispatches_on_extension() {
    let dir = TempDir::new("input");
    assert_eq!(Format::from_path(Path::new("a/out0001.sph")), Format::Sph);
    assert_eq!(Format::from_path(Path::new("a/table.dat")), Format::Text);

    let (path, snap) = write_sample(&dir, 4, true);
    let input = io::read_input(&path).unwrap();
    assert!(input.has_h);
    assert_eq!(bits(&input.particles), bits(&snap.particles));
    let (header, cooling) = input.sph.unwrap();
    assert_eq!(header, snap.header);
    assert_eq!(cooling.unwrap().ueq, snap.cooling.unwrap().ueq);

    let path = dir.path("t.dat");
    std::fs::write(&path, "# x y z m\n0 0 0 1\n").unwrap();
    let input = io::read_input(&path).unwrap();
    assert!(!input.has_h);
    assert!(input.sph.is_none());
    assert_eq!(input.particles.mass, vec![1.0]);
}
