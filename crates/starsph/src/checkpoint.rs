//! Checkpoints of a run: `checkpoint.bin` in the output folder, everything the next step of a run
//! in one process needs so that the run resumed from it writes the same files, byte for byte, as
//! the run that was not interrupted (docs/FORMATS.md §6).
//!
//! A step of the kick-drift-kick leapfrog starts from a synchronised state: positions, velocities
//! and internal energies at t, with the accelerations, du/dt and signal speeds of the rates
//! evaluated at the end of the previous step (the values predicted inside a step are formed from
//! these and live only within it). A checkpoint therefore holds every particle column, the time
//! and the step counter, the signal speeds and pressures of the last rate evaluation, the entropy
//! of a relaxation, the floor counter and its exact sum ([`ExactSum`]), and what the time loop
//! carries: the snapshot counter, the next output time, the totals of the first state, the
//! lengths of the tables written so far (`energy.csv`, `bound.csv`, `remnants.csv`), the text of
//! `events.csv` and the state of the [`RemnantTracker`]. The run's parameters are kept in a
//! canonical form ([`canonical_parameters`]) so that a checkpoint of another run is recognised
//! and the first differing parameter named ([`first_difference`]).
//!
//! [`write()`] goes through [`crate::io::atomic_write`]: a checkpoint is replaced whole or not at
//! all. [`read()`] checks the magic, the version, every length against the bytes left in the file
//! (so that no length makes it allocate more than the file holds) and the FNV-1a checksum at the
//! end; every failure is an [`Error::File`] naming the file and what is wrong.

use crate::error::{Error, Result};
use crate::exact_sum::ExactSum;
use crate::math::Vec3;
use crate::params::RunParameters;
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use crate::remnants::{MinimumDetector, PairTrack, Periastron, RemnantTracker};
use std::borrow::Cow;
use std::io::{BufReader, Read, Write};
use std::path::Path;

/// The name of the checkpoint in a run's output folder.
pub const CHECKPOINT_NAME: &str = "checkpoint.bin";

/// The first eight bytes of a checkpoint.
pub const MAGIC: [u8; 8] = *b"SSPHCKPT";

/// The version of the layout that [`write()`] writes and [`read()`] reads.
pub const VERSION: u32 = 2;

/// A run's state between two steps (see the module docs). Borrowed where it is written, owned
/// where it is read.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint<'a> {
    /// The run's parameters in canonical form ([`canonical_parameters`]).
    pub parameters: Cow<'a, str>,
    /// Steps taken.
    pub step: u64,
    /// Time.
    pub time: f64,
    /// Snapshots written (the next one's index).
    pub snapshots: u64,
    /// The time of the next output.
    pub next_output: f64,
    /// The totals of the first state: t, kinetic, internal and potential energy, the three
    /// components of the momentum and of the angular momentum.
    pub first: [f64; 10],
    /// Kicks floored at u = 0 so far.
    pub floored: u64,
    /// The exact sum of the energy the floor has created.
    pub floor_sum: ExactSum,
    /// Every particle column.
    pub particles: Cow<'a, Particles>,
    /// Each particle's largest signal speed of the last rate evaluation.
    pub signal_speed: Cow<'a, [f64]>,
    /// Each particle's pressure of the last rate evaluation.
    pub pressure: Cow<'a, [f64]>,
    /// Each particle's entropy while relaxing (empty otherwise).
    pub entropy: Cow<'a, [f64]>,
    /// The append-only tables of the output folder and their lengths in bytes at the checkpoint.
    pub tables: Vec<(String, u64)>,
    /// The text of `events.csv` at the checkpoint (self-gravitating runs).
    pub events: Option<String>,
    /// The state of the remnant tracker (self-gravitating runs).
    pub tracker: Option<Cow<'a, RemnantTracker>>,
    /// Every point-mass column (none in a checkpoint of version 1).
    pub point_masses: Cow<'a, PointMasses>,
    /// The exact sum of the energy accretion has taken out so far.
    pub accreted_sum: ExactSum,
}

/// The parameters of `params` as a checkpoint keeps them: their pretty-printed form, every
/// default filled in, with `run.checkpoint_interval` set to 0 (it does not change the run).
pub fn canonical_parameters(params: &RunParameters) -> String {
    let mut p = params.clone();
    p.run.checkpoint_interval = 0.0;
    format!("{p:#?}")
}

