//! StarSmasher snapshots `out*.sph` (layout in `docs/FORMATS.md` §1), also read by SPLASH as
//! format `starsmasher`.
//!
//! The file is Fortran *sequential unformatted*, little-endian: every record is
//! `[u32 length][payload][u32 length]`. Record 1 is the 164-byte header ([`SphHeader`]), records
//! 2 … ntot+1 hold one particle each (140 bytes, 156 when `ncooling ≠ 0`), and the last record
//! repeats `ntot` as an `i32` so that a reader can detect truncation.
//!
//! Particle record fields and where they go in [`Particles`]:
//!
//! | record | bytes | [`Particles`] field |
//! |---|---|---|
//! | `x, y, z` | 3 × f64 | `position` |
//! | `am` | f64 | `mass` |
//! | `hp` | f64 | `smoothing_length` |
//! | `rho` | f64 | `density` |
//! | `vx, vy, vz` | 3 × f64 | `velocity` |
//! | `vxdot, vydot, vzdot` | 3 × f64 | `acceleration` |
//! | `u` | f64 | `internal_energy` |
//! | `udot` | f64 | `internal_energy_rate` |
//! | `grpot` | f64 | `potential` |
//! | `meanmolecular` | f64 | `mean_molecular_weight` |
//! | `cc` | i32 | `star` |
//! | `divv` | f64 | `velocity_divergence` |
//! | `ueq, tthermal` (cooling only) | 2 × f64 | [`Cooling`] |
//!
//! `neighbour_count` is not stored in the file; [`read`] sets it to 0.
//!
//! The reader checks every length marker and the final `ntot` record and reports the first
//! inconsistency as [`Error::Record`] with the 1-based record number; it never allocates more
//! particles than the file size can hold nor, before the records are there, more than a fixed
//! number, so no byte sequence (a sparse file, `/dev/zero`, a pipe) makes it panic or exhaust
//! memory.

use std::fs::File;
use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;

use super::{atomic_write, BUFFER_BYTES};
use crate::error::{Error, Result};
use crate::particles::Particles;
use crate::point_mass::PointMasses;

/// Payload bytes of the header record.
pub const HEADER_BYTES: usize = 164;
/// Payload bytes of a particle record without cooling.
pub const PARTICLE_BYTES: usize = 140;
/// Payload bytes of a particle record with cooling (`ncooling ≠ 0`).
pub const PARTICLE_COOLING_BYTES: usize = 156;
/// Payload bytes of the final record (`ntot` as `i32`).
pub const TRAILER_BYTES: usize = 4;
/// Bytes of one record-length marker.
const MARKER_BYTES: usize = 4;

/// The header record of an `out*.sph` file, field for field in file order (FORMATS.md §1).
///
/// `ntot` is not a field: it is always `particles.len()`. `ncooling` is not a field either: it is
/// 1 on write when the snapshot carries [`Cooling`] data and 0 otherwise; on read, any non-zero
/// value means cooling columns are present.
#[derive(Clone, Debug, PartialEq)]
pub struct SphHeader {
    /// Target neighbour number.
    pub nnopt: i32,
    /// Smoothing length of point masses (compact objects).
    pub hco: f64,
    /// Floor added to h.
    pub hfloor: f64,
    /// Initial binary separation.
    pub sep0: f64,
    /// Final time.
    pub tf: f64,
    /// Output interval.
    pub dtout: f64,
    /// Index of this output.
    pub nout: i32,
    /// Iteration count.
    pub nit: i32,
    /// Time.
    pub t: f64,
    /// Artificial-viscosity form.
    pub nav: i32,
    /// Artificial-viscosity α.
    pub alpha: f64,
    /// Artificial-viscosity β.
    pub beta: f64,
    /// Time of an analytic orbit jump (1e30 = none).
    pub tjumpahead: f64,
    /// Gravity mode.
    pub ngr: i32,
    /// Relaxation mode (0 = dynamical run).
    pub nrelax: i32,
    /// Relaxation drag time.
    pub trelax: f64,
    /// Current time step.
    pub dt: f64,
    /// Ω² of a corotating frame (0 = inertial). SPLASH asks a question on stdin when this is > 0.
    pub omega2: f64,
    /// Radiated energy.
    pub erad: f64,
    /// Frame displaced? (non-zero = yes).
    pub ndisplace: i32,
    /// Frame displacement in x.
    pub displacex: f64,
    /// Frame displacement in y.
    pub displacey: f64,
    /// Frame displacement in z.
    pub displacez: f64,
}

