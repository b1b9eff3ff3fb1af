//! Triangle setup, the edge-function scan and the resolve pass that turns face ids into barycentrics.
//! One z-buffer for any number of meshes; exact integer coverage, f32 depth test, f64 attributes.

use rayon::prelude::*;
use thiserror::Error;

/// Largest accepted image side in pixels.
pub const MAX_SIDE: usize = 1 << 15;

/// Sub-pixel precision of the coverage grid: vertices snap to 1/256 px, as GPUs do, so that edge
/// functions are exact integers and the fill rule is decided without rounding.
const SUB_BITS: u32 = 8;
const SUB: f64 = (1u32 << SUB_BITS) as f64;

/// Vertices further than this from the origin (pixels) would overflow the i64 edge functions; such
/// triangles are skipped. Only a vertex almost at the camera plane projects that far, and `near` keeps
/// those out anyway.
const GUARD: f64 = (1u32 << 20) as f64;

/// Rows wider than this get their span narrowed analytically before the per-pixel test; narrower ones are
/// cheaper to scan whole. Thin slanted triangles are the reason: their boxes are mostly empty.
const SPAN_MIN_WIDTH: i32 = 6;

#[derive(Debug, Error, PartialEq)]
pub enum RenderError {
    #[error("image size {width}x{height} is out of range (at most {MAX_SIDE} a side)")]
    Size { width: usize, height: usize },
    #[error("mesh {mesh}, face {face} refers to vertex {index}, but the mesh has {count} vertices")]
    FaceIndex {
        mesh: usize,
        face: usize,
        index: u32,
        count: usize,
    },
    #[error("{0} faces in total do not fit u32 face ids")]
    TooManyFaces(usize),
}

/// Options of a rasterization.
#[derive(Debug, Clone, PartialEq)]
pub struct RasterOptions {
    /// Triangles with any vertex at z <= near (or a non-finite coordinate) are skipped, not clipped:
    /// garments and bodies are never behind the camera here.
    pub near: f32,
    /// Split the image into bands on the current rayon pool; results are identical to the one-thread path.
    pub parallel: bool,
}

impl Default for RasterOptions {
    fn default() -> Self {
        Self {
            near: 1e-3,
            parallel: true,
        }
    }
}

/// One mesh as the rasterizer sees it: screen-space vertices `[u, v, z]` and triangles. `rasterize_many`
/// takes anything that views as these slices, e.g. `(&Vec<_>, &Vec<_>)`.
pub type MeshView<'a> = (&'a [[f32; 3]], &'a [[u32; 3]]);

/// The z-buffer and what it saw, row-major (`y * width + x`).
#[derive(Debug, Clone, PartialEq)]
pub struct Raster {
    pub width: usize,
    pub height: usize,
    /// Face index within its mesh; `u32::MAX` where nothing was drawn.
    pub face: Vec<u32>,
    /// Index of the mesh in the `rasterize_many` list (0 for `rasterize`); `u32::MAX` where empty.
    pub mesh: Vec<u32>,
    /// Perspective-correct barycentrics of the face's vertices in their stored order; zeros where empty.
    pub bary: Vec<[f32; 3]>,
    /// Camera-space z of the surface at the pixel centre; `f32::INFINITY` where empty.
    pub depth: Vec<f32>,
    /// True where the seen side of the face is the one its counter-clockwise winding points to (its
    /// `(b - a) x (c - a)` normal faces the camera): the outside of an outward-wound mesh. Both sides are
    /// drawn; garments are open and seen from inside too.
    pub front: Vec<bool>,
}

/// Everything the raster holds about one covered pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fragment {
    pub mesh: u32,
    pub face: u32,
    pub bary: [f32; 3],
    pub depth: f32,
    pub front: bool,
}

/// A per-vertex value that can be blended with barycentric weights.
pub trait Attribute: Copy {
    fn blend(values: [Self; 3], weights: [f32; 3]) -> Self;
}