/// The first difference between two canonical parameter texts `then` (the checkpoint's) and
/// `now`: the parameter's dotted name and, for a plain value, both values; `None` when the texts
/// are equal.
pub fn first_difference(then: &str, now: &str) -> Option<String> {
    let (a, b): (Vec<&str>, Vec<&str>) = (then.lines().collect(), now.lines().collect());
    let i = (0..a.len().max(b.len())).find(|&i| a.get(i) != b.get(i))?;
    let line = a.get(i).or(b.get(i)).copied().unwrap_or("");
    let indent = |l: &str| l.len() - l.trim_start().len();
    let name = |l: &str| {
        let t = l.trim_start();
        t.split_once(": ")
            .filter(|(n, _)| {
                !n.is_empty() && n.bytes().all(|c| c.is_ascii_alphanumeric() || c == b'_')
            })
            .map(|(n, v)| (n.to_string(), v.trim_end_matches(',').to_string()))
    };
    let mut path: Vec<(usize, String)> = Vec::new();
    for l in a[..i].iter().chain(std::iter::once(&line)) {
        let d = indent(l);
        while path.last().is_some_and(|(e, _)| *e >= d) {
            path.pop();
        }
        if let Some((n, _)) = name(l) {
            path.push((d, n));
        }
    }
    let key = path
        .iter()
        .map(|(_, n)| n.as_str())
        .collect::<Vec<_>>()
        .join(".");
    if key.is_empty() {
        return Some("the parameters differ".into());
    }
    let plain = |l: Option<&&str>| {
        l.and_then(|l| name(l))
            .map(|(_, v)| v)
            .filter(|v| !v.ends_with('{') && !v.ends_with('(') && !v.ends_with('['))
    };
    Some(match (plain(a.get(i)), plain(b.get(i))) {
        (Some(x), Some(y)) if name(line).is_some() => {
            format!("first difference: {key} = {x} in the checkpoint, {y} now")
        }
        _ => format!("first difference: {key}"),
    })
}

/// FNV-1a, 64 bits (Fowler, Noll, Vo): the checksum of a checkpoint.
#[derive(Clone, Copy, Debug)]
pub struct Fnv64(u64);

impl Default for Fnv64 {
    fn default() -> Self {
        Fnv64(0xcbf2_9ce4_8422_2325)
    }
}

impl Fnv64 {
    /// Takes `bytes`.
    pub fn update(&mut self, bytes: &[u8]) {
        let mut h = self.0;
        for &b in bytes {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        self.0 = h;
    }

    /// The hash of the bytes taken so far.
    pub fn value(&self) -> u64 {
        self.0
    }
}

/// Element types of a column.
const F64: u8 = 1;
const VEC3: u8 = 2;
const I32: u8 = 3;
const U32: u8 = 4;
const U64: u8 = 5;

/// Values per chunk when a column is written or read.
const CHUNK: usize = 8192;

/// Little-endian writer with the running checksum.
struct Encoder<'w, W: Write> {
    w: &'w mut W,
    hash: Fnv64,
    buf: Vec<u8>,
}

impl<W: Write> Encoder<'_, W> {
    fn bytes(&mut self, b: &[u8]) -> std::io::Result<()> {
        self.hash.update(b);
        self.w.write_all(b)
    }
    fn u8(&mut self, v: u8) -> std::io::Result<()> {
        self.bytes(&[v])
    }
    fn u32(&mut self, v: u32) -> std::io::Result<()> {
        self.bytes(&v.to_le_bytes())
    }
    fn u64(&mut self, v: u64) -> std::io::Result<()> {
        self.bytes(&v.to_le_bytes())
    }
    fn len(&mut self, v: usize) -> std::io::Result<()> {
        self.u64(v as u64)
    }
    fn f64(&mut self, v: f64) -> std::io::Result<()> {
        self.bytes(&v.to_le_bytes())
    }
    fn str(&mut self, s: &str) -> std::io::Result<()> {
        self.len(s.len())?;
        self.bytes(s.as_bytes())
    }
    fn option<T>(
        &mut self,
        v: Option<T>,
        f: impl FnOnce(&mut Self, T) -> std::io::Result<()>,
    ) -> std::io::Result<()> {
        match v {
            None => self.u8(0),
            Some(x) => {
                self.u8(1)?;
                f(self, x)
            }
        }
    }
    /// A column: its name, element type, count and values.
    fn column<T: Copy>(
        &mut self,
        name: &str,
        kind: u8,
        values: &[T],
        put: impl Fn(&mut Vec<u8>, T),
    ) -> std::io::Result<()> {
        self.str(name)?;
        self.u8(kind)?;
        self.len(values.len())?;
        let mut buf = std::mem::take(&mut self.buf);
        for chunk in values.chunks(CHUNK) {
            buf.clear();
            for &v in chunk {
                put(&mut buf, v);
            }
            self.bytes(&buf)?;
        }
        self.buf = buf;
        Ok(())
    }
    fn f64s(&mut self, name: &str, v: &[f64]) -> std::io::Result<()> {
        self.column(name, F64, v, |b, x| b.extend_from_slice(&x.to_le_bytes()))
    }
}

