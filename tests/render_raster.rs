//! Known-answer tests of the rasterizer: coverage and fill rule, perspective-correct attributes, z-buffer.
//! References are computed independently in f64 (point-in-triangle, ray-plane intersection, disc area).

use recmv::render::{RasterOptions, rasterize, rasterize_many};

const F: f64 = 500.0;
const C: f64 = 128.0;

fn project(p: [f64; 3]) -> [f32; 3] {
    [
        (F * p[0] / p[2] + C) as f32,
        (F * p[1] / p[2] + C) as f32,
        p[2] as f32,
    ]
}

fn seq() -> RasterOptions {
    RasterOptions {
        parallel: false,
        ..Default::default()
    }
}

/// Deterministic pseudo-random numbers in [0, 1).
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

fn edge(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    (b[0] - a[0]) * (p[1] - a[1]) - (b[1] - a[1]) * (p[0] - a[0])
}

fn dist_to_segment(a: [f64; 2], b: [f64; 2], p: [f64; 2]) -> f64 {
    let d = [b[0] - a[0], b[1] - a[1]];
    let t = (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / (d[0] * d[0] + d[1] * d[1])).clamp(0.0, 1.0);
    ((p[0] - a[0] - t * d[0]).powi(2) + (p[1] - a[1] - t * d[1]).powi(2)).sqrt()
}

#[test]
fn single_triangle_matches_point_in_triangle_and_area() {
    let tri2 = [[10.3, 12.7], [200.1, 40.9], [80.6, 180.2]];
    let verts: Vec<[f32; 3]> = tri2.iter().map(|p| [p[0] as f32, p[1] as f32, 2.0]).collect();
    // Both windings must give the same coverage.
    for faces in [[[0u32, 1, 2]], [[0u32, 2, 1]]] {
        let r = rasterize(&verts, &faces, 256, 256, &seq()).unwrap();
        let area = edge(tri2[0], tri2[1], tri2[2]).abs() / 2.0;
        let mut edge_pixels = 0usize;
        let mut mismatched_far_from_edges = 0usize;
        for y in 0..256 {
            for x in 0..256 {
                let p = [x as f64, y as f64];
                let near_edge =
                    (0..3).any(|i| dist_to_segment(tri2[i], tri2[(i + 1) % 3], p) < 0.5f64.sqrt());
                let e = [
                    edge(tri2[0], tri2[1], p),
                    edge(tri2[1], tri2[2], p),
                    edge(tri2[2], tri2[0], p),
                ];
                let inside = e.iter().all(|&v| v > 0.0) || e.iter().all(|&v| v < 0.0);
                if near_edge {
                    edge_pixels += 1;
                }
                // Away from the edges the snapped triangle and the true one agree.
                let clear = (0..3).all(|i| dist_to_segment(tri2[i], tri2[(i + 1) % 3], p) > 0.01);
                if clear && inside != r.is_covered(x, y) {
                    mismatched_far_from_edges += 1;
                }
            }
        }
        let count = r.covered_count() as f64;
        assert_eq!(mismatched_far_from_edges, 0);
        assert!(
            (count - area).abs() <= edge_pixels as f64,
            "count {count} area {area} edge {edge_pixels}"
        );
        // The bound is loose; the real error is a small fraction of the perimeter.
        assert!(
            (count - area).abs() < 0.05 * edge_pixels as f64,
            "count {count} area {area}"
        );
    }
}