impl Attribute for f32 {
    fn blend(v: [Self; 3], w: [f32; 3]) -> Self {
        v[0] * w[0] + v[1] * w[1] + v[2] * w[2]
    }
}

impl Attribute for f64 {
    fn blend(v: [Self; 3], w: [f32; 3]) -> Self {
        v[0] * w[0] as f64 + v[1] * w[1] as f64 + v[2] * w[2] as f64
    }
}

impl<T: Attribute, const N: usize> Attribute for [T; N] {
    fn blend(v: [Self; 3], w: [f32; 3]) -> Self {
        std::array::from_fn(|i| T::blend([v[0][i], v[1][i], v[2][i]], w))
    }
}

impl Raster {
    /// A raster with nothing drawn.
    pub fn empty(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            face: vec![u32::MAX; n],
            mesh: vec![u32::MAX; n],
            bary: vec![[0.0; 3]; n],
            depth: vec![f32::INFINITY; n],
            front: vec![false; n],
        }
    }

    /// Row-major index of a pixel, `None` outside the image.
    pub fn index(&self, x: i64, y: i64) -> Option<usize> {
        (x >= 0 && y >= 0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| y as usize * self.width + x as usize)
    }

    pub fn is_covered(&self, x: i64, y: i64) -> bool {
        self.index(x, y).is_some_and(|i| self.face[i] != u32::MAX)
    }

    /// The fragment at a pixel, `None` when empty or outside the image.
    pub fn fragment(&self, x: i64, y: i64) -> Option<Fragment> {
        let i = self.index(x, y)?;
        (self.face[i] != u32::MAX).then(|| Fragment {
            mesh: self.mesh[i],
            face: self.face[i],
            bary: self.bary[i],
            depth: self.depth[i],
            front: self.front[i],
        })
    }

    /// Covered pixels, row-major.
    pub fn silhouette(&self) -> Vec<bool> {
        self.face.iter().map(|&f| f != u32::MAX).collect()
    }

    /// Pixels showing mesh `mesh` (after occlusion by the others).
    pub fn mesh_silhouette(&self, mesh: u32) -> Vec<bool> {
        self.mesh.iter().map(|&m| m == mesh).collect()
    }

    /// Covered pixels as a 0/255 mask image.
    pub fn silhouette_image(&self) -> image::GrayImage {
        let data = self
            .face
            .iter()
            .map(|&f| if f != u32::MAX { 255 } else { 0 })
            .collect();
        image::GrayImage::from_raw(self.width as u32, self.height as u32, data)
            .expect("buffer length is width * height")
    }

    pub fn covered_count(&self) -> usize {
        self.face.iter().filter(|&&f| f != u32::MAX).count()
    }

    /// A per-vertex attribute of the mesh the pixel shows, blended with its barycentrics. `faces` and
    /// `attr` must belong to that mesh (check `mesh[i]` when several were drawn). `None` when the pixel is
    /// empty or outside, or the face or a vertex index is out of range of `faces` / `attr`.
    pub fn interpolate<T: Attribute>(&self, faces: &[[u32; 3]], attr: &[T], x: i64, y: i64) -> Option<T> {
        let i = self.index(x, y)?;
        self.interpolate_at(faces, attr, i)
    }

    /// `interpolate` for every pixel showing mesh `mesh`, `None` elsewhere.
    pub fn interpolate_all<T: Attribute>(&self, mesh: u32, faces: &[[u32; 3]], attr: &[T]) -> Vec<Option<T>> {
        (0..self.face.len())
            .map(|i| {
                if self.mesh[i] == mesh {
                    self.interpolate_at(faces, attr, i)
                } else {
                    None
                }
            })
            .collect()
    }

    fn interpolate_at<T: Attribute>(&self, faces: &[[u32; 3]], attr: &[T], i: usize) -> Option<T> {
        let tri = faces.get(*self.face.get(i)? as usize)?;
        let v = [
            attr.get(tri[0] as usize)?,
            attr.get(tri[1] as usize)?,
            attr.get(tri[2] as usize)?,
        ];
        Some(T::blend([*v[0], *v[1], *v[2]], self.bary[i]))
    }
}