impl Default for SphHeader {
    /// A header for a snapshot that did not come from a StarSmasher run: StarSmasher's usual
    /// artificial viscosity (`nav = 3`, α = 1, β = 2), no orbit jump (`tjumpahead = 1e30`), and
    /// every other field 0 (time 0, inertial frame, dynamical run, no displacement, `nnopt = 0`
    /// meaning "not recorded").
    fn default() -> Self {
        SphHeader {
            nnopt: 0,
            hco: 0.0,
            hfloor: 0.0,
            sep0: 0.0,
            tf: 0.0,
            dtout: 0.0,
            nout: 0,
            nit: 0,
            t: 0.0,
            nav: 3,
            alpha: 1.0,
            beta: 2.0,
            tjumpahead: 1e30,
            ngr: 0,
            nrelax: 0,
            trelax: 0.0,
            dt: 0.0,
            omega2: 0.0,
            erad: 0.0,
            ndisplace: 0,
            displacex: 0.0,
            displacey: 0.0,
            displacez: 0.0,
        }
    }
}

/// The cooling columns `ueq, tthermal` of a snapshot written with `ncooling ≠ 0`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Cooling {
    /// Equilibrium specific internal energy `ueq`, one per particle.
    pub ueq: Vec<f64>,
    /// Thermal time scale `tthermal`, one per particle.
    pub tthermal: Vec<f64>,
}

/// A whole `out*.sph` file.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct SphSnapshot {
    /// The header record (without `ntot` and `ncooling`, which follow from the data).
    pub header: SphHeader,
    /// The particle records.
    pub particles: Particles,
    /// The cooling columns, present when the file has `ncooling ≠ 0`.
    pub cooling: Option<Cooling>,
}

impl SphSnapshot {
    /// Checks that every particle field and cooling column has the particles' length.
    ///
    /// # Errors
    /// [`Error::LengthMismatch`] naming the first field or column of another length.
    pub fn check_lengths(&self) -> Result<()> {
        self.particles.check_lengths()?;
        let n = self.particles.len();
        if let Some(c) = &self.cooling {
            for (what, found) in [
                ("cooling.ueq", c.ueq.len()),
                ("cooling.tthermal", c.tthermal.len()),
            ] {
                if found != n {
                    return Err(Error::LengthMismatch {
                        what,
                        found,
                        expected: n,
                    });
                }
            }
        }
        Ok(())
    }
}

/// Reads fixed-layout little-endian fields from a record payload.
struct FieldReader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> FieldReader<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        FieldReader { bytes, at: 0 }
    }

    fn take<const N: usize>(&mut self) -> [u8; N] {
        let mut out = [0u8; N];
        // Payload sizes are checked before parsing; a short slice would read as zeros, not panic.
        if let Some(src) = self.bytes.get(self.at..self.at + N) {
            out.copy_from_slice(src);
        }
        self.at += N;
        out
    }

    fn f64(&mut self) -> f64 {
        f64::from_le_bytes(self.take::<8>())
    }

    fn i32(&mut self) -> i32 {
        i32::from_le_bytes(self.take::<4>())
    }

    fn vec3(&mut self) -> [f64; 3] {
        [self.f64(), self.f64(), self.f64()]
    }
}

/// Appends little-endian fields to a record buffer.
struct FieldWriter<'a> {
    out: &'a mut Vec<u8>,
}

impl FieldWriter<'_> {
    fn f64(&mut self, x: f64) {
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    fn i32(&mut self, x: i32) {
        self.out.extend_from_slice(&x.to_le_bytes());
    }

    fn vec3(&mut self, v: &[f64; 3]) {
        v.iter().for_each(|&x| self.f64(x));
    }
}

/// Header fields as parsed from record 1, including `ntot` and `ncooling`.
struct RawHeader {
    ntot: i32,
    ncooling: i32,
    header: SphHeader,
}

