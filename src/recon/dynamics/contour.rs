//! The silhouette contour Chamfer: a garment's rendered outline against its parsing label's outline, both
//! taken only where nothing else stands in front, with a reach of several pixels where the splat has one.

use crate::render::splat::dilate;

/// Residuals up to this many pixels pull in proportion, up to three times it linearly, past that not at
/// all: a swing of a few centimetres is several working pixels, a wrong label part is more.
pub const CONTOUR_HUBER_PX: f32 = 3.0;

/// One garment in one view, at the working size.
pub struct Layers<'a> {
    pub width: usize,
    pub height: usize,
    /// The garment's own z-buffer (infinite where it is not drawn).
    pub own_depth: &'a [f32],
    /// The nearest other surface's depth: the body and the other garments.
    pub other_depth: &'a [f32],
    /// The garment's parsing label as parsed (not dilated).
    pub label: &'a [bool],
    /// The other garments' labels, joined.
    pub other_labels: &'a [bool],
}

/// Undoes a square dilation by `radius`: the label's closing, which is the parsed label but for gaps
/// narrower than the dilation.
pub fn undilate(mask: &[bool], width: usize, height: usize, radius: usize) -> Vec<bool> {
    let outside: Vec<bool> = mask.iter().map(|&m| !m).collect();
    match dilate(&outside, width, height, radius) {
        Ok(grown) => grown.iter().map(|&o| !o).collect(),
        Err(_) => mask.to_vec(),
    }
}

impl Layers<'_> {
    fn visible(&self, i: usize) -> bool {
        self.own_depth[i].is_finite() && self.own_depth[i] <= self.other_depth[i]
    }

    /// Pairs (inside, outside) of 4-neighbour pixels, within the image.
    fn edges(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let (w, h) = (self.width, self.height);
        (0..w * h).flat_map(move |i| {
            let (x, y) = (i % w, i / w);
            [
                (x > 0).then(|| i - 1),
                (x + 1 < w).then(|| i + 1),
                (y > 0).then(|| i - w),
                (y + 1 < h).then(|| i + w),
            ]
            .into_iter()
            .flatten()
            .map(move |j| (i, j))
        })
    }

    /// Where the label ends against open space, as points on the pixel edges: not where another garment's
    /// label or, as drawn, a nearer surface takes over (there the garment goes on unseen).
    pub fn target_points(&self) -> Vec<[f32; 2]> {
        self.edges()
            .filter(|&(i, j)| self.label[i] && !self.label[j] && !self.other_labels[j])
            .filter(|&(_, j)| !(self.own_depth[j].is_finite() && self.other_depth[j] < self.own_depth[j]))
            .map(|(i, j)| self.midpoint(i, j))
            .collect()
    }

    /// Per pixel: within one pixel of where the drawn garment ends against open space (no other garment's
    /// label there, and no surface in front of the garment's depth at the inside pixel).
    pub fn drawn_outline(&self) -> Vec<bool> {
        let mut outline = vec![false; self.width * self.height];
        for (i, j) in self.edges() {
            if self.visible(i)
                && !self.visible(j)
                && !self.other_labels[j]
                && self.other_depth[j] >= self.own_depth[i]
            {
                outline[i] = true;
            }
        }
        dilate(&outline, self.width, self.height, 1).unwrap_or(outline)
    }

    fn midpoint(&self, i: usize, j: usize) -> [f32; 2] {
        let at = |k: usize| [(k % self.width) as f32, (k / self.width) as f32];
        let (a, b) = (at(i), at(j));
        [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0]
    }
}

