//! What `cradle check` says about a scenario's own surface (`surface` column,
//! `docs/surface.md`): per actuator, whether its axis meets the surface with the patient at
//! rest in the device and where, beside the nominal head's contact (the mesh of the `back` column). Computed in process
//! with the patient crate, as the Anatomy FMU computes it.

use std::fmt::Write as _;

use anatomy::actuator::{Actuator, COUNT};
use patient::model::BASE_GAP;
use patient::{MembraneModel, Membranes, Parameters, Patient};

use master::scenario::{Scenario, Surface, SurfaceInfo};

/// Reads and registers the mesh file `path` (RAS axes or the model's) with the anatomy's
/// reader; the error is one line naming the file.
pub fn read_mesh(
    path: &std::path::Path,
    ras: bool,
) -> Result<(anatomy::mesh::HeadNeckMesh, anatomy::surface::Registration), String> {
    let shown = path.display();
    let format = anatomy::surface::Format::of(&path.to_string_lossy())
        .ok_or_else(|| format!("{shown}: not a mesh file name (.stl, .ply or .obj)"))?;
    let bytes = std::fs::read(path).map_err(|e| format!("{shown}: {e}"))?;
    let axes = if ras {
        anatomy::surface::Axes::Ras
    } else {
        anatomy::surface::Axes::Model
    };
    anatomy::surface::load(&bytes, format, axes).map_err(|e| format!("{shown}: {e}"))
}

/// The [`master::scenario::ReadSurface`] of cradle: [`read_mesh`]'s scale and triangle counts.
pub fn read(path: &std::path::Path, ras: bool) -> Result<SurfaceInfo, String> {
    let (mesh, reg) = read_mesh(path, ras)?;
    Ok(SurfaceInfo {
        scale: reg.scale,
        triangles: (mesh.head.triangles.len(), mesh.neck.triangles.len()),
    })
}

/// The registered mesh of a scenario's surface.
pub fn mesh(surface: &Surface) -> Result<anatomy::mesh::HeadNeckMesh, String> {
    read_mesh(&surface.path, surface.ras).map(|(m, _)| m)
}

/// The report's lines for scenario `s` (empty without a surface), or why the surface cannot
/// be read (one line naming the file).
pub fn report(s: &Scenario) -> Result<String, String> {
    let Some(surface) = &s.surface else {
        return Ok(String::new());
    };
    let parameters = Parameters {
        neck_length_scale: s.patient.neck_length_scale,
        back: crate::monolithic::back_shape(s),
        ..Parameters::default()
    };
    let membranes = Membranes::table_5_7(&MembraneModel::Geometric).map_err(|e| e.to_string())?;
    let generated = Patient::new(membranes, parameters).map_err(|e| e.to_string())?;
    let (mesh, reg) = read_mesh(&surface.path, surface.ras)?;
    let triangles = (mesh.head.triangles.len(), mesh.neck.triangles.len());
    let own = generated.with_surface(mesh);
    let (g, o) = (generated.meetings(), own.meetings());
    let mut out = String::new();
    let _ = writeln!(
        out,
        "scenario `{}`: surface {} ({} axes, scale {:.6} m per file unit; {} triangles on the skull, {} on C2), at rest in the device:",
        s.name,
        surface.path.display(),
        if surface.ras { "RAS" } else { "model" },
        reg.scale,
        triangles.0,
        triangles.1
    );
    let mm = |v: &nalgebra::Vector3<f64>| {
        format!("({:.1}, {:.1}, {:.1}) mm", v.x * 1e3, v.y * 1e3, v.z * 1e3)
    };
    for i in 0..COUNT {
        let name = Actuator::ALL[i].name();
        let line = match &o[i] {
            Ok(c) => format!(
                "meets the {} at {}, {:.1} mm from its base plate ({:+.1} mm beyond the nominal {:.0} mm gap), surface inclination {:.1} deg",
                link_name(c.geometry.link),
                mm(&c.point),
                c.stroke * 1e3,
                (c.stroke - BASE_GAP) * 1e3,
                BASE_GAP * 1e3,
                c.inclination.to_degrees()
            ),
            Err(anatomy::mesh::MeshError::Inside(_)) => {
                "its base plate is inside the surface (the axis leaves it first)".to_string()
            }
            Err(_) => "misses the surface".to_string(),
        };
        let nominal = match &g[i] {
            Ok(c) => format!(
                "nominal head: {}, inclination {:.1} deg",
                mm(&c.point),
                c.inclination.to_degrees()
            ),
            Err(_) => "nominal head: misses".into(),
        };
        let _ = writeln!(out, "  {name}: {line}; {nominal}");
    }
    let meets = o
        .iter()
        .filter(|c| {
            c.as_ref()
                .is_ok_and(|c| c.inclination <= std::f64::consts::FRAC_PI_2)
        })
        .count();
    let _ = writeln!(
        out,
        "  {meets} of {COUNT} actuators meet the surface; Fig. 5-3's back-contact inclinations: a4 12.5 deg, a5 18.8 deg"
    );
    Ok(out)
}

fn link_name(link: anatomy::Link) -> &'static str {
    match link {
        anatomy::Link::Skull => "skull",
        anatomy::Link::C2 => "neck (C2)",
        anatomy::Link::LowerNeck => "lower neck",
        _ => "neck",
    }
}
