//! A parametric head-and-neck surface and the contact points of the actuators on it, found by
//! casting each actuator's axis onto the posed surface (Section 7-5-1b, Fig. 7-2) with the
//! Moller-Trumbore ray-triangle intersection (ref. 75).
//!
//! The thesis imports a generic head model (ref. 74) scaled to its dimensions; that mesh is not
//! available, so the surface is generated here:
//! * head: an ellipsoid, breadth 152 mm (Table 6-1), AP length 190 mm and height 230 mm
//!   (assumptions for a median male), centred at `(0, 190, 10) mm`, carried by the skull;
//! * neck: an elliptic cylinder around the cervical spine, 120 mm wide and 110 mm deep,
//!   centred at `z = 0`, from `y = -30 mm` to `y = 170 mm` (assumptions), closed by flat caps,
//!   carried rigidly by link C2 (the neck is really a deformable tube; for the contacts it
//!   moves with C2).
//!
//! Both are closed surfaces, as a patient's own surface from a file must be
//! ([`crate::surface`], which can take the generated one's place).
//!
//! All Table 5-2 points lie within 10 mm of this surface.
//!
//! Data flow: layout (device frame) + body offset + `q` -> rays in the body frame -> each ray
//! taken into the reference coordinates of the head and neck parts (inverse link motion) ->
//! nearest hit -> [`Contact`] (an [`ActuatorGeometry`] for the equilibrium, plus the surface
//! normal). A hit on the neck below the C3-C2 joint is assigned to the lower-neck link.
//!
//! The nearest hit is found by testing every triangle ([`TriMesh::cast`], [`contacts`]) or,
//! with the same result bit for bit, through a bounding-volume hierarchy built once per mesh
//! ([`Bvh`], [`FastMesh`], [`FastMesh::contacts`]).

use crate::actuator::{Actuator, ActuatorGeometry, Placement, COUNT};
use crate::neck::{Coordinates, HeadNeck, Link, C3_C2_POINT};
use crate::pose::{transform_from_pose, Pose};
use nalgebra::Vector3;

/// Moller-Trumbore ray-triangle intersection (ref. 75): the ray parameter `t > 0` with
/// `origin + t dir` inside the triangle, and the barycentric `(u, v)`.
pub fn ray_triangle(
    origin: &Vector3<f64>,
    dir: &Vector3<f64>,
    v0: &Vector3<f64>,
    v1: &Vector3<f64>,
    v2: &Vector3<f64>,
) -> Option<(f64, f64, f64)> {
    const EPS: f64 = 1e-14;
    let e1 = v1 - v0;
    let e2 = v2 - v0;
    let p = dir.cross(&e2);
    let det = e1.dot(&p);
    if det.abs() < EPS {
        return None; // parallel to the plane, or a degenerate triangle
    }
    let inv = 1.0 / det;
    let s = origin - v0;
    let u = s.dot(&p) * inv;
    if !(0.0..=1.0).contains(&u) {
        return None;
    }
    let qv = s.cross(&e1);
    let v = dir.dot(&qv) * inv;
    if v < 0.0 || u + v > 1.0 {
        return None;
    }
    let t = e2.dot(&qv) * inv;
    (t > EPS).then_some((t, u, v))
}

/// The two parts of the surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Part {
    Head,
    Neck,
}

/// A triangle mesh of one part, in reference coordinates (`q = 0`), outward-oriented.
#[derive(Debug, Clone, PartialEq)]
pub struct TriMesh {
    pub vertices: Vec<Vector3<f64>>,
    pub triangles: Vec<[u32; 3]>,
}

/// Nearest hit of a ray on a mesh.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Ray parameter (distance for a unit direction).
    pub t: f64,
    /// Hit point.
    pub point: Vector3<f64>,
    /// Outward unit normal of the triangle hit.
    pub normal: Vector3<f64>,
}

impl TriMesh {
    /// Nearest intersection of the ray with the mesh (brute force over all triangles).
    pub fn cast(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        self.nearest(origin, dir)
            .map(|(t, k)| self.hit(origin, dir, t, k))
    }