/// Each unique edge of a triangle mesh with its one or two faces (`u32::MAX`: none, a border edge).
pub fn edge_faces(faces: &[[u32; 3]]) -> Vec<([u32; 2], [u32; 2])> {
    let mut half: Vec<([u32; 2], u32)> = faces
        .iter()
        .enumerate()
        .flat_map(|(k, f)| {
            [[f[0], f[1]], [f[1], f[2]], [f[2], f[0]]].map(|[a, b]| ([a.min(b), a.max(b)], k as u32))
        })
        .collect();
    half.sort_unstable();
    half.chunk_by(|a, b| a.0 == b.0)
        .map(|run| (run[0].0, [run[0].1, run.get(1).map_or(u32::MAX, |h| h.1)]))
        .collect()
}

/// Per vertex: whether it lies on the mesh's outline as projected to `uv` (an edge between a face turned
/// to the camera and one turned away, or a border edge). Vertices a little inside the outline would sit
/// up to a pixel in from it and pull the garment outwards.
pub fn rim_vertices(faces: &[[u32; 3]], edges: &[([u32; 2], [u32; 2])], uv: &[[f32; 2]]) -> Vec<bool> {
    let facing: Vec<bool> = faces
        .iter()
        .map(|f| {
            let [a, b, c] = f.map(|v| uv[v as usize]);
            (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]) > 0.0
        })
        .collect();
    let mut rim = vec![false; uv.len()];
    for ([a, b], [f, g]) in edges {
        let border = *g == u32::MAX;
        if border || facing[*f as usize] != facing[*g as usize] {
            rim[*a as usize] = true;
            rim[*b as usize] = true;
        }
    }
    rim
}

/// The symmetric Chamfer between the projected outline vertices `points` and the label's outline
/// `targets` (each direction a mean, Huber then flat), and its gradient at each point, in pixels.
pub fn chamfer(points: &[[f32; 2]], targets: &[[f32; 2]]) -> (f32, Vec<[f32; 2]>) {
    let mut gradient = vec![[0.0f32; 2]; points.len()];
    if points.is_empty() || targets.is_empty() {
        return (0.0, gradient);
    }
    let (point_grid, target_grid) = (Buckets::new(points), Buckets::new(targets));
    let mut loss = 0.0;
    let mut pull = |k: usize, q: [f32; 2], d2: f32, weight: f32| {
        let (value, slope) = huber(d2);
        loss += weight * value;
        gradient[k][0] += weight * slope * 2.0 * (points[k][0] - q[0]);
        gradient[k][1] += weight * slope * 2.0 * (points[k][1] - q[1]);
    };
    let flat = huber(f32::INFINITY).0;
    let mut unreached = 0.0;
    let per_point = 1.0 / points.len() as f32;
    for (k, &p) in points.iter().enumerate() {
        match target_grid.nearest(p, targets) {
            Some((j, d2)) => pull(k, targets[j], d2, per_point),
            None => unreached += per_point * flat,
        }
    }
    let per_target = 1.0 / targets.len() as f32;
    for &q in targets {
        match point_grid.nearest(q, points) {
            Some((k, d2)) => pull(k, q, d2, per_target),
            None => unreached += per_target * flat,
        }
    }
    (loss + unreached, gradient)
}

/// Points binned in square cells as wide as the penalty's reach: a point's nearest neighbour that still
/// pulls lies in its own cell or the eight around it, so nothing farther is searched.
struct Buckets {
    cells: std::collections::HashMap<(i32, i32), Vec<u32>>,
}

impl Buckets {
    const SIDE: f32 = 3.0 * CONTOUR_HUBER_PX;

    fn cell(p: [f32; 2]) -> (i32, i32) {
        (
            (p[0] / Self::SIDE).floor() as i32,
            (p[1] / Self::SIDE).floor() as i32,
        )
    }

    fn new(points: &[[f32; 2]]) -> Self {
        let mut cells: std::collections::HashMap<(i32, i32), Vec<u32>> = Default::default();
        for (k, &p) in points.iter().enumerate() {
            cells.entry(Self::cell(p)).or_default().push(k as u32);
        }
        Self { cells }
    }

