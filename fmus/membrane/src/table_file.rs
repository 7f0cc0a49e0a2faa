//! Reading and writing [`MechanicsTables`] as text (`membrane-tables 2`, read back
//! bit-identical) and in a binary form ([`write_tables_binary`], [`read_tables_binary`], what
//! an FMU instance reads at initialization): the one place in this crate that does I/O. Both
//! formats, record by record: `docs/membrane.md`.

/// File name of the no-slip contact tables in text form: what `Membrane.fmu` and
/// `Controller.fmu` ship under `resources/` (for people and other readers), and what the
/// monolithic runner reads from them. One definition for the FMUs and the importer.
pub const NO_SLIP_TABLES: &str = "membrane-noslip.tables";
/// File name of the frictionless contact tables, text form.
pub const FRICTIONLESS_TABLES: &str = "membrane-frictionless.tables";
/// The no-slip tables in the binary form the FMU instances read ([`read_tables_binary`]).
pub const NO_SLIP_TABLES_BINARY: &str = "membrane-noslip.tables.bin";
/// The frictionless tables in binary form.
pub const FRICTIONLESS_TABLES_BINARY: &str = "membrane-frictionless.tables.bin";

use std::io::{BufRead, Write};
use std::path::Path;

use crate::error::MembraneError;
use crate::interp::{Bicubic, Cubic1};
use crate::physical::Contact;
use crate::tables::{ContactTable, FreeTable, MechanicsTables, TableSpec};

fn io_err(e: std::io::Error) -> MembraneError {
    MembraneError::TableFile(e.to_string())
}

/// Write `tables` to `w` in the format above.
pub fn write_tables(tables: &MechanicsTables, mut w: impl Write) -> Result<(), MembraneError> {
    let s = &tables.spec;
    writeln!(w, "membrane-tables 2").map_err(io_err)?;
    writeln!(w, "contact {:?}", tables.contact.contact).map_err(io_err)?;
    writeln!(
        w,
        "limit {:?} {:?}",
        tables.free.eta_limit, tables.free.p_limit
    )
    .map_err(io_err)?;
    writeln!(
        w,
        "spec {:?} {:?} {} {:?} {} {:?} {:?} {} {}",
        s.depth_min,
        s.depth_max,
        s.n_depth,
        s.radius_max,
        s.n_radius,
        s.eta_min,
        s.eta_max,
        s.n_eta,
        s.substeps
    )
    .map_err(io_err)?;
    writeln!(w, "free").map_err(io_err)?;
    let f = tables.free.p_over_eta3.samples();
    let g = tables.free.v_over_eta.samples();
    let h = (s.eta_max - s.eta_min) / (s.n_eta - 1) as f64;
    for i in 0..f.len() {
        writeln!(w, "{:?} {:?} {:?}", s.eta_min + h * i as f64, f[i], g[i]).map_err(io_err)?;
    }
    writeln!(w, "contact-grid").map_err(io_err)?;
    let (nx, ny, lp) = tables.contact.ln_p.samples();
    let (_, _, v) = tables.contact.v.samples();
    let (_, _, kt) = tables.contact.kt.samples();
    let ((l0, l1), (a0, a1)) = tables.contact.ln_p.extent();
    for i in 0..nx {
        for j in 0..ny {
            let d = (l0 + (l1 - l0) * i as f64 / (nx - 1) as f64).exp();
            let a = a0 + (a1 - a0) * j as f64 / (ny - 1) as f64;
            let k = i * ny + j;
            writeln!(w, "{d:?} {a:?} {:?} {:?} {:?}", lp[k], v[k], kt[k]).map_err(io_err)?;
        }
    }
    writeln!(w, "end").map_err(io_err)?;
    Ok(())
}