    /// The ray parameter and index of the triangle [`TriMesh::cast`] hits: the smallest `t`,
    /// the first triangle among equal `t`.
    fn nearest(&self, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<(f64, usize)> {
        let mut best: Option<(f64, usize)> = None;
        for (k, tri) in self.triangles.iter().enumerate() {
            let [a, b, c] = tri.map(|i| self.vertices[i as usize]);
            if let Some((t, _, _)) = ray_triangle(origin, dir, &a, &b, &c) {
                if best.is_none_or(|(bt, _)| t < bt) {
                    best = Some((t, k));
                }
            }
        }
        best
    }

    /// The hit at ray parameter `t` on triangle `k`.
    fn hit(&self, origin: &Vector3<f64>, dir: &Vector3<f64>, t: f64, k: usize) -> Hit {
        let [a, b, c] = self.triangles[k].map(|i| self.vertices[i as usize]);
        Hit {
            t,
            point: origin + t * dir,
            normal: (b - a).cross(&(c - a)).normalize(),
        }
    }

    /// Orient every triangle so that its normal points away from `inside(centroid)`.
    fn orient(&mut self, inside: impl Fn(&Vector3<f64>) -> Vector3<f64>) {
        for tri in &mut self.triangles {
            let [a, b, c] = tri.map(|i| self.vertices[i as usize]);
            let n = (b - a).cross(&(c - a));
            let centroid = (a + b + c) / 3.0;
            if n.dot(&(centroid - inside(&centroid))) < 0.0 {
                tri.swap(1, 2);
            }
        }
    }
}

/// Largest number of triangles in a leaf of a [`Bvh`].
const LEAF: usize = 8;

/// An axis-aligned box `(lo, hi)`, raw (no margin).
type Aabb = (Vector3<f64>, Vector3<f64>);

/// The union of boxes (exact: componentwise min and max).
#[cfg(test)]
fn union(boxes: impl Iterator<Item = Aabb>) -> Aabb {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for (a, b) in boxes {
        lo = lo.inf(&a);
        hi = hi.sup(&b);
    }
    (lo, hi)
}

/// The union of the boxes `boxes[k]` (`[lo, hi]` per component) of the triangles `tris`:
/// componentwise min and max (exact) on plain arrays, a loop the compiler vectorises.
fn union_of(boxes: &[[[f64; 3]; 2]], tris: &[usize]) -> Aabb {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for &k in tris {
        let [a, b] = &boxes[k];
        for i in 0..3 {
            lo[i] = lo[i].min(a[i]);
            hi[i] = hi[i].max(b[i]);
        }
    }
    (Vector3::from(lo), Vector3::from(hi))
}

/// A node's box widened by a margin against round-off (it must contain every hit point of
/// its triangles): 1e-9 m, far above the round-off of the slab test's `t` at these sizes
/// (0.1 m, ~1e-17 m).
fn widened((lo, hi): Aabb) -> Aabb {
    (lo.add_scalar(-1e-9), hi.add_scalar(1e-9))
}

/// A node of a [`Bvh`]: its box and either two children or a run of triangles.
#[derive(Debug, Clone, PartialEq)]
struct Node {
    /// The box with the margin ([`widened`]), as the cast tests it.
    lo: Vector3<f64>,
    hi: Vector3<f64>,
    /// The box without the margin: the exact min and max of its triangles' vertices.
    raw: Aabb,
    /// Children (indices into the nodes), or `None` for a leaf.
    children: Option<(usize, usize)>,
    /// Leaf: the range of [`Bvh::order`] holding its triangles.
    first: usize,
    count: usize,
}

/// A bounding-volume hierarchy (axis-aligned boxes, median split of the triangle centroids
/// along the longest axis of the node's box) over a [`TriMesh`], for [`TriMesh::cast`]
/// without testing every triangle: [`Bvh::cast`] gives the same hit bit for bit. Built for
/// one mesh ([`Bvh::new`]); casting on another mesh is a logic error (checked by the triangle
/// count only).
#[derive(Clone, PartialEq)]
pub struct Bvh {
    nodes: Vec<Node>,
    /// Triangle indices, grouped by leaf.
    order: Vec<usize>,
}

impl std::fmt::Debug for Bvh {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "Bvh({} triangles, {} nodes)",
            self.order.len(),
            self.nodes.len()
        )
    }
}