fn decode_header(payload: &[u8]) -> RawHeader {
    let mut r = FieldReader::new(payload);
    let ntot = r.i32();
    let nnopt = r.i32();
    let hco = r.f64();
    let hfloor = r.f64();
    let sep0 = r.f64();
    let tf = r.f64();
    let dtout = r.f64();
    let nout = r.i32();
    let nit = r.i32();
    let t = r.f64();
    let nav = r.i32();
    let alpha = r.f64();
    let beta = r.f64();
    let tjumpahead = r.f64();
    let ngr = r.i32();
    let nrelax = r.i32();
    let trelax = r.f64();
    let dt = r.f64();
    let omega2 = r.f64();
    let ncooling = r.i32();
    let erad = r.f64();
    let ndisplace = r.i32();
    let displacex = r.f64();
    let displacey = r.f64();
    let displacez = r.f64();
    RawHeader {
        ntot,
        ncooling,
        header: SphHeader {
            nnopt,
            hco,
            hfloor,
            sep0,
            tf,
            dtout,
            nout,
            nit,
            t,
            nav,
            alpha,
            beta,
            tjumpahead,
            ngr,
            nrelax,
            trelax,
            dt,
            omega2,
            erad,
            ndisplace,
            displacex,
            displacey,
            displacez,
        },
    }
}

fn encode_header(out: &mut Vec<u8>, ntot: i32, ncooling: i32, h: &SphHeader) {
    let mut w = FieldWriter { out };
    w.i32(ntot);
    w.i32(h.nnopt);
    w.f64(h.hco);
    w.f64(h.hfloor);
    w.f64(h.sep0);
    w.f64(h.tf);
    w.f64(h.dtout);
    w.i32(h.nout);
    w.i32(h.nit);
    w.f64(h.t);
    w.i32(h.nav);
    w.f64(h.alpha);
    w.f64(h.beta);
    w.f64(h.tjumpahead);
    w.i32(h.ngr);
    w.i32(h.nrelax);
    w.f64(h.trelax);
    w.f64(h.dt);
    w.f64(h.omega2);
    w.i32(ncooling);
    w.f64(h.erad);
    w.i32(h.ndisplace);
    w.f64(h.displacex);
    w.f64(h.displacey);
    w.f64(h.displacez);
}

/// Sequential record reader. For a regular file it knows the size, so that the capacity reserved
/// for the particles never exceeds what the file can hold and data after the final record can be
/// counted; a device or pipe (`size` unknown) is read as it comes, trusting nothing in the header.
/// A shortfall is reported with the record it happens in.
struct RecordReader<'p> {
    path: &'p Path,
    reader: BufReader<File>,
    size: Option<u64>,
    pos: u64,
}