/// Read tables written by [`write_tables`].
pub fn read_tables(r: impl BufRead) -> Result<MechanicsTables, MembraneError> {
    let bad = |what: &str| MembraneError::TableFile(format!("malformed table file: {what}"));
    let mut lines = r.lines();
    let mut next = || -> Result<String, MembraneError> {
        lines
            .next()
            .ok_or_else(|| bad("unexpected end"))?
            .map_err(io_err)
    };
    let nums = |line: &str, skip: usize| -> Result<Vec<f64>, MembraneError> {
        line.split_whitespace()
            .skip(skip)
            .map(|t| t.parse::<f64>().map_err(|_| bad(line)))
            .collect()
    };
    match next()?.trim() {
        "membrane-tables 2" => {}
        "membrane-tables 1" => return Err(bad(OLD_VERSION)),
        _ => return Err(bad("header (expected `membrane-tables 2`)")),
    }
    let contact = match next()?.trim() {
        "contact Frictionless" => Contact::Frictionless,
        "contact NoSlip" => Contact::NoSlip,
        other => return Err(bad(other)),
    };
    let lim = nums(&next()?, 1)?;
    let sp = nums(&next()?, 1)?;
    if lim.len() != 2 || sp.len() != 9 {
        return Err(bad("limit/spec line"));
    }
    let spec = TableSpec {
        depth_min: sp[0],
        depth_max: sp[1],
        n_depth: sp[2] as usize,
        radius_max: sp[3],
        n_radius: sp[4] as usize,
        eta_min: sp[5],
        eta_max: sp[6],
        n_eta: sp[7] as usize,
        substeps: sp[8] as usize,
    };
    if next()?.trim() != "free" {
        return Err(bad("missing `free` section"));
    }
    let (mut f, mut g) = (Vec::new(), Vec::new());
    for _ in 0..spec.n_eta {
        let v = nums(&next()?, 0)?;
        if v.len() != 3 {
            return Err(bad("free row"));
        }
        f.push(v[1]);
        g.push(v[2]);
    }
    if next()?.trim() != "contact-grid" {
        return Err(bad("missing `contact-grid` section"));
    }
    let (mut lp, mut vv, mut kt) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..spec.n_depth * spec.n_radius {
        let v = nums(&next()?, 0)?;
        if v.len() != 5 {
            return Err(bad("contact row"));
        }
        lp.push(v[2]);
        vv.push(v[3]);
        kt.push(v[4]);
    }
    if next()?.trim() != "end" {
        return Err(bad("missing `end`"));
    }
    assemble(contact, (lim[0], lim[1]), spec, [f, g, lp, vv, kt])
}

/// What a version-1 table file (before the tangential stiffness K) gets.
const OLD_VERSION: &str = "version 1 (without the tangential stiffness K of issue #15): regenerate it (fmu-pack writes the tables of an FMU, `membrane::table_file::save` any other)";

/// The tables from their samples (free p/eta^3, v/eta; contact ln p, v, K) on the grid of
/// `spec`.
fn assemble(
    contact: Contact,
    limit: (f64, f64),
    spec: TableSpec,
    [f, g, lp, vv, kt]: [Vec<f64>; 5],
) -> Result<MechanicsTables, MembraneError> {
    if spec.n_eta < 5 || spec.n_depth < 5 || spec.n_radius < 5 {
        return Err(MembraneError::TableFile(
            "malformed table file: every table axis needs at least 5 nodes".into(),
        ));
    }
    let h_eta = (spec.eta_max - spec.eta_min) / (spec.n_eta - 1) as f64;
    let l0 = spec.depth_min.ln();
    let hl = (spec.depth_max.ln() - l0) / (spec.n_depth - 1) as f64;
    let ha = spec.radius_max / (spec.n_radius - 1) as f64;
    Ok(MechanicsTables {
        free: FreeTable {
            p_over_eta3: Cubic1::new(spec.eta_min, h_eta, f),
            v_over_eta: Cubic1::new(spec.eta_min, h_eta, g),
            eta_limit: limit.0,
            p_limit: limit.1,
        },
        contact: ContactTable {
            contact,
            ln_p: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, lp),
            v: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, vv),
            kt: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, kt),
        },
        spec,
    })
}

/// Header of the binary form.
const BINARY_MAGIC: &[u8] = b"membrane-tables-bin 2\n";
/// Header of the version-1 binary form, refused with [`OLD_VERSION`].
const BINARY_MAGIC_V1: &[u8] = b"membrane-tables-bin 1\n";