impl Bvh {
    pub fn new(mesh: &TriMesh) -> Self {
        let n = mesh.triangles.len();
        let mut bvh = Bvh {
            nodes: Vec::with_capacity(2 * n.div_ceil(LEAF)),
            order: (0..n).collect(),
        };
        // Per triangle: its box and its centroid. A node's box is the union of its
        // triangles' boxes, i.e. the box of their vertices exactly (min and max are exact).
        let mut boxes = Vec::with_capacity(n);
        let mut centroids = Vec::with_capacity(n);
        for tri in &mesh.triangles {
            let [a, b, c] = tri.map(|i| mesh.vertices[i as usize]);
            let (lo, hi) = (a.inf(&b).inf(&c), a.sup(&b).sup(&c));
            boxes.push([[lo.x, lo.y, lo.z], [hi.x, hi.y, hi.z]]);
            let m = (a + b + c) / 3.0;
            centroids.push([m.x, m.y, m.z]);
        }
        let mut keys = Vec::with_capacity(n);
        bvh.build(&boxes, &centroids, &mut keys, 0, n);
        bvh
    }

    /// Builds the node over `order[first..first + count]`; returns its index. `keys` is
    /// scratch space.
    fn build(
        &mut self,
        boxes: &[[[f64; 3]; 2]],
        centroids: &[[f64; 3]],
        keys: &mut Vec<(f64, usize)>,
        first: usize,
        count: usize,
    ) -> usize {
        let tris = &self.order[first..first + count];
        let raw = union_of(boxes, tris);
        let (lo, hi) = widened(raw);
        let index = self.nodes.len();
        self.nodes.push(Node {
            lo,
            hi,
            raw,
            children: None,
            first,
            count,
        });
        if count > LEAF {
            let axis = (hi - lo).imax();
            let tris = &mut self.order[first..first + count];
            let half = count / 2;
            // The `half` triangles of smallest centroid go left: a partition (linear) rather
            // than a sort, since only the two sets matter (boxes, and the cast breaks ties by
            // the triangle index). Deterministic: the order is total, ties in the centroid
            // broken by the triangle index. (On (centroid, index) pairs in one array: the
            // comparisons read no other memory.)
            keys.clear();
            keys.extend(tris.iter().map(|&k| (centroids[k][axis], k)));
            keys.select_nth_unstable_by(half, |a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            for (slot, &(_, k)) in tris.iter_mut().zip(keys.iter()) {
                *slot = k;
            }
            let left = self.build(boxes, centroids, keys, first, half);
            let right = self.build(boxes, centroids, keys, first + half, count - half);
            self.nodes[index].children = Some((left, right));
        }
        index
    }

    /// The hierarchy of the mesh whose vertices are this one's with `y` replaced by `f(y)`
    /// (the same `f`, evaluated the same way, as applied to the vertices), without building it
    /// again: the same tree with each box's `y` extent mapped. Exact for a monotone `f` (e.g.
    /// `y + c`, `y * s`): rounding is monotone, so the min and max of the mapped vertices are
    /// the mapped min and max, bit for bit, and every box holds its triangles as a box built
    /// on the mapped mesh would ([`Bvh::cast`] then gives the brute-force hit, whatever the
    /// tree).
    pub fn map_y(&self, f: impl Fn(f64) -> f64) -> Bvh {
        let mut out = self.clone();
        for node in &mut out.nodes {
            let (mut lo, mut hi) = node.raw;
            let (a, b) = (f(lo.y), f(hi.y));
            (lo.y, hi.y) = (a.min(b), a.max(b));
            node.raw = (lo, hi);
            (node.lo, node.hi) = widened(node.raw);
        }
        out
    }

    /// Where the ray `origin + t dir` (`inv` = 1 / dir componentwise) enters node `n`'s box,
    /// or `None` if it misses it or the box lies wholly behind the origin. (A zero direction
    /// component gives infinite slabs; a NaN from `0 * inf` is dropped by `max`/`min`, which
    /// only widens the slab.)
    fn entry(&self, n: usize, origin: &Vector3<f64>, inv: &Vector3<f64>) -> Option<f64> {
        let node = &self.nodes[n];
        let (mut t0, mut t1) = (f64::NEG_INFINITY, f64::INFINITY);
        for i in 0..3 {
            let a = (node.lo[i] - origin[i]) * inv[i];
            let b = (node.hi[i] - origin[i]) * inv[i];
            t0 = t0.max(a.min(b));
            t1 = t1.min(a.max(b));
        }
        (t0 <= t1 && t1 >= 0.0).then_some(t0)
    }

    /// The same hit as [`TriMesh::cast`] on `mesh` (the mesh this was built for): the nearest
    /// `t`, the first triangle on ties (the tie is broken explicitly by the triangle index, so
    /// the order of the visit does not matter), every triangle tested with the same
    /// [`ray_triangle`]. A node is skipped only if the ray misses its box (it cannot hit its
    /// triangles) or enters it beyond the nearest hit found so far (its triangles' `t` would
    /// be larger and not replace it).
    pub fn cast(&self, mesh: &TriMesh, origin: &Vector3<f64>, dir: &Vector3<f64>) -> Option<Hit> {
        self.nearest(mesh, origin, dir)
            .map(|(t, k)| mesh.hit(origin, dir, t, k))
    }

    /// [`TriMesh::nearest`] through the hierarchy.
    fn nearest(
        &self,
        mesh: &TriMesh,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
    ) -> Option<(f64, usize)> {
        assert_eq!(
            self.order.len(),
            mesh.triangles.len(),
            "Bvh::cast on a mesh it was not built for"
        );
        if self.nodes.is_empty() {
            return None;
        }
        let inv = dir.map(|d| 1.0 / d);
        let mut best: Option<(f64, usize)> = None;
        let beyond =
            |entry: f64, best: &Option<(f64, usize)>| best.is_some_and(|(bt, _)| entry > bt);
        // Depth <= log2(triangles) + 1, and a visit pushes at most two: 64 slots suffice for
        // any mesh that fits in memory; a Vec only beyond (never, in practice).
        let mut stack: Vec<(usize, f64)> = Vec::with_capacity(64);
        if let Some(e) = self.entry(0, origin, &inv) {
            stack.push((0, e));
        }
        while let Some((n, e)) = stack.pop() {
            if beyond(e, &best) {
                continue;
            }
            let node = &self.nodes[n];
            match node.children {
                Some((l, r)) => {
                    let el = self.entry(l, origin, &inv);
                    let er = self.entry(r, origin, &inv);
                    // The nearer child is visited first (pushed last).
                    match (el, er) {
                        (Some(a), Some(b)) if a <= b => {
                            stack.push((r, b));
                            stack.push((l, a));
                        }
                        (Some(a), Some(b)) => {
                            stack.push((l, a));
                            stack.push((r, b));
                        }
                        (Some(a), None) => stack.push((l, a)),
                        (None, Some(b)) => stack.push((r, b)),
                        (None, None) => {}
                    }
                }
                None => {
                    for &k in &self.order[node.first..node.first + node.count] {
                        let [a, b, c] = mesh.triangles[k].map(|i| mesh.vertices[i as usize]);
                        if let Some((t, _, _)) = ray_triangle(origin, dir, &a, &b, &c) {
                            if best.is_none_or(|(bt, bk)| t < bt || (t == bt && k < bk)) {
                                best = Some((t, k));
                            }
                        }
                    }
                }
            }
        }
        best
    }
}

/// An ellipsoid with axes along x, y, z (m, reference coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Ellipsoid {
    pub centre: Vector3<f64>,
    /// Semi-axes along x, y, z.
    pub semi_axes: Vector3<f64>,
}

