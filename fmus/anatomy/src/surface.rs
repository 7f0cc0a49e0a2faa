//! The patient's own head-and-neck surface, from a mesh file (STL, PLY or OBJ), in place of
//! the generated head of [`crate::mesh`] (`docs/surface.md`).
//!
//! Data flow: the file's bytes ([`parse`]; the caller reads the file and names it in the
//! error) -> triangles with the vertices welded by exact position and checked (some
//! triangles, finite vertices, closed: every edge shared by exactly two triangles) ->
//! [`register`]: the file's axes to the model frame ([`Axes`]), scaled and moved so that its
//! bounding box has the generated head's breadth (Table 6-1), left-right and AP centre and
//! top, and split into the part the skull carries and the part link C2 carries ([`SPLIT`])
//! -> a [`HeadNeckMesh`], cast on as the generated one is.
//!
//! A file in the model frame whose box is the generated head's (the generated head written
//! out, [`write_ply`]) is registered by the identity, bit for bit.

use crate::mesh::{HeadNeckMesh, TriMesh};
use nalgebra::Vector3;
use std::collections::HashMap;
use std::io::Cursor;

/// The file formats read, by the kept crates `stl_io` (ASCII and binary STL, f32), `ply-rs-bw`
/// (ASCII and binary PLY, float or double) and `tobj` (OBJ, read as f64; faces of more than
/// three corners are fanned into triangles).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    Stl,
    Ply,
    Obj,
}

impl Format {
    /// The format of a file name by its extension (`.stl`, `.ply`, `.obj`, any case).
    pub fn of(name: &str) -> Option<Format> {
        let ext = name.rsplit_once('.')?.1.to_ascii_lowercase();
        match ext.as_str() {
            "stl" => Some(Format::Stl),
            "ply" => Some(Format::Ply),
            "obj" => Some(Format::Obj),
            _ => None,
        }
    }
}

/// How the file's axes lie (the model frame, Fig. 6-2: x left-right, y caudal-cranial, z
/// posterior-anterior; right-handed, so x points to the patient's left).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Axes {
    /// Already the model frame.
    #[default]
    Model,
    /// RAS (x right, y anterior, z superior: FreeSurfer, MNE, most MRI surfaces): model
    /// `(x, y, z) = (-x, z, y)`, a rotation (determinant +1), so outward stays outward.
    Ras,
}

impl Axes {
    /// The FMU parameter's code (0 model, 1 RAS).
    pub fn code(self) -> i32 {
        match self {
            Axes::Model => 0,
            Axes::Ras => 1,
        }
    }

    pub fn from_code(code: i32) -> Option<Axes> {
        match code {
            0 => Some(Axes::Model),
            1 => Some(Axes::Ras),
            _ => None,
        }
    }

    fn to_model(self, v: Vector3<f64>) -> Vector3<f64> {
        match self {
            Axes::Model => v,
            Axes::Ras => Vector3::new(-v.x, v.z, v.y),
        }
    }
}

/// Why a mesh file is refused. The caller names the file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SurfaceError {
    #[error("not a readable {format:?} file: {reason}")]
    Parse { format: Format, reason: String },
    #[error("it has no triangles")]
    NoTriangles,
    #[error("vertex {index} is not finite")]
    NotFinite { index: usize },
    #[error("face {face} refers to vertex {index}, of {count}")]
    BadIndex {
        face: usize,
        index: usize,
        count: usize,
    },
    #[error("it is not closed: {open} edges are not shared by exactly two triangles, the first from ({:.6}, {:.6}, {:.6}) to ({:.6}, {:.6}, {:.6}) in the file's units; the surface must be watertight", .from[0], .from[1], .from[2], .to[0], .to[1], .to[2])]
    NotClosed {
        open: usize,
        from: [f64; 3],
        to: [f64; 3],
    },
    #[error("it has no breadth (all vertices at one left-right position)")]
    Flat,
}

/// The height (m, model frame, after registration) below which the surface is the neck,
/// carried by link C2: the occipital condyle, the C1-skull joint (Table 6-4, 123.5 mm), where
/// the skull link begins. Hits on the neck part below the C3-C2 joint go to the lower neck,
/// as on the generated neck ([`crate::mesh`]).
pub const SPLIT: f64 = 0.1235;

/// Vertices and triangles (vertex indices) as a file gives them.
type Soup = (Vec<[f64; 3]>, Vec<[usize; 3]>);