/// Writes `c` to `path` atomically ([`crate::io::atomic_write`]; layout in docs/FORMATS.md §6).
///
/// # Errors
/// [`Error::Io`] naming `path`.
pub fn write(path: &Path, c: &Checkpoint<'_>) -> Result<()> {
    crate::io::atomic_write(path, |w| {
        let mut e = Encoder {
            w,
            hash: Fnv64::default(),
            buf: Vec::new(),
        };
        e.bytes(&MAGIC)?;
        e.u32(VERSION)?;
        e.u32(0)?;
        e.str(&c.parameters)?;
        e.u64(c.step)?;
        e.f64(c.time)?;
        e.u64(c.snapshots)?;
        e.f64(c.next_output)?;
        for &v in &c.first {
            e.f64(v)?;
        }
        e.u64(c.floored)?;
        let words = c.floor_sum.to_words();
        e.len(words.len())?;
        for w in words {
            e.u64(w)?;
        }
        let p = &*c.particles;
        e.len(p.len())?;
        let vec3 = |b: &mut Vec<u8>, x: Vec3| {
            for v in x {
                b.extend_from_slice(&v.to_le_bytes());
            }
        };
        e.column("position", VEC3, &p.position, vec3)?;
        e.column("velocity", VEC3, &p.velocity, vec3)?;
        e.column("acceleration", VEC3, &p.acceleration, vec3)?;
        e.f64s("mass", &p.mass)?;
        e.f64s("smoothing_length", &p.smoothing_length)?;
        e.f64s("density", &p.density)?;
        e.f64s("internal_energy", &p.internal_energy)?;
        e.f64s("internal_energy_rate", &p.internal_energy_rate)?;
        e.f64s("potential", &p.potential)?;
        e.f64s("mean_molecular_weight", &p.mean_molecular_weight)?;
        e.column("star", I32, &p.star, |b, x| {
            b.extend_from_slice(&x.to_le_bytes())
        })?;
        e.f64s("velocity_divergence", &p.velocity_divergence)?;
        e.column("neighbour_count", U32, &p.neighbour_count, |b, x| {
            b.extend_from_slice(&x.to_le_bytes())
        })?;
        e.f64s("signal_speed", &c.signal_speed)?;
        e.f64s("pressure", &c.pressure)?;
        e.f64s("entropy", &c.entropy)?;
        let pm = &*c.point_masses;
        e.len(pm.len())?;
        e.column("pm_position", VEC3, &pm.position, vec3)?;
        e.column("pm_velocity", VEC3, &pm.velocity, vec3)?;
        e.column("pm_acceleration", VEC3, &pm.acceleration, vec3)?;
        e.f64s("pm_mass", &pm.mass)?;
        e.f64s("pm_softening", &pm.softening)?;
        e.f64s("pm_accretion_radius", &pm.accretion_radius)?;
        e.f64s("pm_potential", &pm.potential)?;
        e.column("pm_star", I32, &pm.star, |b, x| {
            b.extend_from_slice(&x.to_le_bytes())
        })?;
        e.f64s("pm_accreted_mass", &pm.accreted_mass)?;
        e.column("pm_accreted_count", U64, &pm.accreted_count, |b, x| {
            b.extend_from_slice(&x.to_le_bytes())
        })?;
        e.column("pm_spin", VEC3, &pm.spin, vec3)?;
        let words = c.accreted_sum.to_words();
        e.len(words.len())?;
        for w in words {
            e.u64(w)?;
        }
        e.len(c.tables.len())?;
        for (name, length) in &c.tables {
            e.str(name)?;
            e.u64(*length)?;
        }
        e.option(c.events.as_deref(), |e, s| e.str(s))?;
        e.option(c.tracker.as_deref(), encode_tracker)?;
        let sum = e.hash.value();
        e.w.write_all(&sum.to_le_bytes())
    })
}

