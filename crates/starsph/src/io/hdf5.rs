//! Snapshots in HDF5 in the GADGET/SWIFT layout (`docs/FORMATS.md` §2), which yt reads with its
//! GADGET-HDF5 frontend. Only with the feature `hdf5`, which links the system's HDF5 library.
//!
//! A file holds:
//! - group `PartType0`: one dataset per particle field ([`DATASETS`]), `N×3` for vectors and `N`
//!   for scalars, in the order of the particles; `ParticleIDs` (u64) is the 0-based index plus 1;
//!   `SmoothingLength` is, as in GADGET, the radius where the kernel ends: 2h (h = half of it on
//!   read).
//!   With cooling columns ([`Cooling`]) also `CoolingEquilibriumEnergy` and `CoolingTime`;
//! - group `Header`: the GADGET attributes (`NumPart_ThisFile`, `NumPart_Total`,
//!   `NumPart_Total_HighWord`, `MassTable`, `Time`, `Redshift`, `BoxSize`,
//!   `NumFilesPerSnapshot`, `Omega0`, `OmegaLambda`, `HubbleParam`, `Flag_*`);
//! - group `Units`: the code units in cgs (`UnitLength_in_cm`, `UnitMass_in_g`,
//!   `UnitVelocity_in_cm_per_s`, `UnitTime_in_s`, `UnitEnergy_in_cgs`), StarSmasher's (R☉, M☉,
//!   G = 1; [`crate::setup::star::units`]);
//! - group `StarSPH`: every field of the StarSmasher header ([`SphHeader`]) as an attribute of
//!   its Fortran name, so that `.sph` → `.hdf5` → `.sph` gives back the same bytes.
//!
//! [`read()`] checks every object it uses: a missing group, dataset or attribute, a dataset of the
//! wrong type class (float, integer) or shape, or one whose length differs from
//! `Header/NumPart_ThisFile[0]`, is an [`Error::Hdf5`] naming the file and the object.

use std::path::Path;

use hdf5::types::TypeDescriptor;

use super::sph::{Cooling, SphHeader, SphSnapshot};
use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::particles::Particles;
use crate::point_mass::PointMasses;
use crate::setup::star::units;

/// The datasets of `PartType0` that every snapshot has, in the order they are written.
pub const DATASETS: [&str; 13] = [
    "Coordinates",
    "Velocities",
    "Masses",
    "SmoothingLength",
    "Density",
    "InternalEnergy",
    "ParticleIDs",
    "Potential",
    "Acceleration",
    "StarTag",
    "MeanMolecularWeight",
    "VelocityDivergence",
    "InternalEnergyRate",
];

/// The datasets of the cooling columns `ueq` and `tthermal`, present only with [`Cooling`].
pub const COOLING_DATASETS: [&str; 2] = ["CoolingEquilibriumEnergy", "CoolingTime"];