/// Segments around of an occiput ([`Shape::occiput`]): 256, so that its facets' slopes at the
/// back contacts are within 0.3 deg of the analytic surface's (64 segments: 2 deg).
pub const OCCIPUT_SEGMENTS: usize = 256;

/// Shape of the generated head and neck (all in m, reference coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shape {
    /// Centre of the head ellipsoid.
    pub head_centre: Vector3<f64>,
    /// Semi-axes of the head ellipsoid (x = half breadth, y = half height, z = half length).
    pub head_semi_axes: Vector3<f64>,
    /// Semi-axes of the neck cylinder in x and z.
    pub neck_semi_axes: (f64, f64),
    /// AP position of the neck axis.
    pub neck_z: f64,
    /// Bottom and top of the neck cylinder.
    pub neck_y: (f64, f64),
    /// A second ellipsoid carried by the skull whose outside adds to the head's
    /// (the head's surface is the outer of the two), meshed with [`OCCIPUT_SEGMENTS`]: a
    /// back of the head of another shape than the head ellipsoid's
    /// ([`crate::back::BackShape::Thesis`]). `None`: the head ellipsoid alone.
    pub occiput: Option<Ellipsoid>,
}

impl Default for Shape {
    /// See the module note: breadth from Table 6-1, the rest assumed.
    fn default() -> Self {
        Shape {
            head_centre: Vector3::new(0.0, 0.190, 0.010),
            head_semi_axes: Vector3::new(crate::neck::HEAD_BREADTH / 2.0, 0.115, 0.095),
            neck_semi_axes: (0.060, 0.055),
            neck_z: 0.0,
            neck_y: (-0.030, 0.170),
            occiput: None,
        }
    }
}