/// A w x h grid of quads over the pixel rectangle [x0, x0 + w*cell] x [y0, y0 + h*cell] with integer
/// corners, interior vertices alternately on pixel centres and jittered, random diagonals and windings.
fn jittered_grid(x0: f64, y0: f64, cell: f64, n: usize, seed: u64) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let mut rng = Lcg(seed);
    let mut verts = Vec::new();
    for j in 0..=n {
        for i in 0..=n {
            let (mut x, mut y) = (x0 + i as f64 * cell, y0 + j as f64 * cell);
            let interior = i > 0 && j > 0 && i < n && j < n;
            if interior && (i + j) % 2 == 1 {
                x += (rng.next() - 0.5) * cell * 0.6;
                y += (rng.next() - 0.5) * cell * 0.6;
            }
            verts.push([x as f32, y as f32, 1.0 + rng.next() as f32]);
        }
    }
    let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
    let mut faces = Vec::new();
    for j in 0..n {
        for i in 0..n {
            let (a, b, c, d) = (id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
            let pair = if rng.next() < 0.5 {
                [[a, b, c], [a, c, d]]
            } else {
                [[a, b, d], [b, c, d]]
            };
            for mut t in pair {
                if rng.next() < 0.5 {
                    t.swap(1, 2);
                }
                faces.push(t);
            }
        }
    }
    (verts, faces)
}

#[test]
fn shared_edges_cover_every_pixel_exactly_once() {
    // Cells of 4 px: edges run through rows and columns of pixel centres, the hard case for a fill rule.
    for (seed, cell) in [(1u64, 4.0), (2, 4.0), (3, 3.0)] {
        let n = 8usize;
        let (x0, y0) = (5.0, 7.0);
        let (verts, faces) = jittered_grid(x0, y0, cell, n, seed);
        let (w, h) = (64usize, 64usize);
        let mut hits = vec![0u32; w * h];
        for f in &faces {
            let r = rasterize(&verts, std::slice::from_ref(f), w, h, &seq()).unwrap();
            for (k, c) in r.silhouette().iter().enumerate() {
                hits[k] += *c as u32;
            }
        }
        let side = n as f64 * cell;
        // The square's own outline follows the same rule: top and left edges in, bottom and right out.
        for y in 0..h {
            for x in 0..w {
                let inside =
                    (x as f64) >= x0 && (x as f64) < x0 + side && (y as f64) >= y0 && (y as f64) < y0 + side;
                assert_eq!(hits[y * w + x], inside as u32, "pixel ({x}, {y}) seed {seed}");
            }
        }
        let all = rasterize(&verts, &faces, w, h, &seq()).unwrap();
        assert_eq!(all.covered_count(), (side * side) as usize);
    }
}

#[test]
fn fan_around_a_pixel_centre_covers_it_once() {
    // 12 triangles meeting at the pixel centre (20, 20), with spokes through neighbouring centres.
    let mut verts = vec![[20.0f32, 20.0, 1.0]];
    let k = 12;
    for i in 0..k {
        let a = i as f64 / k as f64 * std::f64::consts::TAU;
        verts.push([(20.0 + 9.0 * a.cos()) as f32, (20.0 + 9.0 * a.sin()) as f32, 1.0]);
    }
    let faces: Vec<[u32; 3]> = (0..k)
        .map(|i| [0, 1 + i as u32, 1 + ((i + 1) % k) as u32])
        .collect();
    let mut hits = vec![0u32; 40 * 40];
    for f in &faces {
        let r = rasterize(&verts, std::slice::from_ref(f), 40, 40, &seq()).unwrap();
        for (h, c) in hits.iter_mut().zip(r.silhouette()) {
            *h += c as u32;
        }
    }
    assert_eq!(hits[20 * 40 + 20], 1);
    assert!(hits.iter().all(|&h| h <= 1));
}