/// Write `tables` in the binary form (see the module doc).
pub fn write_tables_binary(
    tables: &MechanicsTables,
    mut w: impl Write,
) -> Result<(), MembraneError> {
    let s = &tables.spec;
    let mut out = BINARY_MAGIC.to_vec();
    out.push(match tables.contact.contact {
        Contact::Frictionless => 0,
        Contact::NoSlip => 1,
    });
    let f64s = |out: &mut Vec<u8>, xs: &[f64]| {
        for x in xs {
            out.extend_from_slice(&x.to_le_bytes());
        }
    };
    f64s(&mut out, &[tables.free.eta_limit, tables.free.p_limit]);
    f64s(&mut out, &[s.depth_min, s.depth_max]);
    out.extend_from_slice(&(s.n_depth as u64).to_le_bytes());
    f64s(&mut out, &[s.radius_max]);
    out.extend_from_slice(&(s.n_radius as u64).to_le_bytes());
    f64s(&mut out, &[s.eta_min, s.eta_max]);
    out.extend_from_slice(&(s.n_eta as u64).to_le_bytes());
    out.extend_from_slice(&(s.substeps as u64).to_le_bytes());
    f64s(&mut out, tables.free.p_over_eta3.samples());
    f64s(&mut out, tables.free.v_over_eta.samples());
    f64s(&mut out, tables.contact.ln_p.samples().2);
    f64s(&mut out, tables.contact.v.samples().2);
    f64s(&mut out, tables.contact.kt.samples().2);
    w.write_all(&out).map_err(io_err)
}

/// Read tables written by [`write_tables_binary`]; a short, long or foreign input is an error.
pub fn read_tables_binary(bytes: &[u8]) -> Result<MechanicsTables, MembraneError> {
    let bad = |what: &str| MembraneError::TableFile(format!("malformed binary table file: {what}"));
    if bytes.starts_with(BINARY_MAGIC_V1) {
        return Err(bad(OLD_VERSION));
    }
    let body = bytes
        .strip_prefix(BINARY_MAGIC)
        .ok_or_else(|| bad("header (expected `membrane-tables-bin 2`)"))?;
    let (&c, mut rest) = body.split_first().ok_or_else(|| bad("unexpected end"))?;
    let contact = match c {
        0 => Contact::Frictionless,
        1 => Contact::NoSlip,
        _ => return Err(bad("contact model byte")),
    };
    // The header: 2 + 2 + 1 + 1 + 1 + 2 + 1 + 1 eight-byte words.
    let mut words = [[0u8; 8]; 11];
    for w in &mut words {
        let (head, tail) = rest
            .split_first_chunk::<8>()
            .ok_or_else(|| bad("unexpected end"))?;
        *w = *head;
        rest = tail;
    }
    let real = |k: usize| f64::from_le_bytes(words[k]);
    let count = |k: usize| usize::try_from(u64::from_le_bytes(words[k])).map_err(|_| bad("count"));
    let limit = (real(0), real(1));
    let (depth_min, depth_max, n_depth) = (real(2), real(3), count(4)?);
    let (radius_max, n_radius) = (real(5), count(6)?);
    let (eta_min, eta_max, n_eta, substeps) = (real(7), real(8), count(9)?, count(10)?);
    let spec = TableSpec {
        depth_min,
        depth_max,
        n_depth,
        radius_max,
        n_radius,
        eta_min,
        eta_max,
        n_eta,
        substeps,
    };
    let grid = n_depth
        .checked_mul(n_radius)
        .ok_or_else(|| bad("grid size"))?;
    let expected = (2 * n_eta + 3 * grid) * 8;
    if rest.len() != expected {
        return Err(bad(&format!(
            "{} bytes of samples, the grid needs {expected}",
            rest.len()
        )));
    }
    let mut take = |n: usize| -> Vec<f64> {
        let (head, tail) = rest.split_at(n * 8);
        rest = tail;
        head.chunks_exact(8)
            .map(|b| f64::from_le_bytes(b.try_into().expect("chunks of 8")))
            .collect()
    };
    let samples = [take(n_eta), take(n_eta), take(grid), take(grid), take(grid)];
    assemble(contact, limit, spec, samples)
}

/// Write `tables` to the file at `path`.
pub fn save(tables: &MechanicsTables, path: &Path) -> Result<(), MembraneError> {
    let file = std::fs::File::create(path)
        .map_err(|e| MembraneError::TableFile(format!("{}: {e}", path.display())))?;
    let mut w = std::io::BufWriter::new(file);
    write_tables(tables, &mut w)?;
    w.flush().map_err(io_err)
}

/// Read tables from the file at `path`.
pub fn load(path: &Path) -> Result<MechanicsTables, MembraneError> {
    let file = std::fs::File::open(path)
        .map_err(|e| MembraneError::TableFile(format!("{}: {e}", path.display())))?;
    read_tables(std::io::BufReader::new(file))
}