/// The triangles of a mesh file, welded and checked (module note), in the file's frame and
/// units.
pub fn parse(bytes: &[u8], format: Format) -> Result<TriMesh, SurfaceError> {
    let parse_error = |reason: String| SurfaceError::Parse { format, reason };
    let (vertices, faces): Soup = match format {
        Format::Stl => {
            let m = stl_io::read_stl(&mut Cursor::new(bytes))
                .map_err(|e| parse_error(e.to_string()))?;
            (
                m.vertices.iter().map(|v| v.0.map(f64::from)).collect(),
                m.faces.iter().map(|f| f.vertices).collect(),
            )
        }
        Format::Ply => read_ply(bytes).map_err(parse_error)?,
        Format::Obj => {
            let options = tobj::LoadOptions {
                triangulate: true,
                single_index: false,
                ignore_points: true,
                ignore_lines: true,
            };
            let (models, _) = tobj::load_obj_buf(&mut Cursor::new(bytes), &options, |_| {
                Err(tobj::LoadError::OpenFileFailed)
            })
            .map_err(|e| parse_error(e.to_string()))?;
            let mut vertices = Vec::new();
            let mut faces = Vec::new();
            for m in &models {
                let first = vertices.len();
                vertices.extend(m.mesh.positions.chunks_exact(3).map(|p| [p[0], p[1], p[2]]));
                faces.extend(
                    m.mesh
                        .indices
                        .chunks_exact(3)
                        .map(|t| [0, 1, 2].map(|k| first + t[k] as usize)),
                );
            }
            (vertices, faces)
        }
    };
    checked(vertices, faces)
}

/// The vertices and triangles of a PLY file: element `vertex` with `x`, `y`, `z`, element
/// `face` with a list `vertex_indices` (or `vertex_index`).
fn read_ply(bytes: &[u8]) -> Result<Soup, String> {
    use ply_rs_bw::ply::Property;
    let parser = ply_rs_bw::parser::Parser::<ply_rs_bw::ply::DefaultElement>::new();
    let ply = parser
        .read_ply(&mut Cursor::new(bytes))
        .map_err(|e| e.to_string())?;
    let scalar = |p: Option<&Property>| -> Option<f64> {
        Some(match p? {
            Property::Float(v) => f64::from(*v),
            Property::Double(v) => *v,
            Property::Char(v) => f64::from(*v),
            Property::UChar(v) => f64::from(*v),
            Property::Short(v) => f64::from(*v),
            Property::UShort(v) => f64::from(*v),
            Property::Int(v) => f64::from(*v),
            Property::UInt(v) => f64::from(*v),
            _ => return None,
        })
    };
    let mut vertices = Vec::new();
    for (k, v) in ply.payload.get("vertex").into_iter().flatten().enumerate() {
        let c = ["x", "y", "z"].map(|n| scalar(v.get(n)));
        match c {
            [Some(x), Some(y), Some(z)] => vertices.push([x, y, z]),
            _ => return Err(format!("vertex {k} has no scalar x, y and z")),
        }
    }
    let mut faces = Vec::new();
    for (k, f) in ply.payload.get("face").into_iter().flatten().enumerate() {
        let list = f.get("vertex_indices").or_else(|| f.get("vertex_index"));
        let corners: Vec<i64> = match list {
            Some(Property::ListInt(l)) => l.iter().map(|&i| i64::from(i)).collect(),
            Some(Property::ListUInt(l)) => l.iter().map(|&i| i64::from(i)).collect(),
            Some(Property::ListShort(l)) => l.iter().map(|&i| i64::from(i)).collect(),
            Some(Property::ListUShort(l)) => l.iter().map(|&i| i64::from(i)).collect(),
            Some(Property::ListChar(l)) => l.iter().map(|&i| i64::from(i)).collect(),
            Some(Property::ListUChar(l)) => l.iter().map(|&i| i64::from(i)).collect(),
            _ => return Err(format!("face {k} has no integer list vertex_indices")),
        };
        if corners.iter().any(|&i| i < 0) {
            return Err(format!("face {k} has a negative vertex index"));
        }
        // A polygon of more than three corners: a fan from its first corner.
        for w in 1..corners.len().saturating_sub(1) {
            faces.push([corners[0], corners[w], corners[w + 1]].map(|i| i as usize));
        }
    }
    Ok((vertices, faces))
}