#[test]
fn perspective_correct_barycentrics_and_depth_on_a_tilted_plane() {
    let p = [[-0.6, -0.5, 1.5], [0.9, -0.3, 4.0], [-0.2, 0.8, 2.5]];
    let verts: Vec<[f32; 3]> = p.iter().map(|&q| project(q)).collect();
    let faces = [[0u32, 1, 2]];
    let r = rasterize(&verts, &faces, 256, 256, &seq()).unwrap();
    assert!(r.covered_count() > 5000, "{}", r.covered_count());
    let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    let (e1, e2) = (sub(p[1], p[0]), sub(p[2], p[0]));
    let n = [
        e1[1] * e2[2] - e1[2] * e2[1],
        e1[2] * e2[0] - e1[0] * e2[2],
        e1[0] * e2[1] - e1[1] * e2[0],
    ];
    let positions: Vec<[f32; 3]> = p.iter().map(|q| q.map(|c| c as f32)).collect();
    let (mut worst_point, mut worst_depth, mut worst_affine) = (0.0f64, 0.0f64, 0.0f64);
    for y in 0..256i64 {
        for x in 0..256i64 {
            let Some(frag) = r.fragment(x, y) else { continue };
            let d = [(x as f64 - C) / F, (y as f64 - C) / F, 1.0];
            let t = dot(n, p[0]) / dot(n, d);
            let truth = [t * d[0], t * d[1], t * d[2]];
            let b = frag.bary.map(f64::from);
            assert!(
                b.iter().all(|&c| (0.0..=1.0).contains(&c)) && (b.iter().sum::<f64>() - 1.0).abs() < 1e-5
            );
            let got: [f32; 3] = r.interpolate(&faces, &positions, x, y).unwrap();
            let err = sub(got.map(f64::from), truth);
            worst_point = worst_point.max(dot(err, err).sqrt() / dot(truth, truth).sqrt());
            worst_depth = worst_depth.max((frag.depth as f64 - truth[2]).abs() / truth[2]);
            // What screen-space (affine) interpolation would give: the test must be able to tell.
            let s = verts
                .iter()
                .map(|v| [v[0] as f64, v[1] as f64])
                .collect::<Vec<_>>();
            let area = edge(s[0], s[1], s[2]);
            let l = [
                edge(s[1], s[2], [x as f64, y as f64]) / area,
                edge(s[2], s[0], [x as f64, y as f64]) / area,
            ];
            let affine_z = l[0] * p[0][2] + l[1] * p[1][2] + (1.0 - l[0] - l[1]) * p[2][2];
            worst_affine = worst_affine.max((affine_z - truth[2]).abs() / truth[2]);
        }
    }
    assert!(worst_point < 1e-4, "point error {worst_point}");
    assert!(worst_depth < 1e-4, "depth error {worst_depth}");
    assert!(
        worst_affine > 1e-2,
        "affine error {worst_affine}: the plane is not tilted enough to test"
    );
}