fn encode_tracker<W: Write>(e: &mut Encoder<'_, W>, t: &RemnantTracker) -> std::io::Result<()> {
    e.f64(t.gravitational_constant)?;
    e.len(t.particles)?;
    e.len(t.stars.len())?;
    for (id, members, mass) in &t.stars {
        e.bytes(&id.to_le_bytes())?;
        e.f64(*mass)?;
        e.column("members", U32, members, |b, i| {
            b.extend_from_slice(&(i as u32).to_le_bytes())
        })?;
    }
    e.len(t.pairs.len())?;
    for q in &t.pairs {
        e.len(q.a)?;
        e.len(q.b)?;
        let pair = |e: &mut Encoder<'_, W>, (x, y): (f64, f64)| {
            e.f64(x)?;
            e.f64(y)
        };
        e.option(q.below_since, pair)?;
        e.option(q.merger, pair)?;
        e.option(q.detector.state, |e, (seeking, t, x)| {
            e.u8(u8::from(seeking))?;
            e.f64(t)?;
            e.f64(x)
        })?;
        e.len(q.periastra.len())?;
        for p in &q.periastra {
            e.f64(p.time)?;
            e.f64(p.separation)?;
        }
        e.f64(q.separation)?;
    }
    e.option(t.last_time, |e, x| e.f64(x))
}

/// Little-endian reader of a checkpoint file with the running checksum; every read is checked
/// against the bytes left.
struct Decoder<'p> {
    r: BufReader<std::fs::File>,
    path: &'p Path,
    left: u64,
    hash: Fnv64,
    buf: Vec<u8>,
}

impl Decoder<'_> {
    fn bad(&self, message: impl Into<String>) -> Error {
        Error::File {
            path: self.path.to_path_buf(),
            message: format!("not a usable checkpoint: {}", message.into()),
        }
    }
    /// Reads `n` bytes of `what` into the buffer.
    fn take(&mut self, n: u64, what: &str) -> Result<&[u8]> {
        if n > self.left {
            return Err(self.bad(format!(
                "{what} needs {n} bytes, but only {} are left (the file is truncated or corrupt)",
                self.left
            )));
        }
        self.buf.resize(n as usize, 0);
        self.r
            .read_exact(&mut self.buf)
            .map_err(|e| Error::io(self.path, e))?;
        self.left -= n;
        self.hash.update(&self.buf);
        Ok(&self.buf)
    }
    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N]> {
        let b = self.take(N as u64, what)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        Ok(a)
    }
    fn u8(&mut self, what: &str) -> Result<u8> {
        Ok(self.array::<1>(what)?[0])
    }
    fn u32(&mut self, what: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    fn u64(&mut self, what: &str) -> Result<u64> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    fn f64(&mut self, what: &str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }
    fn flag(&mut self, what: &str) -> Result<bool> {
        match self.u8(what)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(self.bad(format!("{what}: flag {v}, not 0 or 1"))),
        }
    }
    /// A count of items of `size` bytes each, which must fit in the bytes left.
    fn count(&mut self, what: &str, size: u64) -> Result<usize> {
        let n = self.u64(what)?;
        if n.checked_mul(size).is_none_or(|b| b > self.left) {
            return Err(self.bad(format!(
                "{what}: {n} entries of {size} bytes do not fit in the {} bytes left (the file \
                 is truncated or corrupt)",
                self.left
            )));
        }
        usize::try_from(n).map_err(|_| self.bad(format!("{what}: {n} entries")))
    }
    fn str(&mut self, what: &str) -> Result<String> {
        let n = self.count(what, 1)?;
        let b = self.take(n as u64, what)?.to_vec();
        String::from_utf8(b).map_err(|_| self.bad(format!("{what} is not UTF-8")))
    }
    /// A column named `name` of element type `kind` (`size` bytes each) and `expected` entries.
    fn column<T>(
        &mut self,
        name: &str,
        kind: u8,
        size: usize,
        expected: Option<usize>,
        get: impl Fn(&[u8]) -> T,
    ) -> Result<Vec<T>> {
        let found = self.str("a column name")?;
        if found != name {
            return Err(self.bad(format!("column {found:?} where {name:?} belongs")));
        }
        let k = self.u8(name)?;
        if k != kind {
            return Err(self.bad(format!("column {name}: element type {k}, expected {kind}")));
        }
        let n = self.count(name, size as u64)?;
        if let Some(e) = expected.filter(|&e| e != n) {
            return Err(self.bad(format!("column {name}: {n} entries, expected {e}")));
        }
        let mut out = Vec::with_capacity(n);
        let mut done = 0;
        while done < n {
            let m = (n - done).min(CHUNK);
            let b = self.take((m * size) as u64, name)?;
            out.extend(b.chunks_exact(size).map(&get));
            done += m;
        }
        Ok(out)
    }
    fn f64s(&mut self, name: &str, expected: Option<usize>) -> Result<Vec<f64>> {
        self.column(name, F64, 8, expected, f64_at)
    }
    fn option<T>(
        &mut self,
        what: &str,
        f: impl FnOnce(&mut Self) -> Result<T>,
    ) -> Result<Option<T>> {
        if self.flag(what)? {
            f(self).map(Some)
        } else {
            Ok(None)
        }
    }
}