/// Rasterize one mesh.
///
/// Vertices arrive already projected, `[u, v, z]` with u, v in pixels (pixel centres at integer
/// coordinates, x right, y down, as OpenCV) and z the camera-space depth (> 0 in front). A pixel is covered
/// when its centre is inside the triangle, decided exactly on a 1/256 px fixed-point grid with the top-left
/// fill rule: no cracks and no double hits on shared edges. Both windings are drawn (`Raster::front` says
/// which side was seen). Barycentrics and depth are perspective-correct (1/z is interpolated linearly in
/// screen space). Skipped: triangles with a vertex at z <= `near` or non-finite, zero area after snapping,
/// or a vertex beyond 2^20 px.
pub fn rasterize(
    screen: &[[f32; 3]],
    faces: &[[u32; 3]],
    width: usize,
    height: usize,
    options: &RasterOptions,
) -> Result<Raster, RenderError> {
    rasterize_many(&[(screen, faces)], width, height, options)
}

/// Rasterize world-space meshes into one z-buffer as `rasterize_many` does, each vertex first mapped to
/// `[u, v, z]` by `project` (a camera): how a posed body and its garments are drawn for a frame.
pub fn rasterize_world<V, F, P>(
    meshes: &[(V, F)],
    project: P,
    width: usize,
    height: usize,
    options: &RasterOptions,
) -> Result<Raster, RenderError>
where
    V: AsRef<[[f32; 3]]> + Sync,
    F: AsRef<[[u32; 3]]> + Sync,
    P: Fn([f32; 3]) -> [f32; 3] + Sync,
{
    let screen: Vec<Vec<[f32; 3]>> = meshes
        .iter()
        .map(|(v, _)| {
            let v = v.as_ref();
            if options.parallel {
                v.par_iter().map(|&p| project(p)).collect()
            } else {
                v.iter().map(|&p| project(p)).collect()
            }
        })
        .collect();
    let views: Vec<MeshView<'_>> = screen
        .iter()
        .zip(meshes)
        .map(|(s, (_, f))| (s.as_slice(), f.as_ref()))
        .collect();
    rasterize_many(&views, width, height, options)
}