/// The code units in cgs as the `Units` group stores them: (attribute, value).
pub fn unit_attributes() -> [(&'static str, f64); 5] {
    let velocity = units::SOLAR_RADIUS_CM / units::TIME_S;
    [
        ("UnitLength_in_cm", units::SOLAR_RADIUS_CM),
        ("UnitMass_in_g", units::SOLAR_MASS_G),
        ("UnitVelocity_in_cm_per_s", velocity),
        ("UnitTime_in_s", units::TIME_S),
        (
            "UnitEnergy_in_cgs",
            units::SOLAR_MASS_G * velocity * velocity,
        ),
    ]
}

/// The f64 fields of the StarSmasher header, by Fortran name.
fn header_floats(h: &SphHeader) -> [(&'static str, f64); 16] {
    [
        ("hco", h.hco),
        ("hfloor", h.hfloor),
        ("sep0", h.sep0),
        ("tf", h.tf),
        ("dtout", h.dtout),
        ("t", h.t),
        ("alpha", h.alpha),
        ("beta", h.beta),
        ("tjumpahead", h.tjumpahead),
        ("trelax", h.trelax),
        ("dt", h.dt),
        ("omega2", h.omega2),
        ("erad", h.erad),
        ("displacex", h.displacex),
        ("displacey", h.displacey),
        ("displacez", h.displacez),
    ]
}

/// The i32 fields of the StarSmasher header, by Fortran name.
fn header_ints(h: &SphHeader) -> [(&'static str, i32); 6] {
    [
        ("nnopt", h.nnopt),
        ("nout", h.nout),
        ("nit", h.nit),
        ("nav", h.nav),
        ("ngr", h.ngr),
        ("nrelax", h.nrelax),
    ]
}

/// `e` (an HDF5 library error about `object`) as [`Error::Hdf5`] naming `path`.
fn h5err(path: &Path, object: &str, e: hdf5::Error) -> Error {
    Error::Hdf5 {
        path: path.to_path_buf(),
        object: object.to_string(),
        message: e.to_string(),
    }
}

fn bad(path: &Path, object: &str, message: String) -> Error {
    Error::Hdf5 {
        path: path.to_path_buf(),
        object: object.to_string(),
        message,
    }
}

/// Writes `snap` to `path` as HDF5, atomically (a temporary file beside it, renamed over it).
///
/// # Errors
/// [`Error::LengthMismatch`] for particle arrays of different lengths; [`Error::Hdf5`] or
/// [`Error::Io`] naming `path` when the file cannot be written.
pub fn write(path: &Path, snap: &SphSnapshot) -> Result<()> {
    write_with_point_masses(path, snap, &PointMasses::new())
}

/// [`write()`] with the point masses `pm` as the group `PartType5` (written only when there are
/// some; `NumPart_ThisFile[5]` and `NumPart_Total[5]` count them): `Coordinates`, `Velocities`,
/// `Masses`, `SmoothingLength` (2ε, the radius where the softening kernel ends, as for the gas)
/// and `ParticleIDs` (numbered on after the gas). [`read()`] reads the gas only.
///
/// # Errors
/// Those of [`write()`], and [`Error::LengthMismatch`] for a point-mass column of another length.
pub fn write_with_point_masses(path: &Path, snap: &SphSnapshot, pm: &PointMasses) -> Result<()> {
    let p = &snap.particles;
    snap.check_lengths()?;
    pm.check_lengths()?;
    if let Some(i) = p
        .smoothing_length
        .iter()
        .position(|h| h.is_finite() && !(2.0 * h).is_finite())
    {
        return Err(Error::InvalidParticle {
            index: i,
            field: "h",
            value: p.smoothing_length[i],
            reason: "too large for the HDF5 SmoothingLength, which holds 2h",
        });
    }
    super::atomic_write_by_name(path, |tmp| {
        write_file(tmp, snap, pm).map_err(|(object, e)| h5err(path, &object, e))
    })
}

type WriteResult = std::result::Result<(), (String, hdf5::Error)>;

fn at<T>(object: &str, r: hdf5::Result<T>) -> std::result::Result<T, (String, hdf5::Error)> {
    r.map_err(|e| (object.to_string(), e))
}

fn scalar_attr<T: hdf5::H5Type>(g: &hdf5::Group, group: &str, name: &str, v: T) -> WriteResult {
    let object = format!("/{group}/{name}");
    let attr = at(&object, g.new_attr::<T>().shape(()).create(name))?;
    at(&object, attr.write_scalar(&v))
}

fn array_attr<T: hdf5::H5Type>(g: &hdf5::Group, group: &str, name: &str, v: &[T]) -> WriteResult {
    let object = format!("/{group}/{name}");
    let attr = at(&object, g.new_attr::<T>().shape(v.len()).create(name))?;
    at(&object, attr.write_raw(v))
}

fn dataset<T: hdf5::H5Type>(g: &hdf5::Group, name: &str, v: &[T]) -> WriteResult {
    dataset_in(g, "PartType0", name, v)
}

fn dataset_in<T: hdf5::H5Type>(g: &hdf5::Group, group: &str, name: &str, v: &[T]) -> WriteResult {
    let object = format!("/{group}/{name}");
    let d = at(&object, g.new_dataset::<T>().shape(v.len()).create(name))?;
    at(&object, d.write_raw(v))
}

fn dataset3(g: &hdf5::Group, name: &str, v: &[Vec3]) -> WriteResult {
    dataset3_in(g, "PartType0", name, v)
}

fn dataset3_in(g: &hdf5::Group, group: &str, name: &str, v: &[Vec3]) -> WriteResult {
    let object = format!("/{group}/{name}");
    let flat: Vec<f64> = v.iter().flatten().copied().collect();
    let d = at(
        &object,
        g.new_dataset::<f64>().shape((v.len(), 3)).create(name),
    )?;
    at(&object, d.write_raw(&flat))
}

fn write_file(tmp: &Path, snap: &SphSnapshot, pm: &PointMasses) -> WriteResult {
    let p = &snap.particles;
    let n = p.len() as u64;
    let npm = pm.len() as u64;
    let file = at("/", hdf5::File::create(tmp))?;
    let header = at("/Header", file.create_group("Header"))?;
    // Gas in type 0, point masses in type 5.
    let counts = |f: &dyn Fn(u64) -> u64| [f(n), 0, 0, 0, 0, f(npm)];
    array_attr(&header, "Header", "NumPart_ThisFile", &counts(&|k| k))?;
    array_attr(
        &header,
        "Header",
        "NumPart_Total",
        &counts(&|k| k & 0xffff_ffff).map(|k| k as u32),
    )?;
    array_attr(
        &header,
        "Header",
        "NumPart_Total_HighWord",
        &counts(&|k| k >> 32).map(|k| k as u32),
    )?;
    array_attr(&header, "Header", "MassTable", &[0.0f64; 6])?;
    scalar_attr(&header, "Header", "Time", snap.header.t)?;
    scalar_attr(&header, "Header", "Redshift", 0.0f64)?;
    scalar_attr(&header, "Header", "BoxSize", 0.0f64)?;
    scalar_attr(&header, "Header", "NumFilesPerSnapshot", 1i32)?;
    scalar_attr(&header, "Header", "Omega0", 0.0f64)?;
    scalar_attr(&header, "Header", "OmegaLambda", 0.0f64)?;
    scalar_attr(&header, "Header", "HubbleParam", 1.0f64)?;
    let cooling = i32::from(snap.cooling.is_some());
    for (flag, v) in [
        ("Flag_Sfr", 0),
        ("Flag_Cooling", cooling),
        ("Flag_Feedback", 0),
        ("Flag_StellarAge", 0),
        ("Flag_Metals", 0),
        ("Flag_Entropy_ICs", 0),
        ("Flag_DoublePrecision", 1),
    ] {
        scalar_attr(&header, "Header", flag, v)?;
    }
    let unit_group = at("/Units", file.create_group("Units"))?;
    for (name, v) in unit_attributes() {
        scalar_attr(&unit_group, "Units", name, v)?;
    }
    let star = at("/StarSPH", file.create_group("StarSPH"))?;
    for (name, v) in header_floats(&snap.header) {
        scalar_attr(&star, "StarSPH", name, v)?;
    }
    for (name, v) in header_ints(&snap.header) {
        scalar_attr(&star, "StarSPH", name, v)?;
    }
    scalar_attr(&star, "StarSPH", "ndisplace", snap.header.ndisplace)?;
    scalar_attr(&star, "StarSPH", "ncooling", cooling)?;
    let g = at("/PartType0", file.create_group("PartType0"))?;
    dataset3(&g, "Coordinates", &p.position)?;
    dataset3(&g, "Velocities", &p.velocity)?;
    dataset(&g, "Masses", &p.mass)?;
    // GADGET's SmoothingLength is the radius where the kernel ends: 2h here (exact in binary).
    let support: Vec<f64> = p.smoothing_length.iter().map(|h| 2.0 * h).collect();
    dataset(&g, "SmoothingLength", &support)?;
    dataset(&g, "Density", &p.density)?;
    dataset(&g, "InternalEnergy", &p.internal_energy)?;
    let ids: Vec<u64> = (1..=n).collect();
    dataset(&g, "ParticleIDs", &ids)?;
    dataset(&g, "Potential", &p.potential)?;
    dataset3(&g, "Acceleration", &p.acceleration)?;
    dataset(&g, "StarTag", &p.star)?;
    dataset(&g, "MeanMolecularWeight", &p.mean_molecular_weight)?;
    dataset(&g, "VelocityDivergence", &p.velocity_divergence)?;
    dataset(&g, "InternalEnergyRate", &p.internal_energy_rate)?;
    if let Some(c) = &snap.cooling {
        dataset(&g, COOLING_DATASETS[0], &c.ueq)?;
        dataset(&g, COOLING_DATASETS[1], &c.tthermal)?;
    }
    if npm > 0 {
        const G5: &str = "PartType5";
        let g = at("/PartType5", file.create_group(G5))?;
        dataset3_in(&g, G5, "Coordinates", &pm.position)?;
        dataset3_in(&g, G5, "Velocities", &pm.velocity)?;
        dataset_in(&g, G5, "Masses", &pm.mass)?;
        let support: Vec<f64> = pm.softening.iter().map(|e| 2.0 * e).collect();
        dataset_in(&g, G5, "SmoothingLength", &support)?;
        let ids: Vec<u64> = (n + 1..=n + npm).collect();
        dataset_in(&g, G5, "ParticleIDs", &ids)?;
    }
    at("/", file.flush())?;
    at("/", file.close())
}

/// What kind of numbers an object must hold.
#[derive(Clone, Copy)]
enum Class {
    Float,
    Integer,
}

fn check_class(
    path: &Path,
    object: &str,
    dtype: hdf5::Result<hdf5::Datatype>,
    class: Class,
) -> Result<()> {
    let found = dtype
        .and_then(|t| t.to_descriptor())
        .map_err(|e| h5err(path, object, e))?;
    let ok = match class {
        Class::Float => matches!(found, TypeDescriptor::Float(_)),
        Class::Integer => matches!(
            found,
            TypeDescriptor::Integer(_) | TypeDescriptor::Unsigned(_)
        ),
    };
    if ok {
        Ok(())
    } else {
        let want = match class {
            Class::Float => "floating-point numbers",
            Class::Integer => "integers",
        };
        Err(bad(path, object, format!("holds {found}, expected {want}")))
    }
}

/// Reads a file written by [`write()`] (or any GADGET-HDF5 file with the same `PartType0` datasets).
///
/// `Header/NumPart_ThisFile[0]` gives the particle count N. The datasets `Coordinates`,
/// `Velocities`, `Masses`, `SmoothingLength`, `Density` and `InternalEnergy` are required; the
/// other fields of [`DATASETS`] are zero when absent (`ParticleIDs` is not read). Without a
/// `StarSPH` group the header is [`SphHeader::default`] with `t` from `Header/Time`.
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened; [`Error::Hdf5`] naming the file and the object
/// for a file that is not HDF5, a missing group, dataset or attribute, a wrong type class or
/// shape, or a dataset of other than N rows.
pub fn read(path: &Path) -> Result<SphSnapshot> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if !meta.is_file() {
        return Err(Error::File {
            path: path.to_path_buf(),
            message: "an HDF5 snapshot must be a regular file".to_string(),
        });
    }
    std::fs::File::open(path).map_err(|e| Error::io(path, e))?;
    let file = hdf5::File::open(path)
        .map_err(|e| bad(path, "/", format!("not a readable HDF5 file ({e})")))?;
    let group = |name: &str| {
        file.group(name)
            .map_err(|_| bad(path, &format!("/{name}"), "group missing".to_string()))
    };
    let header = group("Header")?;
    let counts = {
        let object = "/Header/NumPart_ThisFile";
        let attr = header
            .attr("NumPart_ThisFile")
            .map_err(|_| bad(path, object, "attribute missing".to_string()))?;
        check_class(path, object, attr.dtype(), Class::Integer)?;
        attr.read_raw::<i64>().map_err(|e| h5err(path, object, e))?
    };
    let n = match counts.first() {
        Some(&k) if k >= 0 => k as u64,
        Some(&k) => {
            return Err(bad(
                path,
                "/Header/NumPart_ThisFile",
                format!("gas particle count {k} is negative"),
            ))
        }
        None => {
            return Err(bad(
                path,
                "/Header/NumPart_ThisFile",
                "is empty".to_string(),
            ))
        }
    };
    // Every particle needs at least one byte of the file (uncompressed, it needs over a hundred):
    // a count above the file size is a damaged header, refused before anything is allocated.
    if n > meta.len() {
        return Err(bad(
            path,
            "/Header/NumPart_ThisFile",
            format!(
                "gas particle count {n} cannot be held by a file of {} bytes",
                meta.len()
            ),
        ));
    }
    let n = usize::try_from(n).map_err(|_| {
        bad(
            path,
            "/Header/NumPart_ThisFile",
            format!("gas particle count {n} is too large for this machine"),
        )
    })?;
    let g = group("PartType0")?;
    let reader = Fields { path, g: &g, n };
    let mut p = Particles::zeroed(n);
    p.position = reader.vec3("Coordinates", true)?.unwrap_or_default();
    p.velocity = reader.vec3("Velocities", true)?.unwrap_or_default();
    p.mass = reader.f64s("Masses", true)?.unwrap_or_default();
    p.smoothing_length = reader
        .f64s("SmoothingLength", true)?
        .unwrap_or_default()
        .into_iter()
        .map(|support| support / 2.0)
        .collect();
    p.density = reader.f64s("Density", true)?.unwrap_or_default();
    p.internal_energy = reader.f64s("InternalEnergy", true)?.unwrap_or_default();
    if let Some(v) = reader.f64s("Potential", false)? {
        p.potential = v;
    }
    if let Some(v) = reader.vec3("Acceleration", false)? {
        p.acceleration = v;
    }
    if let Some(v) = reader.i32s("StarTag")? {
        p.star = v;
    }
    if let Some(v) = reader.f64s("MeanMolecularWeight", false)? {
        p.mean_molecular_weight = v;
    }
    if let Some(v) = reader.f64s("VelocityDivergence", false)? {
        p.velocity_divergence = v;
    }
    if let Some(v) = reader.f64s("InternalEnergyRate", false)? {
        p.internal_energy_rate = v;
    }
    let ueq = reader.f64s(COOLING_DATASETS[0], false)?;
    let tthermal = reader.f64s(COOLING_DATASETS[1], false)?;
    let cooling = match (ueq, tthermal) {
        (Some(ueq), Some(tthermal)) => Some(Cooling { ueq, tthermal }),
        (None, None) => None,
        (Some(_), None) | (None, Some(_)) => {
            let missing = if g.link_exists(COOLING_DATASETS[0]) {
                COOLING_DATASETS[1]
            } else {
                COOLING_DATASETS[0]
            };
            return Err(bad(
                path,
                &format!("/PartType0/{missing}"),
                "dataset missing (the cooling columns come in pairs)".to_string(),
            ));
        }
    };
    let header = if file.link_exists("StarSPH") {
        read_star_header(path, &group("StarSPH")?)?
    } else {
        SphHeader {
            t: scalar::<f64>(path, &header, "Header", "Time", Class::Float)?,
            ..SphHeader::default()
        }
    };
    Ok(SphSnapshot {
        header,
        particles: p,
        cooling,
    })
}

fn scalar<T: hdf5::H5Type>(
    path: &Path,
    g: &hdf5::Group,
    group: &str,
    name: &str,
    class: Class,
) -> Result<T> {
    let object = format!("/{group}/{name}");
    let attr = g
        .attr(name)
        .map_err(|_| bad(path, &object, "attribute missing".to_string()))?;
    check_class(path, &object, attr.dtype(), class)?;
    if attr.size() != 1 {
        return Err(bad(
            path,
            &object,
            format!("holds {} values, expected one", attr.size()),
        ));
    }
    let v: Vec<T> = attr.read_raw().map_err(|e| h5err(path, &object, e))?;
    v.into_iter()
        .next()
        .ok_or_else(|| bad(path, &object, "holds no value".to_string()))
}

fn read_star_header(path: &Path, g: &hdf5::Group) -> Result<SphHeader> {
    let f = |name: &str| scalar::<f64>(path, g, "StarSPH", name, Class::Float);
    let i = |name: &str| -> Result<i32> {
        let v = scalar::<i64>(path, g, "StarSPH", name, Class::Integer)?;
        i32::try_from(v).map_err(|_| {
            bad(
                path,
                &format!("/StarSPH/{name}"),
                format!("{v} does not fit a 32-bit integer"),
            )
        })
    };
    Ok(SphHeader {
        nnopt: i("nnopt")?,
        hco: f("hco")?,
        hfloor: f("hfloor")?,
        sep0: f("sep0")?,
        tf: f("tf")?,
        dtout: f("dtout")?,
        nout: i("nout")?,
        nit: i("nit")?,
        t: f("t")?,
        nav: i("nav")?,
        alpha: f("alpha")?,
        beta: f("beta")?,
        tjumpahead: f("tjumpahead")?,
        ngr: i("ngr")?,
        nrelax: i("nrelax")?,
        trelax: f("trelax")?,
        dt: f("dt")?,
        omega2: f("omega2")?,
        erad: f("erad")?,
        ndisplace: i("ndisplace")?,
        displacex: f("displacex")?,
        displacey: f("displacey")?,
        displacez: f("displacez")?,
    })
}

/// Reads the datasets of `PartType0`, checking each against the particle count `n`.
struct Fields<'a> {
    path: &'a Path,
    g: &'a hdf5::Group,
    n: usize,
}

impl Fields<'_> {
    /// The dataset `name` with its shape checked (`width` columns, or one dimension for
    /// `width == 1`), `None` when it is absent and not `required`.
    fn open(
        &self,
        name: &str,
        width: usize,
        class: Class,
        required: bool,
    ) -> Result<Option<hdf5::Dataset>> {
        let object = format!("/PartType0/{name}");
        if !self.g.link_exists(name) {
            return if required {
                Err(bad(self.path, &object, "dataset missing".to_string()))
            } else {
                Ok(None)
            };
        }
        let d = self
            .g
            .dataset(name)
            .map_err(|e| h5err(self.path, &object, e))?;
        check_class(self.path, &object, d.dtype(), class)?;
        let shape = d.shape();
        let expected: Vec<usize> = if width == 1 {
            vec![self.n]
        } else {
            vec![self.n, width]
        };
        if shape != expected {
            let rows = shape.first().copied().unwrap_or(0);
            let message = if shape.len() == expected.len() && rows != self.n {
                format!(
                    "has {rows} rows, but Header/NumPart_ThisFile[0] says {} particles",
                    self.n
                )
            } else {
                format!("has shape {shape:?}, expected {expected:?}")
            };
            return Err(bad(self.path, &object, message));
        }
        Ok(Some(d))
    }

    fn f64s(&self, name: &str, required: bool) -> Result<Option<Vec<f64>>> {
        let Some(d) = self.open(name, 1, Class::Float, required)? else {
            return Ok(None);
        };
        d.read_raw::<f64>()
            .map(Some)
            .map_err(|e| h5err(self.path, &format!("/PartType0/{name}"), e))
    }

    fn vec3(&self, name: &str, required: bool) -> Result<Option<Vec<Vec3>>> {
        let Some(d) = self.open(name, 3, Class::Float, required)? else {
            return Ok(None);
        };
        let flat = d
            .read_raw::<f64>()
            .map_err(|e| h5err(self.path, &format!("/PartType0/{name}"), e))?;
        Ok(Some(
            flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect(),
        ))
    }

    fn i32s(&self, name: &str) -> Result<Option<Vec<i32>>> {
        let object = format!("/PartType0/{name}");
        let Some(d) = self.open(name, 1, Class::Integer, false)? else {
            return Ok(None);
        };
        let wide = d
            .read_raw::<i64>()
            .map_err(|e| h5err(self.path, &object, e))?;
        wide.into_iter()
            .enumerate()
            .map(|(k, v)| {
                i32::try_from(v).map_err(|_| {
                    bad(
                        self.path,
                        &object,
                        format!("particle {k} (0-based): {v} does not fit a 32-bit integer"),
                    )
                })
            })
            .collect::<Result<Vec<i32>>>()
            .map(Some)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("starsph-hdf5-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    /// A snapshot with every field and header value distinct.
    fn sample(n: usize, cooling: bool) -> SphSnapshot {
        let mut p = Particles::zeroed(n);
        for i in 0..n {
            let x = i as f64;
            p.position[i] = [x * 0.5 - 1.0, -x / 3.0, 1e-3 * x];
            p.velocity[i] = [0.1 * x, 0.2, -0.3 * x];
            p.acceleration[i] = [x, -x, 0.5];
            p.mass[i] = 1.0 / (n as f64) + 1e-9 * x;
            p.smoothing_length[i] = 0.1 + 0.01 * x;
            p.density[i] = 2.0 + x;
            p.internal_energy[i] = 0.3 + x / 7.0;
            p.internal_energy_rate[i] = -x / 11.0;
            p.potential[i] = -1.0 - x;
            p.mean_molecular_weight[i] = 0.62;
            p.star[i] = (i % 3) as i32;
            p.velocity_divergence[i] = 1e-5 * x;
        }
        let header = SphHeader {
            nnopt: 48,
            hco: 0.01,
            hfloor: 1e-4,
            sep0: 3.5,
            tf: 10.0,
            dtout: 0.5,
            nout: 7,
            nit: 1234,
            t: 3.5,
            dt: 1e-3,
            omega2: 0.25,
            erad: 1e-7,
            ndisplace: 1,
            displacex: 0.1,
            displacey: -0.2,
            displacez: 0.3,
            ngr: 3,
            nrelax: 1,
            trelax: 2.0,
            ..SphHeader::default()
        };
        let cooling = cooling.then(|| Cooling {
            ueq: (0..n).map(|i| i as f64 * 0.25).collect(),
            tthermal: (0..n).map(|i| 1.0 + i as f64).collect(),
        });
        SphSnapshot {
            header,
            particles: p,
            cooling,
        }
    }

    #[test]
    fn sph_to_hdf5_to_sph_is_byte_identical() {
        let dir = scratch("round");
        for cooling in [false, true] {
            let sph = dir.join("a.sph");
            crate::io::sph::write(&sph, &sample(17, cooling)).unwrap();
            let h5 = dir.join("a.hdf5");
            write(&h5, &crate::io::sph::read(&sph).unwrap()).unwrap();
            let back = dir.join("b.sph");
            crate::io::sph::write(&back, &read(&h5).unwrap()).unwrap();
            assert_eq!(std::fs::read(&sph).unwrap(), std::fs::read(&back).unwrap());
        }
        // No temporary file is left beside the outputs.
        let mut names: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["a.hdf5", "a.sph", "b.sph"]);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn header_and_units_are_written() {
        let dir = scratch("header");
        let h5 = dir.join("s.h5");
        write(&h5, &sample(5, false)).unwrap();
        let f = hdf5::File::open(&h5).unwrap();
        let h = f.group("Header").unwrap();
        let counts: Vec<u64> = h.attr("NumPart_ThisFile").unwrap().read_raw().unwrap();
        assert_eq!(counts, [5, 0, 0, 0, 0, 0]);
        let time: f64 = h.attr("Time").unwrap().read_scalar().unwrap();
        assert_eq!(time, 3.5);
        let u = f.group("Units").unwrap();
        let length: f64 = u.attr("UnitLength_in_cm").unwrap().read_scalar().unwrap();
        assert_eq!(length, units::SOLAR_RADIUS_CM);
        let ids: Vec<u64> = f
            .dataset("PartType0/ParticleIDs")
            .unwrap()
            .read_raw()
            .unwrap();
        assert_eq!(ids, [1, 2, 3, 4, 5]);
        assert_eq!(f.dataset("PartType0/Coordinates").unwrap().shape(), [5, 3]);
        let support: Vec<f64> = f
            .dataset("PartType0/SmoothingLength")
            .unwrap()
            .read_raw()
            .unwrap();
        assert_eq!(
            support[3],
            2.0 * sample(5, false).particles.smoothing_length[3]
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// Writes a sample file, lets `damage` change it, and returns the error of reading it.
    fn read_damaged(name: &str, damage: impl FnOnce(&hdf5::File)) -> String {
        let dir = scratch(name);
        let h5 = dir.join("bad.hdf5");
        write(&h5, &sample(6, false)).unwrap();
        {
            let f = hdf5::File::open_rw(&h5).unwrap();
            damage(&f);
            f.close().unwrap();
        }
        let e = read(&h5).unwrap_err();
        assert!(matches!(e, Error::Hdf5 { .. }), "{e:?}");
        let text = e.to_string();
        assert!(text.contains("bad.hdf5"), "{text}");
        std::fs::remove_dir_all(&dir).unwrap();
        text
    }

    #[test]
    fn point_masses_are_part_type_5() {
        let dir = scratch("ptype5");
        let h5 = dir.join("pm.hdf5");
        let snap = sample(5, false);
        let mut pm = PointMasses::new();
        pm.push([1.0, 2.0, 3.0], [0.5, 0.0, -0.5], 1.4, 0.05);
        pm.push([-1.0, 0.0, 0.0], [0.0; 3], 0.6, 0.02);
        write_with_point_masses(&h5, &snap, &pm).unwrap();
        {
            let f = hdf5::File::open(&h5).unwrap();
            let h = f.group("Header").unwrap();
            let counts: Vec<u64> = h.attr("NumPart_ThisFile").unwrap().read_raw().unwrap();
            assert_eq!(counts, [5, 0, 0, 0, 0, 2]);
            let total: Vec<u32> = h.attr("NumPart_Total").unwrap().read_raw().unwrap();
            assert_eq!(total, [5, 0, 0, 0, 0, 2]);
            let g = f.group("PartType5").unwrap();
            let m: Vec<f64> = g.dataset("Masses").unwrap().read_raw().unwrap();
            assert_eq!(m, [1.4, 0.6]);
            let h: Vec<f64> = g.dataset("SmoothingLength").unwrap().read_raw().unwrap();
            assert_eq!(h, [0.1, 0.04]);
            let x: Vec<f64> = g.dataset("Coordinates").unwrap().read_raw().unwrap();
            assert_eq!(x, [1.0, 2.0, 3.0, -1.0, 0.0, 0.0]);
            let v: Vec<f64> = g.dataset("Velocities").unwrap().read_raw().unwrap();
            assert_eq!(v[..3], [0.5, 0.0, -0.5]);
            let ids: Vec<u64> = g.dataset("ParticleIDs").unwrap().read_raw().unwrap();
            assert_eq!(ids, [6, 7]);
        }
        // The gas reads back as it was; without point masses there is no PartType5.
        assert_eq!(read(&h5).unwrap().particles, snap.particles);
        write(&h5, &snap).unwrap();
        assert!(hdf5::File::open(&h5).unwrap().group("PartType5").is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn missing_dataset_is_named() {
        let e = read_damaged("missing", |f| f.unlink("PartType0/Density").unwrap());
        assert!(e.contains("/PartType0/Density: dataset missing"), "{e}");
        let e = read_damaged("nogroup", |f| f.unlink("PartType0").unwrap());
        assert!(e.contains("/PartType0: group missing"), "{e}");
    }

    #[test]
    fn without_the_starsph_group_the_header_is_the_default_at_the_file_time() {
        let dir = scratch("nostarsph");
        let h5 = dir.join("g.hdf5");
        let snap = sample(4, false);
        write(&h5, &snap).unwrap();
        {
            let f = hdf5::File::open_rw(&h5).unwrap();
            f.unlink("StarSPH").unwrap();
            f.group("PartType0").unwrap().unlink("StarTag").unwrap();
        }
        let back = read(&h5).unwrap();
        assert_eq!(back.header.t, snap.header.t);
        assert_eq!(back.header.nnopt, SphHeader::default().nnopt);
        assert_eq!(back.particles.star, [0; 4]);
        assert_eq!(back.particles.position, snap.particles.position);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn wrong_length_type_or_shape_is_named() {
        let e = read_damaged("short", |f| {
            let g = f.group("PartType0").unwrap();
            g.unlink("Masses").unwrap();
            g.new_dataset::<f64>().shape(5).create("Masses").unwrap();
        });
        assert!(e.contains("/PartType0/Masses: has 5 rows"), "{e}");
        assert!(e.contains("says 6 particles"), "{e}");
        let e = read_damaged("type", |f| {
            let g = f.group("PartType0").unwrap();
            g.unlink("SmoothingLength").unwrap();
            g.new_dataset::<i32>()
                .shape(6)
                .create("SmoothingLength")
                .unwrap();
        });
        assert!(e.contains("/PartType0/SmoothingLength: holds"), "{e}");
        assert!(e.contains("expected floating-point numbers"), "{e}");
        let e = read_damaged("shape", |f| {
            let g = f.group("PartType0").unwrap();
            g.unlink("Velocities").unwrap();
            g.new_dataset::<f64>()
                .shape(6)
                .create("Velocities")
                .unwrap();
        });
        assert!(e.contains("/PartType0/Velocities: has shape [6]"), "{e}");
        let e = read_damaged("count", |f| {
            let h = f.group("Header").unwrap();
            h.delete_attr("NumPart_ThisFile").unwrap();
            h.new_attr::<u64>()
                .shape(6)
                .create("NumPart_ThisFile")
                .unwrap()
                .write_raw(&[7u64, 0, 0, 0, 0, 0])
                .unwrap();
        });
        assert!(e.contains("/PartType0/Coordinates: has 6 rows"), "{e}");
        let e = read_damaged("huge", |f| {
            let h = f.group("Header").unwrap();
            h.delete_attr("NumPart_ThisFile").unwrap();
            h.new_attr::<u64>()
                .shape(6)
                .create("NumPart_ThisFile")
                .unwrap()
                .write_raw(&[1u64 << 40, 0, 0, 0, 0, 0])
                .unwrap();
        });
        assert!(
            e.contains("/Header/NumPart_ThisFile: gas particle count"),
            "{e}"
        );
        let e = read_damaged("attr", |f| {
            f.group("StarSPH").unwrap().delete_attr("nnopt").unwrap();
        });
        assert!(e.contains("/StarSPH/nnopt: attribute missing"), "{e}");
    }

    #[test]
    fn not_hdf5_is_an_error_naming_the_file() {
        let dir = scratch("nothdf5");
        let path = dir.join("x.hdf5");
        std::fs::write(&path, "this is text").unwrap();
        let e = read(&path).unwrap_err().to_string();
        assert!(
            e.contains("x.hdf5") && e.contains("not a readable HDF5 file"),
            "{e}"
        );
        let e = read(&dir.join("none.hdf5")).unwrap_err();
        assert!(matches!(e, Error::Io { .. }), "{e:?}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