impl RecordReader<'_> {
    fn error(&self, record: usize, message: String) -> Error {
        Error::Record {
            path: self.path.to_path_buf(),
            record,
            message,
        }
    }

    /// Bytes left in a regular file (`None` for a device or pipe).
    fn remaining(&self) -> Option<u64> {
        self.size.map(|size| size.saturating_sub(self.pos))
    }

    /// Fills `buf` as far as the file goes; the number of bytes read (less than `buf.len()` only
    /// at the end of the file).
    fn read_up_to(&mut self, buf: &mut [u8]) -> Result<usize> {
        let mut got = 0;
        while got < buf.len() {
            match self.reader.read(&mut buf[got..]) {
                Ok(0) => break,
                Ok(k) => got += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::io(self.path, e)),
            }
        }
        self.pos += got as u64;
        Ok(got)
    }

    /// True when the file ends here (nothing more to read).
    fn at_end(&mut self) -> Result<bool> {
        loop {
            match self.reader.fill_buf() {
                Ok(bytes) => return Ok(bytes.is_empty()),
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Error::io(self.path, e)),
            }
        }
    }

    /// The bytes left after the final record: counted from the size of a regular file, read (up
    /// to `BUFFER_BYTES`) from a device or pipe. `(count, true)` when there may be more.
    fn trailing_bytes(&mut self) -> Result<(u64, bool)> {
        if let Some(left) = self.remaining() {
            return Ok((left, false));
        }
        let mut count = 0u64;
        let mut scratch = [0u8; 4096];
        while count < BUFFER_BYTES as u64 {
            let got = self.read_up_to(&mut scratch)?;
            if got == 0 {
                return Ok((count, false));
            }
            count += got as u64;
        }
        Ok((count, true))
    }

    /// Reads record `record` (1-based), whose payload must be `payload.len()` bytes, into
    /// `payload`. `what` names the record kind in messages.
    fn read_record(&mut self, record: usize, what: &str, payload: &mut [u8]) -> Result<()> {
        let expected = payload.len();
        let mut marker = [0u8; MARKER_BYTES];
        let got = self.read_up_to(&mut marker)?;
        if got < MARKER_BYTES {
            return Err(self.error(
                record,
                format!("file ends before the {what} record ({got} bytes left, its length marker needs 4)"),
            ));
        }
        let leading = u32::from_le_bytes(marker);
        if leading as usize != expected {
            let hint = if leading.swap_bytes() as usize == expected {
                " (the file looks big-endian)"
            } else {
                ""
            };
            return Err(self.error(
                record,
                format!(
                    "{what} record length marker says {leading} bytes, expected {expected}{hint}"
                ),
            ));
        }
        let needed = expected + MARKER_BYTES;
        let got = self.read_up_to(payload)?;
        let got = if got == expected {
            got + self.read_up_to(&mut marker)?
        } else {
            got
        };
        if got < needed {
            return Err(self.error(
                record,
                format!(
                    "file ends inside the {what} record ({got} of {needed} bytes of payload and trailing marker present)"
                ),
            ));
        }
        let trailing = u32::from_le_bytes(marker);
        if trailing != leading {
            return Err(self.error(
                record,
                format!("{what} record trailing length marker says {trailing} bytes, leading marker says {leading}"),
            ));
        }
        Ok(())
    }
}

/// The particles reserved before any particle record has been read: at most this many, however
/// many the header claims. Later growth follows the records actually read (at most doubling).
const INITIAL_PARTICLES: usize = 1 << 16;