/// Rasterize several meshes into one z-buffer, so garments and body occlude each other; `Raster::mesh`
/// tells which one each pixel shows. Ties in depth go to the mesh (and face) submitted first.
pub fn rasterize_many<V, F>(
    meshes: &[(V, F)],
    width: usize,
    height: usize,
    options: &RasterOptions,
) -> Result<Raster, RenderError>
where
    V: AsRef<[[f32; 3]]> + Sync,
    F: AsRef<[[u32; 3]]> + Sync,
{
    let meshes: Vec<MeshView<'_>> = meshes.iter().map(|(v, f)| (v.as_ref(), f.as_ref())).collect();
    if width > MAX_SIDE || height > MAX_SIDE {
        return Err(RenderError::Size { width, height });
    }
    let mut offsets = Vec::with_capacity(meshes.len() + 1);
    let mut total = 0usize;
    for (m, (verts, faces)) in meshes.iter().enumerate() {
        for (f, tri) in faces.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i as usize >= verts.len()) {
                return Err(RenderError::FaceIndex {
                    mesh: m,
                    face: f,
                    index,
                    count: verts.len(),
                });
            }
        }
        offsets.push(total as u32);
        total += faces.len();
    }
    if total >= u32::MAX as usize {
        return Err(RenderError::TooManyFaces(total));
    }
    offsets.push(total as u32);

    let n = width * height;
    // Inverse depth, so that 0 means "infinitely far" and the test is a single compare.
    let mut inv_z = vec![0.0f32; n];
    let mut ids = vec![u32::MAX; n];
    let near = options.near;
    let threads = rayon::current_num_threads();
    if options.parallel && threads > 1 && n > 0 {
        // Set up every triangle once, then let each band of rows scan the list: bands own disjoint slices,
        // and each sees triangles in submission order, so the result equals the one-thread path.
        let setups: Vec<Setup> = meshes
            .par_iter()
            .zip(offsets.par_iter())
            .flat_map_iter(|(&(verts, faces), &off)| {
                faces.iter().enumerate().filter_map(move |(f, tri)| {
                    Setup::new(verts, tri, width as i32, height as i32, near, off + f as u32)
                })
            })
            .collect();
        let band_rows = height.div_ceil(threads * 4).max(1);
        inv_z
            .par_chunks_mut(band_rows * width)
            .zip(ids.par_chunks_mut(band_rows * width))
            .enumerate()
            .for_each(|(b, (zb, ib))| {
                let lo = (b * band_rows) as i32;
                let hi = lo + (zb.len() / width) as i32;
                for s in setups.iter().filter(|s| s.y1 >= lo && s.y0 < hi) {
                    s.scan(width, lo, hi, zb, ib);
                }
            });
    } else if n > 0 {
        for (&(verts, faces), &off) in meshes.iter().zip(&offsets) {
            for (f, tri) in faces.iter().enumerate() {
                if let Some(s) = Setup::new(verts, tri, width as i32, height as i32, near, off + f as u32) {
                    s.scan(width, 0, height as i32, &mut inv_z, &mut ids);
                }
            }
        }
    }

    let mut raster = Raster::empty(width, height);
    let resolve_rows = |y: usize,
                        face: &mut [u32],
                        mesh: &mut [u32],
                        bary: &mut [[f32; 3]],
                        depth: &mut [f32],
                        front: &mut [bool]| {
        for x in 0..width {
            let id = ids[y * width + x];
            if id == u32::MAX {
                continue;
            }
            let m = offsets.partition_point(|&o| o <= id) - 1;
            let (verts, faces) = meshes[m];
            let local = id - offsets[m];
            let (b, d, fr) = resolve(verts, &faces[local as usize], x as f64, y as f64);
            face[x] = local;
            mesh[x] = m as u32;
            bary[x] = b;
            depth[x] = d;
            front[x] = fr;
        }
    };
    if width > 0 {
        let rows = raster
            .face
            .chunks_mut(width)
            .zip(raster.mesh.chunks_mut(width))
            .zip(raster.bary.chunks_mut(width))
            .zip(raster.depth.chunks_mut(width))
            .zip(raster.front.chunks_mut(width))
            .enumerate();
        if options.parallel && threads > 1 {
            rows.par_bridge()
                .for_each(|(y, ((((f, m), b), d), fr))| resolve_rows(y, f, m, b, d, fr));
        } else {
            rows.for_each(|(y, ((((f, m), b), d), fr))| resolve_rows(y, f, m, b, d, fr));
        }
    }
    Ok(raster)
}

fn snap(c: f32) -> i64 {
    (c as f64 * SUB).round() as i64
}

/// Everything the scan needs for one triangle, in pixel steps over its clipped bounding box.
struct Setup {
    x0: i32,
    x1: i32,
    y0: i32,
    y1: i32,
    /// Edge functions at pixel (x0, y0) with the fill-rule bias folded in: covered iff all are >= 0.
    e: [i64; 3],
    /// Change of each edge function per pixel step in x and in y.
    a: [i64; 3],
    b: [i64; 3],
    /// 1 / a, for the analytic row spans.
    inv_a: [f64; 3],
    /// Plane of 1/z in screen space, at (x0, y0) and per pixel step.
    iz0: f32,
    izx: f32,
    izy: f32,
    id: u32,
}

