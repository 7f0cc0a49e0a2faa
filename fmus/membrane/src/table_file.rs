//! Reading and writing [`MechanicsTables`] as text: the one place in this crate that does I/O.
//!
//! Format (`membrane-tables 1`), UTF-8, one record per line, numbers in Rust's shortest
//! round-trip `f64` formatting (so a written table reads back bit-identical):
//! ```text
//! membrane-tables 1
//! contact <Frictionless|NoSlip>
//! limit <eta_limit> <p_limit>
//! spec <depth_min> <depth_max> <n_depth> <radius_max> <n_radius> <eta_min> <eta_max> <n_eta> <substeps>
//! free                      # then n_eta lines: eta  p/eta^3  v/eta
//! contact-grid              # then n_depth*n_radius lines, D outer: D/R  a/R  ln(p)  v
//! end
//! ```
//! Node derivatives of the interpolants are recomputed when reading (they are deterministic).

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
    writeln!(w, "membrane-tables 1").map_err(io_err)?;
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
    let ((l0, l1), (a0, a1)) = tables.contact.ln_p.extent();
    for i in 0..nx {
        for j in 0..ny {
            let d = (l0 + (l1 - l0) * i as f64 / (nx - 1) as f64).exp();
            let a = a0 + (a1 - a0) * j as f64 / (ny - 1) as f64;
            writeln!(w, "{d:?} {a:?} {:?} {:?}", lp[i * ny + j], v[i * ny + j]).map_err(io_err)?;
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
    if next()?.trim() != "membrane-tables 1" {
        return Err(bad("header (expected `membrane-tables 1`)"));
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
    let (mut lp, mut vv) = (Vec::new(), Vec::new());
    for _ in 0..spec.n_depth * spec.n_radius {
        let v = nums(&next()?, 0)?;
        if v.len() != 4 {
            return Err(bad("contact row"));
        }
        lp.push(v[2]);
        vv.push(v[3]);
    }
    if next()?.trim() != "end" {
        return Err(bad("missing `end`"));
    }
    let h_eta = (spec.eta_max - spec.eta_min) / (spec.n_eta - 1) as f64;
    let l0 = spec.depth_min.ln();
    let hl = (spec.depth_max.ln() - l0) / (spec.n_depth - 1) as f64;
    let ha = spec.radius_max / (spec.n_radius - 1) as f64;
    Ok(MechanicsTables {
        free: FreeTable {
            p_over_eta3: Cubic1::new(spec.eta_min, h_eta, f),
            v_over_eta: Cubic1::new(spec.eta_min, h_eta, g),
            eta_limit: lim[0],
            p_limit: lim[1],
        },
        contact: ContactTable {
            contact,
            ln_p: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, lp),
            v: Bicubic::new(l0, hl, spec.n_depth, 0.0, ha, spec.n_radius, vv),
        },
        spec,
    })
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