fn f64_at(b: &[u8]) -> f64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    f64::from_le_bytes(a)
}

/// Reads the checkpoint `path` (docs/FORMATS.md §6).
///
/// # Errors
/// [`Error::Io`] when it cannot be read; [`Error::File`] naming `path` and what is wrong when it is
/// not a checkpoint, has another version, is truncated, holds an inconsistent length or an
/// invalid value, has bytes after its checksum, or fails its checksum.
pub fn read(path: &Path) -> Result<Checkpoint<'static>> {
    let file = std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let size = file.metadata().map_err(|e| Error::io(path, e))?.len();
    let mut d = Decoder {
        r: BufReader::with_capacity(1 << 20, file),
        path,
        left: size,
        hash: Fnv64::default(),
        buf: Vec::new(),
    };
    if size < MAGIC.len() as u64 || d.array::<8>("the magic")? != MAGIC {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: format!(
                "not a StarSPH checkpoint (it does not start with {:?})",
                String::from_utf8_lossy(&MAGIC)
            ),
        });
    }
    let version = d.u32("the version")?;
    if version != VERSION && version != 1 {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: format!(
                "checkpoint format version {version}; this program reads versions 1 and {VERSION}"
            ),
        });
    }
    let _reserved = d.u32("the reserved word")?;
    let parameters = d.str("the parameters")?;
    let step = d.u64("the step")?;
    let time = d.f64("the time")?;
    let snapshots = d.u64("the snapshot count")?;
    let next_output = d.f64("the next output time")?;
    let mut first = [0.0; 10];
    for v in &mut first {
        *v = d.f64("the first totals")?;
    }
    let floored = d.u64("the floor count")?;
    let nw = d.count("the floor sum", 8)?;
    let words = (0..nw)
        .map(|_| d.u64("the floor sum"))
        .collect::<Result<Vec<u64>>>()?;
    let floor_sum =
        ExactSum::from_words(&words).map_err(|e| d.bad(format!("the floor sum: {e}")))?;
    let n = d.count("the particle count", 1)?;
    let vec3 = |b: &[u8]| [f64_at(b), f64_at(&b[8..]), f64_at(&b[16..])];
    let all = Some(n);
    let particles = Particles {
        position: d.column("position", VEC3, 24, all, vec3)?,
        velocity: d.column("velocity", VEC3, 24, all, vec3)?,
        acceleration: d.column("acceleration", VEC3, 24, all, vec3)?,
        mass: d.f64s("mass", all)?,
        smoothing_length: d.f64s("smoothing_length", all)?,
        density: d.f64s("density", all)?,
        internal_energy: d.f64s("internal_energy", all)?,
        internal_energy_rate: d.f64s("internal_energy_rate", all)?,
        potential: d.f64s("potential", all)?,
        mean_molecular_weight: d.f64s("mean_molecular_weight", all)?,
        star: d.column("star", I32, 4, all, |b| {
            i32::from_le_bytes([b[0], b[1], b[2], b[3]])
        })?,
        velocity_divergence: d.f64s("velocity_divergence", all)?,
        neighbour_count: d.column("neighbour_count", U32, 4, all, |b| {
            u32::from_le_bytes([b[0], b[1], b[2], b[3]])
        })?,
    };
    let signal_speed = d.f64s("signal_speed", all)?;
    let pressure = d.f64s("pressure", all)?;
    let entropy = d.f64s("entropy", None)?;
    if !(entropy.is_empty() || entropy.len() == n) {
        return Err(d.bad(format!(
            "column entropy: {} entries, expected 0 or {n}",
            entropy.len()
        )));
    }
    let (point_masses, accreted_sum) = if version >= 2 {
        let m = d.count("the point-mass count", 1)?;
        let all = Some(m);
        let pm = PointMasses {
            position: d.column("pm_position", VEC3, 24, all, vec3)?,
            velocity: d.column("pm_velocity", VEC3, 24, all, vec3)?,
            acceleration: d.column("pm_acceleration", VEC3, 24, all, vec3)?,
            mass: d.f64s("pm_mass", all)?,
            softening: d.f64s("pm_softening", all)?,
            accretion_radius: d.f64s("pm_accretion_radius", all)?,
            potential: d.f64s("pm_potential", all)?,
            star: d.column("pm_star", I32, 4, all, |b| {
                i32::from_le_bytes([b[0], b[1], b[2], b[3]])
            })?,
            accreted_mass: d.f64s("pm_accreted_mass", all)?,
            accreted_count: d.column("pm_accreted_count", U64, 8, all, |b| {
                let mut a = [0u8; 8];
                a.copy_from_slice(&b[..8]);
                u64::from_le_bytes(a)
            })?,
            spin: d.column("pm_spin", VEC3, 24, all, vec3)?,
        };
        let nw = d.count("the accreted energy sum", 8)?;
        let words = (0..nw)
            .map(|_| d.u64("the accreted energy sum"))
            .collect::<Result<Vec<u64>>>()?;
        let sum = ExactSum::from_words(&words)
            .map_err(|e| d.bad(format!("the accreted energy sum: {e}")))?;
        (pm, sum)
    } else {
        (PointMasses::new(), ExactSum::new())
    };
    let nt = d.count("the tables", 9)?;
    let mut tables = Vec::with_capacity(nt);
    for _ in 0..nt {
        let name = d.str("a table name")?;
        tables.push((name, d.u64("a table length")?));
    }
    let events = d.option("the events", |d| d.str("the events"))?;
    let tracker = d.option("the remnant tracker", |d| decode_tracker(d, n))?;
    let expected = d.hash.value();
    let found = d.u64("the checksum")?;
    if d.left != 0 {
        return Err(d.bad(format!("{} bytes after the checksum", d.left)));
    }
    if found != expected {
        return Err(d.bad(format!(
            "checksum {found:#018x}, but the contents give {expected:#018x} (the file is corrupt)"
        )));
    }
    Ok(Checkpoint {
        parameters: Cow::Owned(parameters),
        step,
        time,
        snapshots,
        next_output,
        first,
        floored,
        floor_sum,
        particles: Cow::Owned(particles),
        signal_speed: Cow::Owned(signal_speed),
        pressure: Cow::Owned(pressure),
        entropy: Cow::Owned(entropy),
        tables,
        events,
        tracker: tracker.map(Cow::Owned),
        point_masses: Cow::Owned(point_masses),
        accreted_sum,
    })
}

