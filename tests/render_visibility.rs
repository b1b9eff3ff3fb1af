//! Known-answer tests of depth-test visibility: points against walls, sphere vertices facing the camera.
//! The sphere's analytic answer is that a surface point is seen exactly when its normal faces the camera.

use recmv::render::{
    DepthSampling, Occluders, RasterOptions, mesh_vertices_visible, point_visible, point_visible_with,
    points_visible, rasterize, rasterize_many, sample_depth,
};

const F: f64 = 400.0;
const C: f64 = 100.0;

fn project(p: [f64; 3]) -> [f32; 3] {
    [
        (F * p[0] / p[2] + C) as f32,
        (F * p[1] / p[2] + C) as f32,
        p[2] as f32,
    ]
}

fn wall() -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    (
        vec![
            [50.0, 50.0, 2.0],
            [150.0, 50.0, 2.0],
            [150.0, 150.0, 2.0],
            [50.0, 150.0, 2.0],
        ],
        vec![[0, 1, 2], [0, 2, 3]],
    )
}

#[test]
fn points_behind_a_wall_are_hidden_and_in_front_are_seen() {
    let (v, f) = wall();
    let r = rasterize(&v, &f, 200, 200, &RasterOptions::default()).unwrap();
    for sampling in [DepthSampling::Nearest, DepthSampling::Bilinear] {
        let vis = |p: [f32; 3]| point_visible_with(&r, p, 1e-3, sampling);
        assert!(!vis([100.3, 99.6, 3.0]), "behind");
        assert!(vis([100.3, 99.6, 1.5]), "in front");
        assert!(vis([100.3, 99.6, 2.0]), "on the wall");
        assert!(!vis([100.3, 99.6, 2.01]), "just behind, beyond tolerance");
        assert!(vis([20.0, 20.0, 30.0]), "beside the wall nothing occludes");
        assert!(!vis([-3.0, 20.0, 1.0]), "outside the image");
        assert!(!vis([210.0, 20.0, 1.0]), "outside the image");
        assert!(!vis([f32::NAN, 20.0, 1.0]), "NaN");
        assert!(!vis([20.0, 20.0, -1.0]), "behind the camera");
    }
    assert!(!point_visible(&r, [60.0, 60.0, 2.5], 0.1));
    assert!(point_visible(&r, [60.0, 60.0, 2.5], 0.6));
    let many = points_visible(
        &r,
        &[[100.0, 100.0, 3.0], [100.0, 100.0, 1.0]],
        0.0,
        DepthSampling::Nearest,
    );
    assert_eq!(many, vec![false, true]);
}

#[test]
fn bilinear_sampling_follows_slopes_and_ignores_empty_neighbours() {
    // A plane sloping in depth from 2.1 at u = 10 to 2.9 at u = 90; its true depth has 1/z affine in u.
    let (z0, z1) = (2.1f64, 2.9f64);
    let truth = |u: f64| 1.0 / (1.0 / z0 + (u - 10.0) / 80.0 * (1.0 / z1 - 1.0 / z0));
    let (a, b) = (z0 as f32, z1 as f32);
    let v = vec![[10.0, 10.0, a], [90.0, 10.0, b], [90.0, 90.0, b], [10.0, 90.0, a]];
    let f = vec![[0u32, 1, 2], [0, 2, 3]];
    let r = rasterize(&v, &f, 100, 100, &RasterOptions::default()).unwrap();
    let bl = sample_depth(&r, 40.5, 40.0, DepthSampling::Bilinear).unwrap() as f64;
    let nn = sample_depth(&r, 40.5, 40.0, DepthSampling::Nearest).unwrap() as f64;
    assert!((bl - truth(40.5)).abs() < 1e-4, "{bl} {}", truth(40.5));
    assert!((nn - truth(40.5)).abs() > 3e-3, "{nn} {}", truth(40.5));
    // At the left edge (pixel centres from u = 10 on are covered, the left edge is inside): mostly empty
    // neighbours make the sample empty, mostly covered ones give the covered neighbours' depth.
    assert_eq!(sample_depth(&r, 9.2, 40.0, DepthSampling::Bilinear), None);
    let d = sample_depth(&r, 9.8, 40.0, DepthSampling::Bilinear).unwrap() as f64;
    assert!((d - z0).abs() < 1e-5, "{d}");
    assert_eq!(sample_depth(&r, 5.0, 5.0, DepthSampling::Nearest), None);
    assert_eq!(sample_depth(&r, 150.0, 5.0, DepthSampling::Bilinear), None);
}