/// The head-and-neck surface.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadNeckMesh {
    pub shape: Shape,
    pub head: TriMesh,
    pub neck: TriMesh,
}

impl HeadNeckMesh {
    /// Generate the surface with `n` segments around (>= 8); the head gets `n / 2` latitude
    /// bands, the neck 8 rings. With an occiput ([`Shape::occiput`]) the head mesh holds both closed surfaces, the
    /// head ellipsoid's triangles first; a ray from outside meets the outer one first.
    pub fn generate(shape: Shape, n: usize) -> Self {
        let n = n.max(8);
        let mut head = ellipsoid_mesh(shape.head_centre, shape.head_semi_axes, n);
        if let Some(o) = shape.occiput {
            let more = ellipsoid_mesh(o.centre, o.semi_axes, OCCIPUT_SEGMENTS);
            let first = head.vertices.len() as u32;
            head.vertices.extend(more.vertices);
            head.triangles
                .extend(more.triangles.iter().map(|t| t.map(|i| i + first)));
        }
        let (ax, az) = shape.neck_semi_axes;
        let idx = |i: usize, j: usize| (i * n + j % n) as u32;
        let rings = 8;
        let mut neck = TriMesh {
            vertices: Vec::new(),
            triangles: Vec::new(),
        };
        for i in 0..=rings {
            let y = shape.neck_y.0 + (shape.neck_y.1 - shape.neck_y.0) * i as f64 / rings as f64;
            for j in 0..n {
                let lam = std::f64::consts::TAU * j as f64 / n as f64;
                neck.vertices.push(Vector3::new(
                    ax * lam.cos(),
                    y,
                    shape.neck_z + az * lam.sin(),
                ));
            }
        }
        for i in 0..rings {
            for j in 0..n {
                neck.triangles
                    .push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
                neck.triangles
                    .push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
        let nz = shape.neck_z;
        neck.orient(|p| Vector3::new(0.0, p.y, nz));
        // The tube's ends closed by fans about their centres (outward: -y at the bottom, +y at
        // the top), after the tube's triangles: a closed surface, as a file must be
        // ([`crate::surface`]). The top cap lies inside the head ellipsoid (at 170 mm it is
        // 15 mm inside it across, 28 mm along AP) and the bottom one 130 mm below the lowest
        // actuator, so a ray from outside meets the tube's side or the head first: no contact
        // is on a cap.
        let bottom = neck.vertices.len() as u32;
        neck.vertices
            .push(Vector3::new(0.0, shape.neck_y.0, shape.neck_z));
        neck.vertices
            .push(Vector3::new(0.0, shape.neck_y.1, shape.neck_z));
        for j in 0..n {
            neck.triangles.push([bottom, idx(0, j), idx(0, j + 1)]);
            neck.triangles
                .push([bottom + 1, idx(rings, j + 1), idx(rings, j)]);
        }
        // Every vertex on the f32 grid (a move of at most 6e-8 of a coordinate, 1.2e-8 m at
        // 0.2 m): an STL file, which stores f32, then holds the generated head exactly, and a
        // patient's surface read from it gives the built-in head's results bit for bit
        // ([`crate::surface`]).
        for v in head.vertices.iter_mut().chain(neck.vertices.iter_mut()) {
            *v = v.map(|x| x as f32 as f64);
        }
        HeadNeckMesh { shape, head, neck }
    }

    /// The default shape with 64 segments around (sagitta of the facets < 0.2 mm).
    pub fn thesis() -> Self {
        Self::generate(Shape::default(), 64)
    }
}

/// The closed surface of the ellipsoid with centre `c` and semi-axes `r`, `n` segments around
/// (longitude about y) and `n / 2` latitude bands, outward-oriented.
fn ellipsoid_mesh(c: Vector3<f64>, r: Vector3<f64>, n: usize) -> TriMesh {
    let nlat = n / 2;
    let mut head = TriMesh {
        vertices: Vec::new(),
        triangles: Vec::new(),
    };
    for i in 0..=nlat {
        let phi = -std::f64::consts::FRAC_PI_2 + std::f64::consts::PI * i as f64 / nlat as f64;
        // At the poles cos(phi) is exactly 0 (its f64 value, 6e-17, would put the pole's `n`
        // copies 1e-17 m apart): the pole is one point, and the surface closed.
        let cos_phi = if i == 0 || i == nlat { 0.0 } else { phi.cos() };
        for j in 0..n {
            let lam = std::f64::consts::TAU * j as f64 / n as f64;
            head.vertices.push(
                c + Vector3::new(
                    r.x * cos_phi * lam.cos(),
                    r.y * phi.sin(),
                    r.z * cos_phi * lam.sin(),
                ),
            );
        }
    }
    let idx = |i: usize, j: usize| (i * n + j % n) as u32;
    for i in 0..nlat {
        for j in 0..n {
            // Next to a pole one of the two is degenerate (two corners on the pole): the band
            // at the south pole keeps the fan triangle (pole, ring, ring), the band at the
            // north pole (ring, pole, ring).
            if i + 1 < nlat {
                head.triangles
                    .push([idx(i, j), idx(i + 1, j), idx(i + 1, j + 1)]);
            }
            if i > 0 {
                head.triangles
                    .push([idx(i, j), idx(i + 1, j + 1), idx(i, j + 1)]);
            }
        }
    }
    head.orient(|_| c);
    head
}

/// Where an actuator touches the posed head and neck.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Geometry for the equilibrium (body frame; contact in reference coordinates of `link`).
    pub geometry: ActuatorGeometry,
    /// Contact point, body frame.
    pub point: Vector3<f64>,
    /// Outward surface normal at the contact, body frame.
    pub normal: Vector3<f64>,
    /// Stroke: distance from the base plate to the contact along the axis, m.
    pub stroke: f64,
    /// Angle between the inward normal and the axis, rad: the inclination of the contact
    /// surface (Fig. 5-3's `theta` for the back pair).
    pub inclination: f64,
}

impl Contact {
    /// The contact of the actuator with base plate `base` and axis `axis` (body frame) at
    /// `point` with outward normal `normal` (body frame), `contact` its coordinates in the
    /// reference frame of `link`; the stroke and the inclination follow from them.
    pub fn on_axis(
        base: Vector3<f64>,
        axis: Vector3<f64>,
        (link, contact): (Link, Vector3<f64>),
        point: Vector3<f64>,
        normal: Vector3<f64>,
    ) -> Self {
        Contact {
            geometry: ActuatorGeometry {
                base,
                axis,
                link,
                contact,
            },
            point,
            normal,
            stroke: (point - base).dot(&axis),
            inclination: (-normal.dot(&axis)).clamp(-1.0, 1.0).acos(),
        }
    }
}

/// Why no contact was found.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeshError {
    #[error("the axis of actuator {0} misses the head and neck; the body offset or head pose is too large, or the layout does not face the head")]
    Miss(&'static str),
    #[error("the base plate of actuator {0} is inside the head and neck (its axis leaves the surface first); the body offset or head pose is too large, or the surface does not fit the device")]
    Inside(&'static str),
    #[error("body offset or q is not finite")]
    NotFinite,
}

/// Contact points of all actuators for a head at `q` on a body offset by `body_offset`
/// (the body's pose in the device frame, Section 7-5-1). The layout is in the device frame.
pub fn contacts(
    model: &HeadNeck,
    mesh: &HeadNeckMesh,
    layout: &[Placement; COUNT],
    body_offset: &Pose,
    q: &Coordinates,
) -> Result<[Contact; COUNT], MeshError> {
    contacts_by(model, layout, body_offset, q, |part, o, d| match part {
        Part::Head => mesh.head.cast(o, d),
        Part::Neck => mesh.neck.cast(o, d),
    })
}

/// The head and neck meshes of a [`HeadNeckMesh`] prepared for fast ray casting: a [`Bvh`]
/// each, built once per mesh ([`FastMesh::new`]).
#[derive(Debug, Clone, PartialEq)]
pub struct FastMesh {
    pub head: Bvh,
    pub neck: Bvh,
}

impl FastMesh {
    pub fn new(mesh: &HeadNeckMesh) -> Self {
        FastMesh {
            head: Bvh::new(&mesh.head),
            neck: Bvh::new(&mesh.neck),
        }
    }

    /// [`Bvh::map_y`] of the head's and the neck's hierarchies: for the mesh whose head
    /// vertices have `y` replaced by `head(y)` and neck vertices by `neck(y)`.
    pub fn map_y(&self, head: impl Fn(f64) -> f64, neck: impl Fn(f64) -> f64) -> FastMesh {
        FastMesh {
            head: self.head.map_y(head),
            neck: self.neck.map_y(neck),
        }
    }

    /// [`contacts`] with the accelerated cast on `mesh` (the mesh this was built for): the
    /// same algorithm (one body) and the same result bit for bit.
    pub fn contacts(
        &self,
        model: &HeadNeck,
        mesh: &HeadNeckMesh,
        layout: &[Placement; COUNT],
        body_offset: &Pose,
        q: &Coordinates,
    ) -> Result<[Contact; COUNT], MeshError> {
        contacts_by(model, layout, body_offset, q, |part, o, d| match part {
            Part::Head => self.head.cast(&mesh.head, o, d),
            Part::Neck => self.neck.cast(&mesh.neck, o, d),
        })
    }
}

/// [`contacts`] with the nearest hit on a part's reference mesh given by `cast`.
fn contacts_by(
    model: &HeadNeck,
    layout: &[Placement; COUNT],
    body_offset: &Pose,
    q: &Coordinates,
    cast: impl Fn(Part, &Vector3<f64>, &Vector3<f64>) -> Option<Hit>,
) -> Result<[Contact; COUNT], MeshError> {
    if !(body_offset.iter().all(|x| x.is_finite()) && q.iter().all(|x| x.is_finite())) {
        return Err(MeshError::NotFinite);
    }
    let hb_inv = transform_from_pose(body_offset).inverse();
    let s = model.forward(q);
    let g_skull = s.link_motion(Link::Skull.index());
    let g_c2 = s.link_motion(Link::C2.index());
    let g_low = s.link_motion(Link::LowerNeck.index());
    let mut out = Vec::with_capacity(COUNT);
    for (i, pl) in layout.iter().enumerate() {
        let base = hb_inv.transform_point(&pl.base.into()).coords;
        let axis = hb_inv.rotation * pl.axis;
        let cast = |g: &crate::pose::Transform, part: Part| {
            let gi = g.inverse();
            let o = gi.transform_point(&base.into()).coords;
            let d = gi.rotation * axis;
            cast(part, &o, &d)
        };
        let head = cast(&g_skull, Part::Head);
        let neck = cast(&g_c2, Part::Neck);
        let (link, hit, g) = match (head, neck) {
            (Some(h), Some(n)) if n.t < h.t => (Link::C2, n, g_c2),
            (Some(h), _) => (Link::Skull, h, g_skull),
            (None, Some(n)) => (Link::C2, n, g_c2),
            (None, None) => return Err(MeshError::Miss(Actuator::ALL[i].name())),
        };
        let point = g.transform_point(&hit.point.into()).coords;
        let normal = g.rotation * hit.normal;
        // The first crossing of an outward-oriented closed surface along the axis leaves it
        // (outward normal along the axis) only if the base plate is inside.
        if normal.dot(&axis) > 0.0 {
            return Err(MeshError::Inside(Actuator::ALL[i].name()));
        }
        let (link, contact) = if link == Link::C2 && hit.point.y < C3_C2_POINT.y {
            (
                Link::LowerNeck,
                g_low.inverse().transform_point(&point.into()).coords,
            )
        } else {
            (link, hit.point)
        };
        out.push(Contact::on_axis(base, axis, (link, contact), point, normal));
    }
    Ok(out.try_into().expect("one contact per actuator"))
}

/// The [`ActuatorGeometry`] of each contact.
pub fn geometry(contacts: &[Contact; COUNT]) -> [ActuatorGeometry; COUNT] {
    contacts.map(|c| c.geometry)
}

#[cfg(test)]
mod tests;