fn decode_tracker(d: &mut Decoder<'_>, n: usize) -> Result<RemnantTracker> {
    let gravitational_constant = d.f64("the tracker's G")?;
    let particles = d.count("the tracker's particles", 0)?;
    if particles != n {
        return Err(d.bad(format!(
            "the remnant tracker follows {particles} particles, the checkpoint holds {n}"
        )));
    }
    let ns = d.count("the tracker's stars", 16)?;
    let mut stars = Vec::with_capacity(ns);
    for _ in 0..ns {
        let id = i32::from_le_bytes(d.array("a star id")?);
        let mass = d.f64("a star's mass")?;
        let members: Vec<usize> = d.column("members", U32, 4, None, |b| {
            u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize
        })?;
        if let Some(&i) = members.iter().find(|&&i| i >= n) {
            return Err(d.bad(format!("star {id}: core particle {i} of {n}")));
        }
        stars.push((id, members, mass));
    }
    let np = d.count("the tracker's pairs", 16)?;
    let mut pairs = Vec::with_capacity(np);
    for _ in 0..np {
        let a = d.count("a pair's first star", 0)?;
        let b = d.count("a pair's second star", 0)?;
        if !(a < b && b < ns) {
            return Err(d.bad(format!("a pair of stars {a} and {b} of {ns}")));
        }
        let two = |d: &mut Decoder<'_>| Ok((d.f64("a pair's time")?, d.f64("a separation")?));
        let below_since = d.option("a pair's state", two)?;
        let merger = d.option("a pair's merger", two)?;
        let state = d.option("a pair's detector", |d| {
            Ok((d.flag("a detector")?, d.f64("a time")?, d.f64("a value")?))
        })?;
        let count = d.count("a pair's periastra", 16)?;
        let mut periastra = Vec::with_capacity(count);
        for _ in 0..count {
            periastra.push(Periastron {
                time: d.f64("a periastron")?,
                separation: d.f64("a periastron")?,
            });
        }
        pairs.push(PairTrack {
            a,
            b,
            below_since,
            merger,
            detector: MinimumDetector { state },
            periastra,
            separation: d.f64("a pair's separation")?,
        });
    }
    let last_time = d.option("the tracker's last time", |d| d.f64("a time"))?;
    Ok(RemnantTracker {
        gravitational_constant,
        particles,
        stars,
        pairs,
        last_time,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scratch folder for one test.
    fn scratch(name: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("starsph-checkpoint-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// Two stars of `n` particles each with every column set to distinct values.
    fn particles(n: usize) -> Particles {
        let mut p = Particles::zeroed(2 * n);
        for i in 0..2 * n {
            let f = i as f64;
            p.position[i] = [f.sin(), f.cos(), 0.1 * f];
            p.velocity[i] = [0.5 * f, -f, 1e-300 * f];
            p.acceleration[i] = [f64::MAX / (f + 1.0), -0.0, f.sqrt()];
            p.mass[i] = 1.0 + f;
            p.smoothing_length[i] = 0.3 + 0.01 * f;
            p.density[i] = 10.0 - 0.1 * f;
            p.internal_energy[i] = 2.0 * f;
            p.internal_energy_rate[i] = -f;
            p.potential[i] = -1.0 / (1.0 + f);
            p.mean_molecular_weight[i] = 0.6;
            p.star[i] = if i < n { 1 } else { 2 };
            p.velocity_divergence[i] = 0.25 * f;
            p.neighbour_count[i] = 30 + i as u32;
        }
        p
    }

    fn example(p: &Particles) -> Checkpoint<'_> {
        let mut tracker = RemnantTracker::new(p, 1.0).unwrap();
        tracker.observe(p, 0.5).unwrap();
        let mut floor_sum = ExactSum::new();
        floor_sum.add(1e-3);
        floor_sum.add(2.5e10);
        Checkpoint {
            parameters: Cow::Borrowed(
                "RunParameters {\n    run: RunSection {\n        end_time: 1.0,\n    },\n}",
            ),
            step: 17,
            time: 0.5,
            snapshots: 3,
            next_output: 0.6,
            first: [0.0, 1.0, 2.0, -3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0],
            floored: 2,
            floor_sum,
            particles: Cow::Borrowed(p),
            signal_speed: Cow::Owned((0..p.len()).map(|i| i as f64).collect()),
            pressure: Cow::Owned((0..p.len()).map(|i| 3.0 * i as f64).collect()),
            entropy: Cow::Owned(vec![0.5; p.len()]),
            tables: vec![("energy.csv".into(), 1234), ("bound.csv".into(), 56)],
            events: Some("event,t,star_a,star_b,separation\n".into()),
            tracker: Some(Cow::Owned(tracker)),
            point_masses: Cow::Owned({
                let mut pm = PointMasses::new();
                pm.push([1.0, 2.0, 3.0], [-0.1, 0.2, 0.0], 1.4, 0.05);
                pm.push([-1.0, 0.5, 0.0], [0.0, -0.3, 0.1], 0.6, 0.02);
                pm.accretion_radius[1] = 0.1;
                pm.accreted_mass[1] = 0.01;
                pm.accreted_count[1] = 3;
                pm.spin[1] = [1e-3, -2e-3, 5e-4];
                pm.potential[0] = -2.5;
                pm.star[0] = 1;
                pm
            }),
            accreted_sum: {
                let mut s = ExactSum::new();
                s.add(0.125);
                s
            },
        }
    }

    #[test]
    fn a_checkpoint_reads_back_as_it_was_written() {
        let dir = scratch("round-trip");
        let p = particles(20);
        let c = example(&p);
        let path = dir.join(CHECKPOINT_NAME);
        write(&path, &c).unwrap();
        let back = read(&path).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.floor_sum.value(), c.floor_sum.value());
        // The same bytes when written again, and no temporary file left.
        let first = std::fs::read(&path).unwrap();
        write(&path, &back).unwrap();
        assert_eq!(std::fs::read(&path).unwrap(), first);
        let names: Vec<_> = std::fs::read_dir(&dir).unwrap().collect();
        assert_eq!(names.len(), 1);
        // Without a tracker and events, and with no entropy.
        let mut plain = example(&p);
        plain.tracker = None;
        plain.events = None;
        plain.entropy = Cow::Owned(Vec::new());
        write(&path, &plain).unwrap();
        assert_eq!(read(&path).unwrap(), plain);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// The error of reading `path`: an [`Error::File`] naming it; its message.
    fn refused(path: &Path) -> String {
        match read(path) {
            Err(Error::File { path: p, message }) => {
                assert_eq!(p, path);
                message
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn every_flipped_byte_and_every_truncation_is_refused() {
        let dir = scratch("corrupt");
        let p = particles(3);
        let good = dir.join("good.bin");
        write(&good, &example(&p)).unwrap();
        let bytes = std::fs::read(&good).unwrap();
        let bad = dir.join(CHECKPOINT_NAME);
        for k in 0..bytes.len() {
            let mut b = bytes.clone();
            b[k] ^= 1 << (k % 8);
            std::fs::write(&bad, &b).unwrap();
            let m = refused(&bad);
            assert!(!m.is_empty());
        }
        for len in 0..bytes.len() {
            std::fs::write(&bad, &bytes[..len]).unwrap();
            refused(&bad);
        }
        std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
        assert!(refused(&bad).contains("truncated"));
        let mut b = bytes.clone();
        b.push(0);
        std::fs::write(&bad, &b).unwrap();
        refused(&bad);
        let mut b = bytes.clone();
        let k = b.len() - 100;
        b[k] ^= 0x40;
        std::fs::write(&bad, &b).unwrap();
        assert!(refused(&bad).contains("corrupt"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn another_magic_version_or_a_huge_length_is_named() {
        let dir = scratch("header");
        let path = dir.join(CHECKPOINT_NAME);
        std::fs::write(&path, b"# x y z m\n1 2 3 4\n").unwrap();
        assert!(refused(&path).contains("not a StarSPH checkpoint"));
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&7u32.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        std::fs::write(&path, &b).unwrap();
        assert!(refused(&path).contains("version 7"), "{}", refused(&path));
        // A parameter text of 2⁶⁴ − 1 bytes: refused before anything is allocated.
        let mut b = MAGIC.to_vec();
        b.extend_from_slice(&VERSION.to_le_bytes());
        b.extend_from_slice(&0u32.to_le_bytes());
        b.extend_from_slice(&u64::MAX.to_le_bytes());
        b.extend_from_slice(&[0; 64]);
        std::fs::write(&path, &b).unwrap();
        let m = refused(&path);
        assert!(
            m.contains("the parameters") && m.contains("do not fit"),
            "{m}"
        );
        match read(&dir.join("missing.bin")) {
            Err(Error::Io { path, .. }) => assert!(path.ends_with("missing.bin")),
            other => panic!("{other:?}"),
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    const PARAMS: &str = r#"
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

    fn canonical(text: &str) -> String {
        canonical_parameters(&RunParameters::from_toml(text, Path::new("p.toml")).unwrap())
    }

    #[test]
    fn the_first_differing_parameter_is_named() {
        let base = canonical(PARAMS);
        assert_eq!(first_difference(&base, &base), None);
        // Defaults written out, comments and the checkpoint interval are the same run.
        let same = PARAMS
            .replace(
                "output_interval = 0.01",
                "output_interval = 0.01 # often\ncourant = 0.3\ncheckpoint_interval = 5",
            )
            .replace("[sph]", "# resolution\n[sph]");
        assert_eq!(first_difference(&base, &canonical(&same)), None);
        for (from, to, expected) in [
            (
                "end_time = 0.02",
                "end_time = 0.03",
                "first difference: run.end_time = 0.02 in the checkpoint, 0.03 now",
            ),
            (
                "particles = 500",
                "particles = 600",
                "first difference: initial.particles = 500 in the checkpoint, 600 now",
            ),
            (
                "hi = [1.0, 1.0, 1.0]",
                "hi = [1.0, 2.0, 1.0]",
                "first difference: boundary.hi",
            ),
            (
                "kind = \"ideal\"\ngamma = 1.4",
                "kind = \"isothermal\"\nsound_speed = 1.0",
                "first difference: eos",
            ),
        ] {
            let other = canonical(&PARAMS.replace(from, to));
            assert_eq!(
                first_difference(&base, &other).as_deref(),
                Some(expected),
                "{to}"
            );
        }
        let relaxed = canonical(&format!("{PARAMS}\n[relaxation]\ndamping_time = 1.0\n"));
        let d = first_difference(&base, &relaxed).unwrap();
        assert!(d.starts_with("first difference: relaxation"), "{d}");
        assert_eq!(
            first_difference("A {\n", "B {\n").as_deref(),
            Some("the parameters differ")
        );
    }

    #[test]
    fn fnv_1a_has_its_published_values() {
        let hash = |s: &[u8]| {
            let mut h = Fnv64::default();
            h.update(s);
            h.value()
        };
        assert_eq!(hash(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(hash(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(hash(b"foobar"), 0x8594_4171_f739_67e8);
    }
}