#[test]
fn nearer_triangle_wins_in_any_order_and_interpenetration_follows_depth() {
    // Two tilted triangles crossing each other: each wins where it is nearer.
    let a = [[-1.0, -1.0, 2.0], [1.0, -1.0, 3.0], [0.0, 1.0, 2.5]];
    let b = [[-1.0, -1.0, 3.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.5]];
    let mut verts: Vec<[f32; 3]> = a.iter().chain(&b).map(|&q| project(q)).collect();
    verts.iter_mut().for_each(|v| v[1] -= 0.5);
    let depth_of = |t: &[[f64; 3]; 3], x: f64, y: f64| {
        let sub = |a: [f64; 3], b: [f64; 3]| [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
        let (e1, e2) = (sub(t[1], t[0]), sub(t[2], t[0]));
        let n = [
            e1[1] * e2[2] - e1[2] * e2[1],
            e1[2] * e2[0] - e1[0] * e2[2],
            e1[0] * e2[1] - e1[1] * e2[0],
        ];
        let d = [(x - C) / F, (y + 0.5 - C) / F, 1.0];
        let t0 =
            (n[0] * t[0][0] + n[1] * t[0][1] + n[2] * t[0][2]) / (n[0] * d[0] + n[1] * d[1] + n[2] * d[2]);
        t0 * d[2]
    };
    let orders: [Vec<[u32; 3]>; 2] = [vec![[0, 1, 2], [3, 4, 5]], vec![[3, 4, 5], [0, 1, 2]]];
    let rasters: Vec<_> = orders
        .iter()
        .map(|f| rasterize(&verts, f, 256, 256, &seq()).unwrap())
        .collect();
    let (mut wins_a, mut wins_b) = (0, 0);
    for y in 0..256i64 {
        for x in 0..256i64 {
            let (da, db) = (depth_of(&a, x as f64, y as f64), depth_of(&b, x as f64, y as f64));
            if (da - db).abs() < 1e-3 || !rasters[0].is_covered(x, y) {
                continue;
            }
            for (r, f) in rasters.iter().zip(&orders) {
                let frag = r.fragment(x, y).unwrap();
                let shown_a = f[frag.face as usize][0] == 0;
                assert_eq!(shown_a, da < db, "pixel ({x}, {y})");
                assert!((frag.depth as f64 - da.min(db)).abs() < 1e-4 * da.min(db));
            }
            if da < db { wins_a += 1 } else { wins_b += 1 }
        }
    }
    assert!(wins_a > 1000 && wins_b > 1000, "{wins_a} {wins_b}");
}

#[test]
fn several_meshes_share_one_z_buffer() {
    // A body quad at z = 3 and a smaller garment quad in front of it at z = 2.
    let quad = |x0: f32, y0: f32, x1: f32, y1: f32, z: f32| {
        (
            vec![[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]],
            vec![[0u32, 1, 2], [0, 2, 3]],
        )
    };
    let (bv, bf) = quad(10.0, 10.0, 50.0, 50.0, 3.0);
    let (gv, gf) = quad(20.0, 20.0, 30.0, 60.0, 2.0);
    for order in [[0usize, 1], [1, 0]] {
        // Vec references work as mesh views as they are.
        let meshes = [(&bv, &bf), (&gv, &gf)];
        let list = [meshes[order[0]], meshes[order[1]]];
        let r = rasterize_many(&list, 64, 64, &seq()).unwrap();
        let garment = order.iter().position(|&m| m == 1).unwrap() as u32;
        let body = 1 - garment;
        assert_eq!(
            r.fragment(25, 25).map(|f| (f.mesh, f.depth)),
            Some((garment, 2.0))
        );
        assert_eq!(
            r.fragment(25, 55).map(|f| (f.mesh, f.depth)),
            Some((garment, 2.0))
        );
        assert_eq!(r.fragment(40, 40).map(|f| (f.mesh, f.depth)), Some((body, 3.0)));
        assert_eq!(r.fragment(5, 5), None);
        let g = r.mesh_silhouette(garment).iter().filter(|&&c| c).count();
        let b = r.mesh_silhouette(body).iter().filter(|&&c| c).count();
        assert_eq!(g, 10 * 40);
        assert_eq!(b, 40 * 40 - 10 * 30);
        // Attributes follow the mesh each pixel shows.
        let labels = [7.0f32; 4];
        assert_eq!(
            r.interpolate_all(garment, &gf, &labels).iter().flatten().count(),
            g
        );
    }
}

fn uv_sphere(center: [f64; 3], radius: f64, seg: usize, rings: usize) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    for j in 0..=rings {
        let th = std::f64::consts::PI * j as f64 / rings as f64;
        for i in 0..seg {
            let ph = std::f64::consts::TAU * i as f64 / seg as f64;
            v.push([
                center[0] + radius * th.sin() * ph.cos(),
                center[1] + radius * th.sin() * ph.sin(),
                center[2] + radius * th.cos(),
            ]);
        }
    }
    let id = |i: usize, j: usize| (j * seg + i % seg) as u32;
    let mut f = Vec::new();
    for j in 0..rings {
        for i in 0..seg {
            // Counter-clockwise seen from outside.
            f.push([id(i, j), id(i + 1, j + 1), id(i + 1, j)]);
            f.push([id(i, j), id(i, j + 1), id(i + 1, j + 1)]);
        }
    }
    (v, f)
}