impl Setup {
    fn new(verts: &[[f32; 3]], tri: &[u32; 3], width: i32, height: i32, near: f32, id: u32) -> Option<Self> {
        let v = [
            verts[tri[0] as usize],
            verts[tri[1] as usize],
            verts[tri[2] as usize],
        ];
        for p in &v {
            // Written so that NaN fails every test.
            let ok = p[2] > near && (p[0] as f64).abs() < GUARD && (p[1] as f64).abs() < GUARD;
            if !ok || !p[2].is_finite() {
                return None;
            }
        }
        let mut p = v.map(|q| [snap(q[0]), snap(q[1])]);
        let mut w = v.map(|q| 1.0 / q[2] as f64);
        let area2 = (p[1][0] - p[0][0]) * (p[2][1] - p[0][1]) - (p[1][1] - p[0][1]) * (p[2][0] - p[0][0]);
        if area2 == 0 {
            return None;
        }
        if area2 < 0 {
            // Coverage only needs one orientation; the resolve pass recomputes barycentrics and the side
            // seen from the face's own vertex order.
            p.swap(1, 2);
            w.swap(1, 2);
        }
        let area2 = area2.abs();

        let min_x = p[0][0].min(p[1][0]).min(p[2][0]);
        let max_x = p[0][0].max(p[1][0]).max(p[2][0]);
        let min_y = p[0][1].min(p[1][1]).min(p[2][1]);
        let max_y = p[0][1].max(p[1][1]).max(p[2][1]);
        // Pixel centres inside [min, max] on the sub-pixel grid: ceil and floor of the division by SUB.
        let x0 = (-((-min_x) >> SUB_BITS)).max(0);
        let x1 = (max_x >> SUB_BITS).min(width as i64 - 1);
        let y0 = (-((-min_y) >> SUB_BITS)).max(0);
        let y1 = (max_y >> SUB_BITS).min(height as i64 - 1);
        if x0 > x1 || y0 > y1 {
            return None;
        }
        let (sx, sy) = (x0 << SUB_BITS, y0 << SUB_BITS);

        let mut e = [0i64; 3];
        let mut a = [0i64; 3];
        let mut b = [0i64; 3];
        let mut inv_a = [0.0f64; 3];
        // Edge i runs from p[i+1] to p[i+2], opposite vertex i; with area2 > 0 the inside is positive.
        for i in 0..3 {
            let (s, t) = (p[(i + 1) % 3], p[(i + 2) % 3]);
            let (dx, dy) = (t[0] - s[0], t[1] - s[1]);
            // Top-left rule in y-down coordinates with this orientation: a left edge goes up (dy < 0), a
            // top edge is horizontal going right. Pixels exactly on other edges belong to the neighbour.
            let top_left = dy < 0 || (dy == 0 && dx > 0);
            e[i] = dx * (sy - s[1]) - dy * (sx - s[0]) - i64::from(!top_left);
            a[i] = -dy << SUB_BITS;
            b[i] = dx << SUB_BITS;
            inv_a[i] = if a[i] != 0 { 1.0 / a[i] as f64 } else { 0.0 };
        }

        // 1/z is linear in screen space; fit its plane on the snapped vertices so it matches the coverage.
        let q = p.map(|c| [c[0] as f64 / SUB, c[1] as f64 / SUB]);
        let inv_det = (SUB * SUB) / area2 as f64;
        let (du1, dv1, dw1) = (q[1][0] - q[0][0], q[1][1] - q[0][1], w[1] - w[0]);
        let (du2, dv2, dw2) = (q[2][0] - q[0][0], q[2][1] - q[0][1], w[2] - w[0]);
        let gx = (dw1 * dv2 - dw2 * dv1) * inv_det;
        let gy = (du1 * dw2 - du2 * dw1) * inv_det;
        let iz0 = w[0] + gx * (x0 as f64 - q[0][0]) + gy * (y0 as f64 - q[0][1]);

        Some(Self {
            x0: x0 as i32,
            x1: x1 as i32,
            y0: y0 as i32,
            y1: y1 as i32,
            e,
            a,
            b,
            inv_a,
            iz0: iz0 as f32,
            izx: gx as f32,
            izy: gy as f32,
            id,
        })
    }