fn sphere(center: [f64; 3], radius: f64, seg: usize, rings: usize) -> (Vec<[f64; 3]>, Vec<[u32; 3]>) {
    let mut v = Vec::new();
    for j in 0..=rings {
        let th = std::f64::consts::PI * j as f64 / rings as f64;
        for i in 0..seg {
            let ph = std::f64::consts::TAU * i as f64 / seg as f64;
            v.push([
                center[0] + radius * th.sin() * ph.cos(),
                center[1] + radius * th.cos(),
                center[2] + radius * th.sin() * ph.sin(),
            ]);
        }
    }
    let id = |i: usize, j: usize| (j * seg + i % seg) as u32;
    let mut f = Vec::new();
    for j in 0..rings {
        for i in 0..seg {
            f.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
            f.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
        }
    }
    (v, f)
}

/// Cosine between a sphere point's outward normal and the direction to the camera at the origin.
fn facing(p: [f64; 3], c: [f64; 3]) -> f64 {
    let n = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
    let nn = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
    let pn = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
    -(n[0] * p[0] + n[1] * p[1] + n[2] * p[2]) / (nn * pn)
}

#[test]
fn sphere_vertices_are_visible_exactly_where_they_face_the_camera() {
    let c = [0.1, -0.05, 3.0];
    let (v, f) = sphere(c, 0.6, 96, 48);
    let screen: Vec<[f32; 3]> = v.iter().map(|&p| project(p)).collect();
    let opts = RasterOptions::default();
    // The tolerance covers the sag of a non-incident neighbour face's plane, a few mm here; the far side
    // is at least 2 * 0.6 * 0.2 = 0.24 m behind.
    let own = mesh_vertices_visible(
        &screen,
        &f,
        Occluders::Own {
            width: 200,
            height: 200,
            options: &opts,
        },
        0.01,
    )
    .unwrap();
    let (mut checked, mut seen) = (0, 0);
    for (k, &p) in v.iter().enumerate() {
        let cos = facing(p, c);
        // Within a few pixels of the rim (|cos| < 0.2 is under 3 px here) the answer depends on the
        // tessellation and the pixel grid; away from it, it is the analytic one.
        if cos.abs() > 0.2 {
            assert_eq!(own[k], cos > 0.0, "vertex {k} cos {cos}");
            checked += 1;
            seen += own[k] as usize;
        }
    }
    assert!(
        checked > 3000 && seen > 900 && checked - seen > 1500,
        "{checked} {seen}"
    );

    // Against a raster of the same sphere, pixel-centre depths need a tolerance for the slope; with it,
    // bilinear sampling gives the same answer away from the rim.
    let raster = rasterize(&screen, &f, 200, 200, &opts).unwrap();
    let sampled = mesh_vertices_visible(
        &screen,
        &f,
        Occluders::Raster {
            raster: &raster,
            sampling: DepthSampling::Bilinear,
        },
        0.02,
    )
    .unwrap();
    for (k, &p) in v.iter().enumerate() {
        let cos = facing(p, c);
        if cos.abs() > 0.3 {
            assert_eq!(sampled[k], cos > 0.0, "vertex {k} cos {cos}");
        }
    }
}

#[test]
fn garment_points_are_hidden_by_a_body_in_front() {
    // Body sphere in front of the right half of a garment plane; the plane's vertices behind it are hidden.
    let (bv, bf) = sphere([0.4, 0.0, 2.0], 0.3, 48, 24);
    let body: Vec<[f32; 3]> = bv.iter().map(|&p| project(p)).collect();
    let mut gv = Vec::new();
    for j in 0..=10 {
        for i in 0..=10 {
            gv.push(project([-0.6 + 0.12 * i as f64, -0.6 + 0.12 * j as f64, 3.0]));
        }
    }
    let gf: Vec<[u32; 3]> = (0..10)
        .flat_map(|j| (0..10).map(move |i| (i, j)))
        .flat_map(|(i, j)| {
            let a = j * 11 + i;
            [[a, a + 1, a + 12], [a, a + 12, a + 11]]
        })
        .collect();
    let r = rasterize_many(
        &[(&body[..], &bf[..]), (&gv[..], &gf[..])],
        200,
        200,
        &RasterOptions::default(),
    )
    .unwrap();
    let vis = mesh_vertices_visible(
        &gv,
        &gf,
        Occluders::Raster {
            raster: &r,
            sampling: DepthSampling::Nearest,
        },
        1e-3,
    )
    .unwrap();
    for (k, p) in gv.iter().enumerate() {
        // The body's silhouette in the image: the disc around its projected centre.
        let (cu, cv) = (F * 0.4 / 2.0 + C, C);
        let rad = F * 0.3 / (2.0f64 * 2.0 + 0.16 - 0.09).sqrt();
        let dist = ((p[0] as f64 - cu).powi(2) + (p[1] as f64 - cv).powi(2)).sqrt();
        // Off-axis the silhouette is a slightly elongated ellipse, hence the margin.
        if dist < rad - 4.0 {
            assert!(!vis[k], "vertex {k} behind the body");
        } else if dist > rad + 4.0 {
            assert!(vis[k], "vertex {k} in the open");
        }
    }
    assert!(vis.iter().filter(|&&b| !b).count() >= 4);
}