/// Reads a StarSmasher snapshot.
///
/// The header's `ntot` is never trusted for memory: the particles reserved are at most what the
/// size of a regular file can hold and at most 65 536 before the first particle
/// record, and they grow only with the records actually read. So a truncated or sparse file
/// claiming 2³¹ particles fails at the first record that is short or not a particle record, having
/// reserved little. A device or pipe is read the same way, its size unknown.
///
/// Errors: [`Error::Io`] when the file cannot be opened or read, [`Error::File`] for an empty
/// file, [`Error::Record`] (1-based record number, header = 1) for a truncated file, inconsistent
/// or wrong record lengths, a negative `ntot`, a missing or mismatching final `ntot` record
/// (record ntot+2), or data after it (reported as record ntot+3, where nothing should begin).
pub fn read(path: &Path) -> Result<SphSnapshot> {
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let meta = file.metadata().map_err(|e| Error::io(path, e))?;
    let size = meta.is_file().then_some(meta.len());
    let mut rr = RecordReader {
        path,
        reader: BufReader::with_capacity(BUFFER_BYTES, file),
        size,
        pos: 0,
    };
    if size == Some(0) || (size.is_none() && rr.at_end()?) {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "empty file".to_string(),
        });
    }

    let mut header_bytes = [0u8; HEADER_BYTES];
    rr.read_record(1, "header", &mut header_bytes)?;
    let raw = decode_header(&header_bytes);
    if raw.ntot < 0 {
        return Err(rr.error(1, format!("ntot = {} is negative", raw.ntot)));
    }
    let n = raw.ntot as usize;
    let cooling = raw.ncooling != 0;
    let record_bytes = if cooling {
        PARTICLE_COOLING_BYTES
    } else {
        PARTICLE_BYTES
    };

    // Never trust ntot for the allocation: reserve only as many particles as the file can hold,
    // and no more than INITIAL_PARTICLES before the records show that they are there. A short
    // file is then reported below at the record where it ends.
    let fits = rr.remaining().map_or(usize::MAX, |left| {
        usize::try_from(left / (record_bytes + 2 * MARKER_BYTES) as u64).unwrap_or(usize::MAX)
    });
    let limit = n.min(fits);
    let mut capacity = limit.min(INITIAL_PARTICLES);
    let mut p = Particles::new();
    reserve_all(&mut p, capacity);
    let mut cool = if cooling {
        Some(Cooling {
            ueq: Vec::with_capacity(capacity),
            tthermal: Vec::with_capacity(capacity),
        })
    } else {
        None
    };

    let mut buf = [0u8; PARTICLE_COOLING_BYTES];
    for i in 0..n {
        let payload = &mut buf[..record_bytes];
        rr.read_record(i + 2, "particle", payload)?;
        if i == capacity {
            // Every particle so far was in the file: grow by as many again, up to what the header
            // claims and the file can hold.
            let more = i.min(limit.saturating_sub(i)).max(1);
            reserve_all(&mut p, more);
            if let Some(c) = cool.as_mut() {
                c.ueq.reserve_exact(more);
                c.tthermal.reserve_exact(more);
            }
            capacity += more;
        }
        let mut r = FieldReader::new(payload);
        p.position.push(r.vec3());
        p.mass.push(r.f64());
        p.smoothing_length.push(r.f64());
        p.density.push(r.f64());
        p.velocity.push(r.vec3());
        p.acceleration.push(r.vec3());
        p.internal_energy.push(r.f64());
        p.internal_energy_rate.push(r.f64());
        p.potential.push(r.f64());
        p.mean_molecular_weight.push(r.f64());
        p.star.push(r.i32());
        p.velocity_divergence.push(r.f64());
        p.neighbour_count.push(0);
        if let Some(c) = cool.as_mut() {
            c.ueq.push(r.f64());
            c.tthermal.push(r.f64());
        }
    }

    let last = n + 2;
    let mut trailer = [0u8; TRAILER_BYTES];
    rr.read_record(last, "final ntot", &mut trailer)?;
    let ntot_again = i32::from_le_bytes(trailer);
    if ntot_again != raw.ntot {
        return Err(rr.error(
            last,
            format!(
                "final record says ntot = {ntot_again}, header says {}",
                raw.ntot
            ),
        ));
    }
    let (extra, more) = rr.trailing_bytes()?;
    if extra > 0 {
        let at_least = if more { "at least " } else { "" };
        return Err(rr.error(
            last + 1,
            format!("{at_least}{extra} bytes of unexpected data after the final ntot record"),
        ));
    }
    Ok(SphSnapshot {
        header: raw.header,
        particles: p,
        cooling: cool,
    })
}

fn reserve_all(p: &mut Particles, n: usize) {
    p.position.reserve_exact(n);
    p.velocity.reserve_exact(n);
    p.acceleration.reserve_exact(n);
    p.mass.reserve_exact(n);
    p.smoothing_length.reserve_exact(n);
    p.density.reserve_exact(n);
    p.internal_energy.reserve_exact(n);
    p.internal_energy_rate.reserve_exact(n);
    p.potential.reserve_exact(n);
    p.mean_molecular_weight.reserve_exact(n);
    p.star.reserve_exact(n);
    p.velocity_divergence.reserve_exact(n);
    p.neighbour_count.reserve_exact(n);
}

/// Writes `snap` as a StarSmasher snapshot, atomically (see [`atomic_write`]).
///
/// The header's `ntot` is `snap.particles.len()`, `ncooling` is 1 when `snap.cooling` is present
/// and 0 otherwise. `neighbour_count` is not written (the format has no place for it).
///
/// Errors: [`Error::LengthMismatch`] when a particle field or cooling column has the wrong length,
/// [`Error::File`] when there are more particles than an `i32` can count, [`Error::Io`] when
/// writing fails.
pub fn write(path: &Path, snap: &SphSnapshot) -> Result<()> {
    write_records(path, snap, &PointMasses::new(), false)
}