    /// Depth-test the triangle's pixels in rows [row_lo, row_hi); the buffers start at row_lo.
    fn scan(&self, width: usize, row_lo: i32, row_hi: i32, inv_z: &mut [f32], ids: &mut [u32]) {
        let last = (self.x1 - self.x0) as i64;
        let (ya, yb) = (self.y0.max(row_lo), self.y1.min(row_hi - 1));
        if ya > yb {
            return;
        }
        let j0 = (ya - self.y0) as i64;
        let mut er = [
            self.e[0] + self.b[0] * j0,
            self.e[1] + self.b[1] * j0,
            self.e[2] + self.b[2] * j0,
        ];
        let narrow = last >= SPAN_MIN_WIDTH as i64;
        // Where each edge crosses the row, in pixels from x0 (-e / a), stepped per row in f64: the drift over
        // a box's height is far below the pixel of slack the bounds get.
        let mut cross = [0.0f64; 3];
        let mut step = [0.0f64; 3];
        if narrow {
            for i in 0..3 {
                cross[i] = -(er[i] as f64) * self.inv_a[i];
                step[i] = -(self.b[i] as f64) * self.inv_a[i];
            }
        }
        let mut base = (ya - row_lo) as usize * width + self.x0 as usize;
        for y in ya..=yb {
            let (mut lo, mut hi) = (0i64, last);
            if narrow {
                let (mut lof, mut hif) = (0.0f64, last as f64);
                for i in 0..3 {
                    if self.a[i] > 0 {
                        lof = lof.max(cross[i]);
                    } else if self.a[i] < 0 {
                        hif = hif.min(cross[i]);
                    } else if er[i] < 0 {
                        hif = -2.0;
                    }
                    cross[i] += step[i];
                }
                // Truncation instead of floor (a libm call without SSE4.1): lof >= 0 truncates to its floor,
                // and a negative hif truncates upwards, which only widens the span. The per-pixel integer
                // test below is what decides coverage.
                lo = lof.min(last as f64) as i64;
                hi = (hif.max(-2.0) as i64 + 1).min(last);
            }
            if lo <= hi {
                let row = base..base + last as usize + 1;
                let (zrow, irow) = (&mut inv_z[row.clone()], &mut ids[row]);
                let (mut e0, mut e1, mut e2) = (
                    er[0] + self.a[0] * lo,
                    er[1] + self.a[1] * lo,
                    er[2] + self.a[2] * lo,
                );
                // Evaluated per row, not stepped, so that a band starting mid-triangle gets the same bits.
                let iz_row = self.iz0 + self.izy * (y - self.y0) as f32;
                for k in lo..=hi {
                    if (e0 | e1 | e2) >= 0 {
                        let iz = iz_row + self.izx * k as f32;
                        let ku = k as usize;
                        if iz > zrow[ku] {
                            zrow[ku] = iz;
                            irow[ku] = self.id;
                        }
                    }
                    e0 += self.a[0];
                    e1 += self.a[1];
                    e2 += self.a[2];
                }
            }
            for (e, b) in er.iter_mut().zip(self.b) {
                *e += b;
            }
            base += width;
        }
    }
}