/// A [`TriMesh`] of `vertices` and `faces`: indices in range, vertices finite, vertices at the
/// same position (bit for bit: STL repeats them per triangle) made one, triangles with two
/// corners at one point dropped (they cannot be hit), then some triangles left and closed.
fn checked(vertices: Vec<[f64; 3]>, faces: Vec<[usize; 3]>) -> Result<TriMesh, SurfaceError> {
    let count = vertices.len();
    for (face, f) in faces.iter().enumerate() {
        if let Some(&index) = f.iter().find(|&&i| i >= count) {
            return Err(SurfaceError::BadIndex { face, index, count });
        }
    }
    if let Some(index) = vertices
        .iter()
        .position(|v| !v.iter().all(|x| x.is_finite()))
    {
        return Err(SurfaceError::NotFinite { index });
    }
    let mut welded: Vec<Vector3<f64>> = Vec::new();
    let mut by_position: HashMap<[u64; 3], u32> = HashMap::new();
    let map: Vec<u32> = vertices
        .iter()
        .map(|v| {
            *by_position.entry(v.map(f64::to_bits)).or_insert_with(|| {
                welded.push(Vector3::from(*v));
                (welded.len() - 1) as u32
            })
        })
        .collect();
    let triangles: Vec<[u32; 3]> = faces
        .iter()
        .map(|f| f.map(|i| map[i]))
        .filter(|[a, b, c]| a != b && b != c && c != a)
        .collect();
    if triangles.is_empty() {
        return Err(SurfaceError::NoTriangles);
    }
    let mesh = TriMesh {
        vertices: welded,
        triangles,
    };
    let open = open_edges(&mesh);
    if let Some(&(a, b)) = open.first() {
        let p = |i: u32| mesh.vertices[i as usize].into();
        return Err(SurfaceError::NotClosed {
            open: open.len(),
            from: p(a),
            to: p(b),
        });
    }
    Ok(mesh)
}

/// The edges (vertex pairs, smaller index first, in the order first met) not shared by
/// exactly two triangles.
pub fn open_edges(mesh: &TriMesh) -> Vec<(u32, u32)> {
    let mut uses: HashMap<(u32, u32), (usize, usize)> = HashMap::new();
    for t in &mesh.triangles {
        for e in 0..3 {
            let (a, b) = (t[e], t[(e + 1) % 3]);
            let n = uses.len();
            uses.entry((a.min(b), a.max(b))).or_insert((0, n)).0 += 1;
        }
    }
    let mut open: Vec<((u32, u32), usize)> = uses
        .into_iter()
        .filter(|(_, (n, _))| *n != 2)
        .map(|(e, (_, first))| (e, first))
        .collect();
    open.sort_by_key(|&(_, first)| first);
    open.into_iter().map(|(e, _)| e).collect()
}

/// The box the generated head and neck ([`HeadNeckMesh::thesis`]) fill: `(lo, hi)`, m.
fn generated_box() -> (Vector3<f64>, Vector3<f64>) {
    let g = HeadNeckMesh::thesis();
    bounding_box(g.head.vertices.iter().chain(&g.neck.vertices))
}

fn bounding_box<'a>(vs: impl Iterator<Item = &'a Vector3<f64>>) -> (Vector3<f64>, Vector3<f64>) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for v in vs {
        lo = lo.inf(v);
        hi = hi.sup(v);
    }
    (lo, hi)
}

/// How a surface was registered: `model = scale * (axes applied to file) + shift`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    pub scale: f64,
    pub shift: Vector3<f64>,
    /// The file's breadth (left-right extent), in its units.
    pub breadth: f64,
}