/// [`write()`] with the point masses `pm` after the gas, as StarSmasher stores them (its gas
/// particles are records 1…n, its point masses the last ntot − n, marked by u = 0): each one a
/// record with its position, mass, softening ε as `hp`, ρ = 0, velocity, acceleration, u = 0,
/// du/dt = 0, its potential as `grpot`, μ = 0, its star tag as `cc`, ∇·v = 0 (and ueq = tthermal
/// = 0 with cooling columns). `ntot` counts both.
///
/// A gas particle whose u is exactly 0 (a kick floored it) is written with u = the smallest
/// positive normal f64 (2.2 × 10⁻³⁰⁸), so that it is not read back as a point mass. ([`write()`]
/// writes every particle as it is, so that a file read with [`read`] and written back keeps its
/// point masses.)
///
/// Errors: those of [`write()`], and [`Error::LengthMismatch`] for a point-mass column of another
/// length.
pub fn write_with_point_masses(path: &Path, snap: &SphSnapshot, pm: &PointMasses) -> Result<()> {
    write_records(path, snap, pm, true)
}

/// The writer of [`write`] and [`write_with_point_masses`]; `lift_zero_u` replaces a gas u of 0
/// by the smallest positive normal f64.
fn write_records(
    path: &Path,
    snap: &SphSnapshot,
    pm: &PointMasses,
    lift_zero_u: bool,
) -> Result<()> {
    let p = &snap.particles;
    snap.check_lengths()?;
    pm.check_lengths()?;
    let n = p.len() + pm.len();
    let ntot = i32::try_from(n).map_err(|_| Error::File {
        path: path.to_path_buf(),
        message: format!("{n} particles do not fit the format's i32 ntot"),
    })?;
    atomic_write(path, |w| write_to(w, ntot, snap, pm, lift_zero_u))
}

/// Reads `path` ([`read`]) and takes its point masses out of the gas
/// ([`split_point_masses`]).
///
/// Errors: those of [`read`].
pub fn read_with_point_masses(path: &Path) -> Result<(SphSnapshot, PointMasses)> {
    let mut snap = read(path)?;
    let pm = split_point_masses(&mut snap);
    Ok((snap, pm))
}

/// Takes the records with u = 0 (StarSmasher's point masses; ±0 both count) out of `snap`'s
/// particles (and its cooling columns) and returns them as point masses: position, velocity,
/// acceleration, mass, softening = `hp`, potential = `grpot`, star = `cc`; no accretion radius
/// (the format has none), nothing accreted. The gas keeps its order.
pub fn split_point_masses(snap: &mut SphSnapshot) -> PointMasses {
    let p = &mut snap.particles;
    let mut pm = PointMasses::new();
    if !p.internal_energy.contains(&0.0) {
        return pm;
    }
    let keep: Vec<bool> = p.internal_energy.iter().map(|&u| u != 0.0).collect();
    for (i, _) in keep.iter().enumerate().filter(|(_, &k)| !k) {
        pm.push(
            p.position[i],
            p.velocity[i],
            p.mass[i],
            p.smoothing_length[i],
        );
        let k = pm.len() - 1;
        pm.acceleration[k] = p.acceleration[i];
        pm.potential[k] = p.potential.get(i).copied().unwrap_or(0.0);
        pm.star[k] = p.star.get(i).copied().unwrap_or(0);
    }
    fn retain<T>(v: &mut Vec<T>, keep: &[bool]) {
        let mut i = 0;
        v.retain(|_| {
            let k = keep.get(i).copied().unwrap_or(true);
            i += 1;
            k
        });
    }
    retain(&mut p.position, &keep);
    retain(&mut p.velocity, &keep);
    retain(&mut p.acceleration, &keep);
    retain(&mut p.mass, &keep);
    retain(&mut p.smoothing_length, &keep);
    retain(&mut p.density, &keep);
    retain(&mut p.internal_energy, &keep);
    retain(&mut p.internal_energy_rate, &keep);
    retain(&mut p.potential, &keep);
    retain(&mut p.mean_molecular_weight, &keep);
    retain(&mut p.star, &keep);
    retain(&mut p.velocity_divergence, &keep);
    retain(&mut p.neighbour_count, &keep);
    if let Some(c) = snap.cooling.as_mut() {
        retain(&mut c.ueq, &keep);
        retain(&mut c.tthermal, &keep);
    }
    pm
}