/// Perspective-correct barycentrics, depth and seen side of a face at a pixel centre, in f64 from the
/// unsnapped vertices. Pixels on the snapped boundary may lie a hair outside the true triangle; their
/// screen barycentrics are clamped to the triangle so attributes never extrapolate.
fn resolve(verts: &[[f32; 3]], tri: &[u32; 3], x: f64, y: f64) -> ([f32; 3], f32, bool) {
    let v = tri.map(|i| verts[i as usize].map(f64::from));
    let mut q = v.map(|p| [p[0], p[1]]);
    let mut det = (q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]);
    if det == 0.0 {
        // Degenerate before snapping but not after: the snapped triangle is the one that was covered.
        q = q.map(|c| c.map(|s| (s * SUB).round() / SUB));
        det = (q[1][0] - q[0][0]) * (q[2][1] - q[0][1]) - (q[2][0] - q[0][0]) * (q[1][1] - q[0][1]);
    }
    let (du1, dv1, du2, dv2) = (
        q[1][0] - q[0][0],
        q[1][1] - q[0][1],
        q[2][0] - q[0][0],
        q[2][1] - q[0][1],
    );
    let (px, py) = (x - q[0][0], y - q[0][1]);
    let inv_det = 1.0 / det;
    let l1 = ((px * dv2 - py * du2) * inv_det).max(0.0);
    let l2 = ((du1 * py - dv1 * px) * inv_det).max(0.0);
    let l0 = (1.0 - l1 - l2).max(0.0);
    // Screen-space weights become surface weights through 1/z: w_i = l_i / z_i, depth = 1 / sum w_i.
    let w = [l0 / v[0][2], l1 / v[1][2], l2 / v[2][2]];
    let inv_sum = 1.0 / (w[0] + w[1] + w[2]);
    let bary = [
        (w[0] * inv_sum) as f32,
        (w[1] * inv_sum) as f32,
        (w[2] * inv_sum) as f32,
    ];
    let norm = l0 + l1 + l2;
    // Depth from the clamped screen weights, renormalised so that they sum to one.
    let depth = (norm * inv_sum) as f32;
    (bary, depth, det < 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_left_rule_assigns_shared_vertical_edge_once() {
        // Two triangles sharing the vertical edge x = 2 through pixel centres (2, 0..=4).
        let v = [[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 4.0, 1.0], [4.0, 0.0, 1.0]];
        let left = [[0u32, 1, 2]];
        let right = [[1u32, 3, 2]];
        let opts = RasterOptions {
            parallel: false,
            ..Default::default()
        };
        let l = rasterize(&v, &left, 6, 6, &opts).unwrap();
        let r = rasterize(&v, &right, 6, 6, &opts).unwrap();
        // y = 4 is the bottom vertex, on a right edge of both triangles: it belongs to neither.
        for y in 0..4 {
            // The shared edge is the right triangle's left edge, so its centres go to the right triangle.
            assert!(!l.is_covered(2, y), "left covered (2, {y})");
            assert!(r.is_covered(2, y), "right misses (2, {y})");
        }
    }

    #[test]
    fn front_flag_follows_winding() {
        let v = [[1.0, 1.0, 2.0], [9.0, 1.0, 2.0], [1.0, 9.0, 2.0]];
        let opts = RasterOptions::default();
        // (b - a) x (c - a) with a, b, c at these screen points points along +z (away from the camera).
        let away = rasterize(&v, &[[0, 1, 2]], 10, 10, &opts).unwrap();
        let toward = rasterize(&v, &[[0, 2, 1]], 10, 10, &opts).unwrap();
        assert_eq!(away.covered_count(), toward.covered_count());
        assert!(away.covered_count() > 20);
        assert_eq!(away.fragment(2, 2).map(|f| f.front), Some(false));
        assert_eq!(toward.fragment(2, 2).map(|f| f.front), Some(true));
    }

    #[test]
    fn out_of_range_index_is_an_error() {
        let v = [[0.0, 0.0, 1.0]; 3];
        let err = rasterize(&v, &[[0, 1, 3]], 4, 4, &RasterOptions::default()).unwrap_err();
        assert_eq!(
            err,
            RenderError::FaceIndex {
                mesh: 0,
                face: 0,
                index: 3,
                count: 3
            }
        );
        assert!(matches!(
            rasterize(&v, &[], MAX_SIDE + 1, 4, &RasterOptions::default()),
            Err(RenderError::Size { .. })
        ));
    }
}