#[test]
fn sphere_silhouette_matches_the_analytic_disc() {
    let (r, d) = (1.0, 4.0);
    // Poles on the optical axis would make the rim coarse; the sphere's rim here is its equator band.
    let (v, f) = uv_sphere([0.0, 0.0, d], r, 256, 128);
    let screen: Vec<[f32; 3]> = v.iter().map(|&p| project(p)).collect();
    let raster = rasterize(&screen, &f, 256, 256, &RasterOptions::default()).unwrap();
    let radius_px = F * r / (d * d - r * r).sqrt();
    let disc = std::f64::consts::PI * radius_px * radius_px;
    let count = raster.covered_count() as f64;
    assert!((count - disc).abs() / disc < 0.01, "count {count} disc {disc}");
    let img = raster.silhouette_image();
    assert_eq!(img.dimensions(), (256, 256));
    assert_eq!(img.get_pixel(128, 128).0, [255]);
    assert_eq!(img.get_pixel(2, 2).0, [0]);
    assert_eq!(
        img.pixels().filter(|p| p.0[0] == 255).count(),
        raster.covered_count()
    );
    // The near cap is what shows: depth at the centre is d - r, and we see the outside of the sphere.
    let centre = raster.fragment(128, 128).unwrap();
    assert!((centre.depth as f64 - (d - r)).abs() < 1e-3, "{}", centre.depth);
    let fronts = raster
        .front
        .iter()
        .zip(raster.silhouette())
        .filter(|(f, c)| **f && *c)
        .count();
    assert_eq!(fronts, raster.covered_count());
}

#[test]
fn empty_pixels_are_marked_and_bands_match_one_thread() {
    let (v, f) = uv_sphere([0.3, -0.2, 3.0], 0.5, 64, 32);
    let screen: Vec<[f32; 3]> = v.iter().map(|&p| project(p)).collect();
    let one = rasterize(&screen, &f, 256, 200, &seq()).unwrap();
    let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
    let many = pool.install(|| rasterize(&screen, &f, 256, 200, &RasterOptions::default()).unwrap());
    assert_eq!(one, many);
    let mut empty = 0;
    for i in 0..one.face.len() {
        if one.face[i] == u32::MAX {
            empty += 1;
            assert_eq!(
                (one.mesh[i], one.depth[i], one.bary[i]),
                (u32::MAX, f32::INFINITY, [0.0; 3])
            );
        } else {
            assert!(one.depth[i].is_finite() && one.mesh[i] == 0);
        }
    }
    assert!(empty > 10_000 && one.covered_count() > 10_000);
}

#[test]
fn degenerate_and_invalid_triangles_are_skipped() {
    let nan = f32::NAN;
    let verts = vec![
        [10.0, 10.0, 2.0],
        [30.0, 10.0, 2.0],
        [20.0, 30.0, 2.0],
        [40.0, 40.0, 2.0], // 3: collinear with 0 and 4
        [25.0, 25.0, 2.0],
        [nan, 20.0, 2.0],  // 5
        [20.0, 20.0, nan], // 6
        [20.0, 20.0, -1.0],
        [20.0, 20.0, 0.0],
        [1e30, 20.0, 2.0],
        [f32::INFINITY, 20.0, 2.0],
        [10.001, 10.0, 2.0], // 11: within a sub-pixel of vertex 0
    ];
    let bad = vec![
        [0u32, 3, 4],
        [0, 0, 1],
        [0, 1, 5],
        [0, 1, 6],
        [0, 1, 7],
        [0, 1, 8],
        [0, 1, 9],
        [0, 1, 10],
        [0, 11, 3],
    ];
    let r = rasterize(&verts, &bad, 64, 64, &seq()).unwrap();
    assert_eq!(r.covered_count(), 0);
    assert!(r.depth.iter().all(|d| *d == f32::INFINITY));
    let mut with_good = bad.clone();
    with_good.push([0, 1, 2]);
    let r = rasterize(&verts, &with_good, 64, 64, &RasterOptions::default()).unwrap();
    assert!(r.covered_count() > 150);
    assert!(r.face.iter().all(|&f| f == u32::MAX || f as usize == bad.len()));
    // Zero-sized images are valid and empty.
    assert_eq!(rasterize(&verts, &with_good, 0, 0, &seq()).unwrap().face.len(), 0);
}