fn write_to<W: Write>(
    w: &mut W,
    ntot: i32,
    snap: &SphSnapshot,
    pm: &PointMasses,
    lift_zero_u: bool,
) -> std::io::Result<()> {
    let p = &snap.particles;
    let cooling = snap.cooling.as_ref();
    let mut rec: Vec<u8> = Vec::with_capacity(PARTICLE_COOLING_BYTES + 2 * MARKER_BYTES);

    let header_marker = (HEADER_BYTES as u32).to_le_bytes();
    rec.extend_from_slice(&header_marker);
    encode_header(&mut rec, ntot, i32::from(cooling.is_some()), &snap.header);
    rec.extend_from_slice(&header_marker);
    w.write_all(&rec)?;

    let record_bytes = if cooling.is_some() {
        PARTICLE_COOLING_BYTES
    } else {
        PARTICLE_BYTES
    };
    let marker = (record_bytes as u32).to_le_bytes();
    for i in 0..p.len() {
        rec.clear();
        rec.extend_from_slice(&marker);
        let mut f = FieldWriter { out: &mut rec };
        f.vec3(&p.position[i]);
        f.f64(p.mass[i]);
        f.f64(p.smoothing_length[i]);
        f.f64(p.density[i]);
        f.vec3(&p.velocity[i]);
        f.vec3(&p.acceleration[i]);
        let u = p.internal_energy[i];
        f.f64(if lift_zero_u && u == 0.0 {
            f64::MIN_POSITIVE
        } else {
            u
        });
        f.f64(p.internal_energy_rate[i]);
        f.f64(p.potential[i]);
        f.f64(p.mean_molecular_weight[i]);
        f.i32(p.star[i]);
        f.f64(p.velocity_divergence[i]);
        if let Some(c) = cooling {
            f.f64(c.ueq[i]);
            f.f64(c.tthermal[i]);
        }
        rec.extend_from_slice(&marker);
        w.write_all(&rec)?;
    }
    for k in 0..pm.len() {
        rec.clear();
        rec.extend_from_slice(&marker);
        let mut f = FieldWriter { out: &mut rec };
        f.vec3(&pm.position[k]);
        f.f64(pm.mass[k]);
        f.f64(pm.softening[k]);
        f.f64(0.0);
        f.vec3(&pm.velocity[k]);
        f.vec3(&pm.acceleration[k]);
        f.f64(0.0);
        f.f64(0.0);
        f.f64(pm.potential[k]);
        f.f64(0.0);
        f.i32(pm.star[k]);
        f.f64(0.0);
        if cooling.is_some() {
            f.f64(0.0);
            f.f64(0.0);
        }
        rec.extend_from_slice(&marker);
        w.write_all(&rec)?;
    }

    let trailer_marker = (TRAILER_BYTES as u32).to_le_bytes();
    rec.clear();
    rec.extend_from_slice(&trailer_marker);
    rec.extend_from_slice(&ntot.to_le_bytes());
    rec.extend_from_slice(&trailer_marker);
    w.write_all(&rec)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Field sizes of the header in FORMATS.md order; they must add up to the 164-byte payload.
    #[test]
    fn header_fields_add_up_to_164_bytes() {
        const I: usize = 4;
        const F: usize = 8;
        let fields = [
            ("ntot", I),
            ("nnopt", I),
            ("hco", F),
            ("hfloor", F),
            ("sep0", F),
            ("tf", F),
            ("dtout", F),
            ("nout", I),
            ("nit", I),
            ("t", F),
            ("nav", I),
            ("alpha", F),
            ("beta", F),
            ("tjumpahead", F),
            ("ngr", I),
            ("nrelax", I),
            ("trelax", F),
            ("dt", F),
            ("omega2", F),
            ("ncooling", I),
            ("erad", F),
            ("ndisplace", I),
            ("displacex", F),
            ("displacey", F),
            ("displacez", F),
        ];
        assert_eq!(fields.iter().map(|f| f.1).sum::<usize>(), HEADER_BYTES);
        let mut out = Vec::new();
        encode_header(&mut out, 7, 1, &SphHeader::default());
        assert_eq!(out.len(), HEADER_BYTES);
    }

    #[test]
    fn point_masses_round_trip_after_the_gas_and_a_cold_gas_particle_stays_gas() {
        let dir = std::env::temp_dir().join(format!("starsph-sph-pm-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("out0000.sph");
        let mut p = Particles::zeroed(3);
        for i in 0..3 {
            p.position[i] = [i as f64, 0.5, -0.25];
            p.mass[i] = 0.1;
            p.smoothing_length[i] = 0.2;
            p.internal_energy[i] = 1.0 + i as f64;
            p.star[i] = 1;
        }
        // A kick floored this one to exactly 0 (and the sign of a zero does not matter).
        p.internal_energy[1] = -0.0;
        let mut pm = PointMasses::new();
        pm.push([0.1, 0.2, 0.3], [-1.0, 2.0, 0.5], 1.4, 0.05);
        pm.push([-3.0, 0.0, 1.0], [0.0, 0.0, 0.0], 0.6, 0.02);
        pm.acceleration[0] = [1e-3, -2e-3, 0.0];
        pm.potential[1] = -0.75;
        pm.star[1] = 2;
        for cooling in [false, true] {
            let snap = SphSnapshot {
                particles: p.clone(),
                cooling: cooling.then(|| Cooling {
                    ueq: vec![1.0; 3],
                    tthermal: vec![2.0; 3],
                }),
                ..Default::default()
            };
            write_with_point_masses(&path, &snap, &pm).unwrap();
            // All records as StarSmasher sees them: ntot = 5, the point masses last with u = 0,
            // ρ = 0 and their softening as hp.
            let all = read(&path).unwrap();
            assert_eq!(all.particles.len(), 5);
            assert_eq!(all.particles.internal_energy[3..], [0.0, 0.0]);
            assert_eq!(all.particles.smoothing_length[3..], [0.05, 0.02]);
            assert_eq!(all.particles.density[3..], [0.0, 0.0]);
            let (gas, back) = read_with_point_masses(&path).unwrap();
            assert_eq!(gas.particles.len(), 3);
            assert_eq!(gas.particles.internal_energy[1], f64::MIN_POSITIVE);
            assert_eq!(gas.particles.position, p.position);
            assert_eq!(
                gas.cooling.as_ref().map(|c| c.ueq.len()),
                cooling.then_some(3)
            );
            // Every field the format holds comes back bit for bit; the accretion radius and
            // what was accreted are not in the format.
            assert_eq!(back.position, pm.position);
            assert_eq!(back.velocity, pm.velocity);
            assert_eq!(back.acceleration, pm.acceleration);
            assert_eq!(back.mass, pm.mass);
            assert_eq!(back.softening, pm.softening);
            assert_eq!(back.potential, pm.potential);
            assert_eq!(back.star, pm.star);
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn particle_record_sizes() {
        assert_eq!(16 * 8 + 4 + 8, PARTICLE_BYTES);
        assert_eq!(PARTICLE_BYTES + 2 * 8, PARTICLE_COOLING_BYTES);
    }

    #[test]
    fn header_encode_decode_round_trip() {
        let h = SphHeader {
            nnopt: 1,
            hco: 2.0,
            hfloor: 3.0,
            sep0: 4.0,
            tf: 5.0,
            dtout: 6.0,
            nout: 7,
            nit: 8,
            t: 9.0,
            nav: 10,
            alpha: 11.0,
            beta: 12.0,
            tjumpahead: 13.0,
            ngr: 14,
            nrelax: 15,
            trelax: 16.0,
            dt: 17.0,
            omega2: 18.0,
            erad: 19.0,
            ndisplace: 20,
            displacex: 21.0,
            displacey: 22.0,
            displacez: 23.0,
        };
        let mut out = Vec::new();
        encode_header(&mut out, 42, 5, &h);
        let raw = decode_header(&out);
        assert_eq!((raw.ntot, raw.ncooling), (42, 5));
        assert_eq!(raw.header, h);
        // Spot-check offsets against the table: ncooling sits at byte 124, displacez at 156.
        assert_eq!(i32::from_le_bytes(out[124..128].try_into().unwrap()), 5);
        assert_eq!(f64::from_le_bytes(out[156..164].try_into().unwrap()), 23.0);
    }
}