/// The mesh `file` (from [`parse`]) registered to the chain as the generated head is (module
/// note; `docs/surface.md`):
/// 1. `axes` to the model frame;
/// 2. scaled uniformly so that its breadth (the left-right extent of its box) is the generated
///    head's, Table 6-1's 152 mm (so the file's unit does not matter);
/// 3. moved so that its box's left-right and AP centres and its top are the generated head's
///    (0 and 10 mm, 305 mm);
/// 4. split at [`SPLIT`]: a file of several connected surfaces gives each whole surface to
///    the skull if the mean height of its vertices is above it, else to link C2 (the
///    generated head and neck written out are two: the head ellipsoid and the neck tube);
///    a file of one surface gives each triangle to the skull if its centroid is above it.
///
/// A scale of exactly 1 and zero shifts leave the vertices as they are, bit for bit.
pub fn register(file: &TriMesh, axes: Axes) -> Result<(HeadNeckMesh, Registration), SurfaceError> {
    let vertices: Vec<Vector3<f64>> = file.vertices.iter().map(|v| axes.to_model(*v)).collect();
    let (lo, hi) = bounding_box(vertices.iter());
    let (glo, ghi) = generated_box();
    let breadth = hi.x - lo.x;
    // (Finite: the vertices are.)
    if breadth <= 0.0 {
        return Err(SurfaceError::Flat);
    }
    let scale = (ghi.x - glo.x) / breadth;
    let centre = |lo: f64, hi: f64| 0.5 * (lo + hi);
    let shift = Vector3::new(
        centre(glo.x, ghi.x) - scale * centre(lo.x, hi.x),
        ghi.y - scale * hi.y,
        centre(glo.z, ghi.z) - scale * centre(lo.z, hi.z),
    );
    let vertices: Vec<Vector3<f64>> = vertices
        .into_iter()
        .map(|mut v| {
            if scale != 1.0 {
                v *= scale;
            }
            for i in 0..3 {
                if shift[i] != 0.0 {
                    v[i] += shift[i];
                }
            }
            v
        })
        .collect();
    let on_skull = skull_triangles(&vertices, &file.triangles);
    let part = |head: bool| {
        let mut index: HashMap<u32, u32> = HashMap::new();
        let mut mesh = TriMesh {
            vertices: Vec::new(),
            triangles: Vec::new(),
        };
        for (t, _) in file
            .triangles
            .iter()
            .zip(&on_skull)
            .filter(|(_, &s)| s == head)
        {
            let t = t.map(|i| {
                *index.entry(i).or_insert_with(|| {
                    mesh.vertices.push(vertices[i as usize]);
                    (mesh.vertices.len() - 1) as u32
                })
            });
            mesh.triangles.push(t);
        }
        mesh
    };
    let mesh = HeadNeckMesh {
        shape: crate::mesh::Shape::default(),
        head: part(true),
        neck: part(false),
    };
    Ok((
        mesh,
        Registration {
            scale,
            shift,
            breadth,
        },
    ))
}

/// Per triangle, whether the skull carries it ([`register`] step 4).
fn skull_triangles(vertices: &[Vector3<f64>], triangles: &[[u32; 3]]) -> Vec<bool> {
    let component = components(vertices.len(), triangles);
    let count = component.iter().copied().max().map_or(0, |m| m + 1);
    let centroid = |t: &[u32; 3]| t.iter().map(|&i| vertices[i as usize].y).sum::<f64>() / 3.0;
    if count <= 1 {
        return triangles.iter().map(|t| centroid(t) >= SPLIT).collect();
    }
    let mut sum = vec![(0.0, 0usize); count];
    let mut seen = vec![false; vertices.len()];
    for t in triangles {
        for &i in t {
            if !std::mem::replace(&mut seen[i as usize], true) {
                let c = &mut sum[component[i as usize]];
                c.0 += vertices[i as usize].y;
                c.1 += 1;
            }
        }
    }
    triangles
        .iter()
        .map(|t| {
            let (s, n) = sum[component[t[0] as usize]];
            s / n as f64 >= SPLIT
        })
        .collect()
}

/// The connected component of each vertex (triangles sharing a vertex are connected),
/// numbered from 0 in the order first met; unused vertices get their own.
fn components(n: usize, triangles: &[[u32; 3]]) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for t in triangles {
        let a = root(&mut parent, t[0] as usize);
        for &j in &t[1..] {
            let b = root(&mut parent, j as usize);
            if a != b {
                parent[b] = a;
            }
        }
    }
    let mut number = HashMap::new();
    (0..n)
        .map(|i| {
            let r = root(&mut parent, i);
            let k = number.len();
            *number.entry(r).or_insert(k)
        })
        .collect()
}

/// [`parse`] then [`register`].
pub fn load(
    bytes: &[u8],
    format: Format,
    axes: Axes,
) -> Result<(HeadNeckMesh, Registration), SurfaceError> {
    register(&parse(bytes, format)?, axes)
}

/// The head and neck of `mesh` as one mesh (head triangles first), e.g. to write out.
pub fn joined(mesh: &HeadNeckMesh) -> TriMesh {
    let mut out = mesh.head.clone();
    let first = out.vertices.len() as u32;
    out.vertices.extend(&mesh.neck.vertices);
    out.triangles
        .extend(mesh.neck.triangles.iter().map(|t| t.map(|i| i + first)));
    out
}