    /// The nearest of `points` (the binned ones) to `p` within the reach, and its squared distance.
    fn nearest(&self, p: [f32; 2], points: &[[f32; 2]]) -> Option<(usize, f32)> {
        let (cx, cy) = Self::cell(p);
        let reach2 = Self::SIDE * Self::SIDE;
        (cx - 1..=cx + 1)
            .flat_map(|x| (cy - 1..=cy + 1).map(move |y| (x, y)))
            .filter_map(|c| self.cells.get(&c))
            .flatten()
            .map(|&k| {
                let q = points[k as usize];
                (k as usize, (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2))
            })
            .filter(|&(_, d2)| d2 <= reach2)
            .min_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))
    }
}

/// The penalty of a squared residual and its derivative with respect to it: d² up to the Huber radius,
/// then linear in d, constant past three radii.
fn huber(d2: f32) -> (f32, f32) {
    let (d, c) = (d2.sqrt(), CONTOUR_HUBER_PX);
    if d <= c {
        (d2, 1.0)
    } else if d <= 3.0 * c {
        (c * (2.0 * d - c), c / d)
    } else {
        (5.0 * c * c, 0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SIDE: usize = 32;

    fn square(x0: usize, x1: usize, y0: usize, y1: usize) -> Vec<bool> {
        (0..SIDE * SIDE)
            .map(|i| (x0..x1).contains(&(i % SIDE)) && (y0..y1).contains(&(i / SIDE)))
            .collect()
    }

    fn depth_of(mask: &[bool], z: f32) -> Vec<f32> {
        mask.iter().map(|&m| if m { z } else { f32::INFINITY }).collect()
    }

    #[test]
    fn the_rim_of_a_closed_solid_is_its_equator_and_of_an_open_sheet_its_border() {
        // An octahedron seen down its z axis (orthographic uv = (x, y)): the four equator vertices.
        let vertices = [
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [-1.0, 0.0, 0.0],
            [0.0, -1.0, 0.0],
            [0.0, 0.0, 1.0],
            [0.0, 0.0, -1.0],
        ];
        let faces: Vec<[u32; 3]> = (0..4u32)
            .flat_map(|k| [[k, (k + 1) % 4, 4], [(k + 1) % 4, k, 5]])
            .collect();
        let uv: Vec<[f32; 2]> = vertices.iter().map(|p: &[f32; 3]| [p[0], p[1]]).collect();
        let edges = edge_faces(&faces);
        assert_eq!(edges.len(), 12);
        assert!(edges.iter().all(|(_, f)| f[1] != u32::MAX), "closed");
        assert_eq!(
            rim_vertices(&faces, &edges, &uv),
            [true, true, true, true, false, false]
        );
        // A 3 x 3 grid of vertices, two triangles per cell: all but the centre are on the border.
        let grid: Vec<[f32; 2]> = (0..9).map(|k| [(k % 3) as f32, (k / 3) as f32]).collect();
        let cells: Vec<[u32; 3]> = [0u32, 1, 3, 4]
            .iter()
            .flat_map(|&c| [[c, c + 1, c + 4], [c, c + 4, c + 3]])
            .collect();
        let rim = rim_vertices(&cells, &edge_faces(&cells), &grid);
        assert_eq!(rim.iter().filter(|r| **r).count(), 8);
        assert!(!rim[4]);
    }

    #[test]
    fn undilate_inverts_a_dilation_of_a_convex_shape() {
        let shape = square(8, 20, 10, 24);
        let grown = dilate(&shape, SIDE, SIDE, 1).unwrap();
        assert_ne!(grown, shape);
        assert_eq!(undilate(&grown, SIDE, SIDE, 1), shape);
    }

    #[test]
    fn target_outline_lies_on_the_pixel_edges() {
        let label = square(8, 20, 10, 24);
        let none = vec![false; SIDE * SIDE];
        let infinite = vec![f32::INFINITY; SIDE * SIDE];
        let layers = Layers {
            width: SIDE,
            height: SIDE,
            own_depth: &infinite,
            other_depth: &infinite,
            label: &label,
            other_labels: &none,
        };
        let points = layers.target_points();
        // A 12 x 14 block has 2 * (12 + 14) unit edges against the outside.
        assert_eq!(points.len(), 52);
        let range = |axis: usize| {
            let values = points.iter().map(|p| p[axis]);
            let low = values.clone().fold(f32::INFINITY, f32::min);
            (low, values.fold(f32::NEG_INFINITY, f32::max))
        };
        assert_eq!(range(0), (7.5, 19.5));
        assert_eq!(range(1), (9.5, 23.5));
    }

    #[test]
    fn an_edge_another_garment_or_a_nearer_surface_takes_over_is_no_outline() {
        // The garment's left half is covered by another garment's label; its right edge meets a nearer
        // surface where it is drawn behind it.
        let label = square(8, 20, 10, 24);
        let others = square(0, 8, 0, SIDE);
        let own = depth_of(&square(8, 22, 10, 24), 2.0);
        let other = depth_of(&square(20, 26, 0, SIDE), 1.0);
        let layers = Layers {
            width: SIDE,
            height: SIDE,
            own_depth: &own,
            other_depth: &other,
            label: &label,
            other_labels: &others,
        };
        let points = layers.target_points();
        assert_eq!(
            points.len(),
            24,
            "only the top and bottom edges remain: {points:?}"
        );
        assert!(points.iter().all(|p| p[1] == 9.5 || p[1] == 23.5));
        let outline = layers.drawn_outline();
        // The drawn garment's visible part is columns 8..20; its right end meets the nearer surface.
        assert!(!outline[15 * SIDE + 20] && !outline[15 * SIDE + 19]);
        assert!(!outline[15 * SIDE + 8], "the left end is under the other label");
        assert!(outline[10 * SIDE + 14] && outline[9 * SIDE + 14] && !outline[12 * SIDE + 14]);
    }

    #[test]
    fn chamfer_gradient_matches_finite_differences_and_pulls_towards_the_targets() {
        let targets: Vec<[f32; 2]> = (0..20).map(|k| [10.0 + k as f32 * 0.5, 12.0]).collect();
        let points: Vec<[f32; 2]> = (0..15)
            .map(|k| [9.3 + k as f32 * 0.7, 14.2 + 0.1 * (k % 3) as f32])
            .collect();
        let (loss, gradient) = chamfer(&points, &targets);
        assert!(loss > 0.0);
        let h = 1e-3f32;
        for k in [0, 4, 9, 14] {
            for c in 0..2 {
                let mut moved = points.clone();
                moved[k][c] += h;
                let up = chamfer(&moved, &targets).0;
                moved[k][c] -= 2.0 * h;
                let down = chamfer(&moved, &targets).0;
                let numeric = (up - down) / (2.0 * h);
                assert!(
                    (numeric - gradient[k][c]).abs() < 2e-3 + 0.02 * numeric.abs(),
                    "point {k} axis {c}: {numeric} vs {}",
                    gradient[k][c]
                );
            }
            assert!(
                gradient[k][1] > 0.0,
                "a step against the gradient moves point {k} up to the line"
            );
        }
        let (at_rest, still) = chamfer(&targets, &targets);
        assert_eq!(at_rest, 0.0);
        assert!(still.iter().all(|g| *g == [0.0, 0.0]));
    }

    #[test]
    fn residuals_past_three_huber_radii_do_not_pull() {
        let far = [[0.0, 0.0]];
        let (_, gradient) = chamfer(&far, &[[3.1 * CONTOUR_HUBER_PX, 0.0]]);
        assert_eq!(gradient, vec![[0.0, 0.0]]);
        let (_, near) = chamfer(&far, &[[2.0 * CONTOUR_HUBER_PX, 0.0]]);
        // Linear range: |d rho / d p| = 2 c per direction, both directions pulling.
        assert!((near[0][0] + 4.0 * CONTOUR_HUBER_PX).abs() < 1e-4, "{near:?}");
    }
}