/// `mesh` as an ASCII PLY file with double coordinates written to round-trip exactly.
pub fn write_ply(mesh: &TriMesh) -> String {
    use std::fmt::Write as _;
    let mut s = format!(
        "ply\nformat ascii 1.0\ncomment cradle\nelement vertex {}\nproperty double x\nproperty double y\nproperty double z\nelement face {}\nproperty list uchar int vertex_indices\nend_header\n",
        mesh.vertices.len(),
        mesh.triangles.len()
    );
    for v in &mesh.vertices {
        let _ = writeln!(s, "{:?} {:?} {:?}", v.x, v.y, v.z);
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "3 {} {} {}", t[0], t[1], t[2]);
    }
    s
}

/// `mesh` as an OBJ file with coordinates written to round-trip exactly (read as f64).
pub fn write_obj(mesh: &TriMesh) -> String {
    use std::fmt::Write as _;
    let mut s = String::from("# cradle\no surface\n");
    for v in &mesh.vertices {
        let _ = writeln!(s, "v {:?} {:?} {:?}", v.x, v.y, v.z);
    }
    for t in &mesh.triangles {
        let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
    }
    s
}

/// `mesh` as a binary STL file (f32 coordinates: rounded).
pub fn write_stl(mesh: &TriMesh) -> Vec<u8> {
    let f = |v: &Vector3<f64>| stl_io::Vector::new([v.x as f32, v.y as f32, v.z as f32]);
    let triangles: Vec<stl_io::Triangle> = mesh
        .triangles
        .iter()
        .map(|t| {
            let [a, b, c] = t.map(|i| mesh.vertices[i as usize]);
            stl_io::Triangle {
                normal: f(&(b - a).cross(&(c - a)).normalize()),
                vertices: [f(&a), f(&b), f(&c)],
            }
        })
        .collect();
    let mut out = Vec::new();
    stl_io::write_stl(&mut out, triangles.iter()).expect("writing to a Vec does not fail");
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::actuator::thesis_layout;
    use crate::mesh::contacts;
    use crate::neck::{Coordinates, HeadNeck};
    use crate::pose::Pose;

    #[test]
    fn the_split_is_the_condyle() {
        assert_eq!(SPLIT, crate::neck::C1_SKULL_POINT.y);
    }

    #[test]
    fn the_generated_head_and_neck_are_closed() {
        // Every edge of the head ellipsoid and of the capped neck tube shared by exactly two
        // triangles, once the pole's copies are one vertex (as a file reader welds them).
        let g = HeadNeckMesh::thesis();
        for part in [&g.head, &g.neck] {
            let bytes = write_ply(part);
            parse(bytes.as_bytes(), Format::Ply).unwrap();
        }
    }

    /// The contacts on `mesh` at the poses the back-shape tests use.
    fn contacts_at(mesh: &HeadNeckMesh) -> Vec<[crate::mesh::Contact; 8]> {
        let m = HeadNeck::thesis();
        let layout = thesis_layout();
        [
            (Pose::zeros(), Coordinates::zeros()),
            (
                Pose::new(0.01, -0.01, -0.05, -0.007, 0.006, 0.002),
                Coordinates::new(0.002, -0.003, 0.02, -0.03, 0.05),
            ),
        ]
        .iter()
        .map(|(pb, q)| contacts(&m, mesh, &layout, pb, q).unwrap())
        .collect()
    }

    #[test]
    fn the_generated_head_written_to_ply_and_obj_reads_back_with_its_contacts() {
        // The generated head and neck written out in f64 and read back: registered by the
        // identity (scale 1, no shift), split into the same two parts (the ellipsoid's mean
        // height 190 mm is above the condyle's 123.5 mm, the tube's 70 mm below), and the
        // contacts equal the built-in mesh's bit for bit.
        let g = HeadNeckMesh::thesis();
        let file = joined(&g);
        let expected = contacts_at(&g);
        for (text, format) in [
            (write_ply(&file), Format::Ply),
            (write_obj(&file), Format::Obj),
        ] {
            let (read, reg) = load(text.as_bytes(), format, Axes::Model).unwrap();
            assert_eq!(reg.scale, 1.0, "{format:?}");
            assert_eq!(reg.shift, Vector3::zeros(), "{format:?}");
            assert_eq!(read.head.triangles.len(), g.head.triangles.len());
            assert_eq!(read.neck.triangles.len(), g.neck.triangles.len());
            assert_eq!(contacts_at(&read), expected, "{format:?}");
        }
    }

    #[test]
    fn the_generated_head_written_to_stl_reads_back_as_itself() {
        // STL holds f32, and the generated head's vertices lie on the f32 grid
        // ([`HeadNeckMesh::generate`]): the read-back registers by the identity and its
        // contacts are the built-in head's, bit for bit.
        let g = HeadNeckMesh::thesis();
        let file = joined(&g);
        assert!(file
            .vertices
            .iter()
            .all(|v| v.iter().all(|&x| x as f32 as f64 == x)));
        let (read, reg) = load(&write_stl(&file), Format::Stl, Axes::Model).unwrap();
        assert_eq!(reg.scale, 1.0);
        assert_eq!(reg.shift, Vector3::zeros());
        assert_eq!(read.head.triangles.len(), g.head.triangles.len());
        assert_eq!(read.neck.triangles.len(), g.neck.triangles.len());
        assert_eq!(contacts_at(&read), contacts_at(&g));
    }

    #[test]
    fn ras_axes_scale_and_shift_register_to_the_generated_box() {
        // The generated head and neck taken to RAS in millimetres (model (x, y, z) = RAS
        // (-x, z, y), times 1000) and moved: registered back to the generated box within
        // round-off, scale 1/1000.
        let g = HeadNeckMesh::thesis();
        let mut file = joined(&g);
        for v in &mut file.vertices {
            *v = Vector3::new(-v.x, v.z, v.y) * 1000.0 + Vector3::new(5.0, -20.0, 40.0);
        }
        // Reversed winding stays outward: the map is a reflection of x composed with a swap
        // of y and z (a rotation).
        let (read, reg) = register(&file, Axes::Ras).unwrap();
        assert!((reg.scale - 1e-3).abs() < 1e-15);
        let (lo, hi) = bounding_box(read.head.vertices.iter().chain(&read.neck.vertices));
        let (glo, ghi) = generated_box();
        assert!((lo - glo).norm() < 1e-12 && (hi - ghi).norm() < 1e-12);
        assert_eq!(read.head.triangles.len(), g.head.triangles.len());
    }

    #[test]
    fn a_single_surface_is_split_at_the_condyle() {
        // The head ellipsoid alone (one surface): triangles with centroids above 123.5 mm on
        // the skull, the rest (down to its bottom at 75 mm) on C2.
        let g = HeadNeckMesh::thesis();
        let (read, _) = register(&g.head, Axes::Model).unwrap();
        assert!(read.head.vertices.iter().all(|v| v.y >= SPLIT - 0.02));
        assert!(!read.neck.triangles.is_empty());
        assert!(read.neck.vertices.iter().all(|v| v.y <= SPLIT + 0.02));
        assert_eq!(
            read.head.triangles.len() + read.neck.triangles.len(),
            g.head.triangles.len()
        );
    }

    #[test]
    fn a_base_plate_inside_the_surface_is_an_error_not_a_contact() {
        // A1's base plate moved to the neck axis, inside the tube: its axis leaves the tube
        // first (the outward normal along the axis), which is no contact.
        let g = HeadNeckMesh::thesis();
        let mut layout = thesis_layout();
        layout[0].base = Vector3::new(0.0, layout[0].base.y, layout[0].base.z);
        let r = contacts(
            &HeadNeck::thesis(),
            &g,
            &layout,
            &Pose::zeros(),
            &Coordinates::zeros(),
        );
        assert_eq!(r.unwrap_err(), crate::mesh::MeshError::Inside("a1_neg"));
    }

    #[test]
    fn bad_meshes_are_refused() {
        let g = HeadNeckMesh::thesis();
        // No triangles: a PLY with vertices only.
        let mut empty = g.head.clone();
        empty.triangles.clear();
        assert_eq!(
            parse(write_ply(&empty).as_bytes(), Format::Ply),
            Err(SurfaceError::NoTriangles)
        );
        // One triangle removed: its three edges are each used once.
        let mut open = g.head.clone();
        open.triangles.remove(100);
        match parse(write_obj(&open).as_bytes(), Format::Obj) {
            Err(SurfaceError::NotClosed { open, .. }) => assert_eq!(open, 3),
            other => panic!("{other:?}"),
        }
        // A vertex at infinity.
        let mut inf = g.head.clone();
        inf.vertices[5].x = f64::INFINITY;
        assert!(parse(write_ply(&inf).as_bytes(), Format::Ply).is_err());
        // Not a mesh at all.
        assert!(matches!(
            parse(b"hello", Format::Ply),
            Err(SurfaceError::Parse { .. })
        ));
        assert_eq!(Format::of("a/b/Head.STL"), Some(Format::Stl));
        assert_eq!(Format::of("head.vtk"), None);
    }
}
