//! On-disk evaluation: a result folder (meshes.zip or meshes/) against a gt/ folder written here, with known
//! answers (a 1 cm normal offset gives CD 1 cm), mask IoU through a mask source, and errors naming files.

use std::fs;
use std::fs::File;
use std::path::Path;

use recmv::export::{GarmentTrack, Sequence, frame_entry_name, write_frames_zip, write_obj};
use recmv::garment::GarmentType;
use recmv::geometry::Mesh;
use recmv::metrics::{EvalOptions, EvalReport, MaskSource, MetricsError, eval, visible_silhouettes};

/// Metres per frame along x: 1/128 m = 0.78125 cm.
const STEP: f32 = 1.0 / 128.0;

fn sphere(r: f64, center: [f64; 3], seg: usize, rings: usize) -> Mesh {
    recmv::geometry::shapes::uv_sphere(r, center, seg, rings)
}

/// The two garments' true rest meshes: an upper sphere and a smaller one below it.
fn garments() -> Vec<(&'static str, GarmentType, Mesh)> {
    vec![
        (
            "long_sleeve_upper",
            GarmentType::LongSleeveUpper,
            sphere(0.3, [0.0, -0.3, 2.5], 48, 24),
        ),
        (
            "long_pants",
            GarmentType::LongPants,
            sphere(0.25, [0.0, 0.3, 2.5], 40, 20),
        ),
    ]
}

fn moved(v: &[[f32; 3]], k: usize) -> Vec<[f32; 3]> {
    v.iter().map(|p| [p[0] + STEP * k as f32, p[1], p[2]]).collect()
}

/// Pushes every vertex 1 cm out along its (radial) normal.
fn offset(mesh: &Mesh) -> Vec<[f32; 3]> {
    let n = mesh.vertex_normals();
    mesh.vertices
        .iter()
        .zip(&n)
        .map(|(p, n)| [0, 1, 2].map(|c| p[c] + 0.01 * n[c]))
        .collect()
}

fn write_mesh(path: &Path, vertices: &[[f32; 3]], faces: &[[u32; 3]]) {
    fs::create_dir_all(path.parent().unwrap()).unwrap();
    write_obj(vertices, faces, File::create(path).unwrap()).unwrap();
}

/// The result's sequence: the truth offset by 1 cm along normals, moving the same way.
fn result_sequence(frames: usize) -> Sequence {
    Sequence {
        fps: 30.0,
        garments: garments()
            .into_iter()
            .map(|(name, garment_type, mesh)| {
                let canonical = offset(&mesh);
                GarmentTrack {
                    name: name.into(),
                    garment_type,
                    faces: mesh.faces.clone(),
                    frames: (0..frames).map(|k| moved(&canonical, k)).collect(),
                    canonical,
                    colours: None,
                }
            })
            .collect(),
    }
}

/// Writes `root/gt` (meshes/ and canonical/) and `root/result` (meshes.zip and canonical/).
fn write_pair(root: &Path, frames: usize) {
    for (name, _, mesh) in garments() {
        for k in 0..frames {
            let path = root.join("gt/meshes").join(frame_entry_name(name, k));
            write_mesh(&path, &moved(&mesh.vertices, k), &mesh.faces);
        }
        write_mesh(
            &root.join(format!("gt/canonical/{name}.obj")),
            &mesh.vertices,
            &mesh.faces,
        );
        write_mesh(
            &root.join(format!("result/canonical/{name}.obj")),
            &offset(&mesh),
            &mesh.faces,
        );
    }
    write_result_zip(root, &result_sequence(frames));
}

fn write_result_zip(root: &Path, seq: &Sequence) {
    fs::create_dir_all(root.join("result")).unwrap();
    write_frames_zip(seq, File::create(root.join("result/meshes.zip")).unwrap()).unwrap();
}

fn options() -> EvalOptions {
    // Fewer samples than the default keep the debug-build test quick; the sphere gap is uniform anyway.
    EvalOptions {
        samples: 4000,
        ..EvalOptions::default()
    }
}

fn run(
    root: &Path,
    options: &EvalOptions,
    masks: Option<&dyn MaskSource>,
) -> Result<EvalReport, MetricsError> {
    eval(&root.join("result"), &root.join("gt"), options, masks)
}

#[test]
fn a_one_centimetre_normal_offset_gives_cd_of_one_centimetre() {
    let dir = tempfile::tempdir().unwrap();
    write_pair(dir.path(), 4);
    let report = run(dir.path(), &options(), None).unwrap();
    assert_eq!(report.frames, 4);
    assert_eq!(report.evaluated_frames, vec![0, 1, 2, 3]);
    let names: Vec<&str> = report.garments.iter().map(|g| g.name.as_str()).collect();
    assert_eq!(names, ["long_pants", "long_sleeve_upper"]);
    for g in &report.garments {
        // The offset sphere's faces are 1 cm out, less the tessellation's sagitta share (0.2% here).
        assert!((g.cd_cm_mean - 1.0).abs() < 0.01, "{g:?}");
        assert!((g.cd_cm_result_to_truth - 1.0).abs() < 0.01 && (g.cd_cm_truth_to_result - 1.0).abs() < 0.01);
        assert_eq!(g.cd_cm_per_frame.len(), 4);
        assert!(g.cd_cm_per_frame.iter().all(|c| (c - 1.0).abs() < 0.01));
        assert!((g.cd_cm_canonical.unwrap() - 1.0).abs() < 0.01);
        // Both move by exactly 1/128 m per frame, up to f32 rounding of the moved positions.
        for ccv in [g.ccv_cm_result.unwrap(), g.ccv_cm_truth.unwrap()] {
            assert!((ccv - 0.78125).abs() < 1e-4, "{ccv}");
        }
        assert!(g.ccv_cm_diff.unwrap() < 1e-4 && g.ccv_cm_signed_diff.unwrap().abs() < 1e-4);
        assert!(g.accel_cm_result.unwrap() < 1e-4 && g.accel_cm_truth.unwrap() < 1e-4);
        assert!(g.iou_mean.is_none() && g.iou_per_frame.is_none() && g.iou_truth_mean.is_none());
    }
    // JSON round trip, and the table has a row per garment with its CD.
    let path = dir.path().join("report.json");
    report.write_json(&path).unwrap();
    let back: EvalReport = serde_json::from_str(&fs::read_to_string(&path).unwrap()).unwrap();
    // serde_json parses floats to within an ulp, not always to the same bits.
    assert_eq!(
        (back.frames, back.evaluated_frames.clone()),
        (report.frames, report.evaluated_frames.clone())
    );
    for (b, g) in back.garments.iter().zip(&report.garments) {
        assert_eq!(b.name, g.name);
        assert!(
            (b.cd_cm_mean - g.cd_cm_mean).abs() < 1e-12
                && (b.ccv_cm_diff.unwrap() - g.ccv_cm_diff.unwrap()).abs() < 1e-12
        );
        assert_eq!(b.cd_cm_per_frame.len(), g.cd_cm_per_frame.len());
    }
    let json: serde_json::Value = serde_json::from_str(&report.to_json().unwrap()).unwrap();
    assert!(json["garments"][0].get("iou_mean").is_none());
    assert!(json["garments"][0]["ccv_cm_diff"].is_number());
    let table = report.to_string();
    assert_eq!(table.lines().count(), 4, "{table}");
    assert!(table.lines().nth(1).unwrap().starts_with("garment"));
    for g in &report.garments {
        let row = table.lines().find(|l| l.starts_with(&g.name)).unwrap();
        assert!(row.contains(&format!("{:.3}", g.cd_cm_mean)), "{row}");
        assert!(row.trim_end().ends_with('-'), "no IoU without masks: {row}");
    }
}

#[test]
fn an_unzipped_result_folder_gives_the_same_report_and_stride_picks_frames() {
    let dir = tempfile::tempdir().unwrap();
    write_pair(dir.path(), 5);
    let opts = EvalOptions {
        frame_stride: 2,
        ..options()
    };
    let zipped = run(dir.path(), &opts, None).unwrap();
    assert_eq!(zipped.evaluated_frames, vec![0, 2, 4]);
    assert_eq!(zipped.garments[0].cd_cm_per_frame.len(), 3);
    fs::remove_file(dir.path().join("result/meshes.zip")).unwrap();
    for g in result_sequence(5).garments {
        for (k, frame) in g.frames.iter().enumerate() {
            let path = dir
                .path()
                .join("result/meshes")
                .join(frame_entry_name(&g.name, k));
            write_mesh(&path, frame, &g.faces);
        }
    }
    let unzipped = run(dir.path(), &opts, None).unwrap();
    assert_eq!(unzipped, zipped);
    // CCV and accel use all five frames whatever the stride: four pairs, three triples, so still exact.
    assert!((unzipped.garments[0].ccv_cm_truth.unwrap() - 0.78125).abs() < 1e-4);
}

/// Renders through a pinhole camera 256 px wide; labels are precomputed silhouettes of given meshes.
struct Labels {
    masks: Vec<Vec<Vec<bool>>>,
    names: Vec<String>,
    size: (usize, usize),
}

fn pinhole(p: [f32; 3]) -> [f32; 3] {
    [300.0 * p[0] / p[2] + 128.0, 300.0 * p[1] / p[2] + 128.0, p[2]]
}

impl Labels {
    /// Labels from the visible silhouettes of `frames[k][g]` (meshes per frame, garments in name order).
    fn from_meshes(names: &[&str], frames: &[Vec<Mesh>], size: (usize, usize)) -> Self {
        let masks = frames
            .iter()
            .map(|meshes| {
                let views: Vec<_> = meshes
                    .iter()
                    .map(|m| (m.vertices.as_slice(), m.faces.as_slice()))
                    .collect();
                visible_silhouettes(&views, pinhole, size.0, size.1).unwrap()
            })
            .collect();
        Self {
            masks,
            names: names.iter().map(|s| s.to_string()).collect(),
            size,
        }
    }
}

impl MaskSource for Labels {
    fn image_size(&self, _frame: usize) -> (usize, usize) {
        (256, 256)
    }
    fn project(&self, _frame: usize, point: [f32; 3]) -> [f32; 3] {
        pinhole(point)
    }
    fn label_mask(&self, frame: usize, garment: &str) -> Option<Vec<bool>> {
        // Frame 1 has no parsing for the pants, to check that skipped pairs stay out of the mean.
        if frame == 1 && garment == "long_pants" {
            return None;
        }
        let g = self.names.iter().position(|n| n == garment)?;
        let mut mask = self.masks[frame][g].clone();
        mask.resize(self.size.0 * self.size.1, false);
        Some(mask)
    }
}

#[test]
fn mask_iou_through_a_mask_source() {
    let dir = tempfile::tempdir().unwrap();
    write_pair(dir.path(), 3);
    let names = ["long_pants", "long_sleeve_upper"];
    let mut ordered = garments();
    ordered.reverse();
    let frames = |f: &dyn Fn(&Mesh, usize) -> Vec<[f32; 3]>| -> Vec<Vec<Mesh>> {
        (0..3)
            .map(|k| {
                ordered
                    .iter()
                    .map(|(_, _, m)| Mesh::new(f(m, k), m.faces.clone()))
                    .collect()
            })
            .collect()
    };
    // Labels from the result itself: a perfect match.
    let own = Labels::from_meshes(&names, &frames(&|m, k| moved(&offset(m), k)), (256, 256));
    let report = run(dir.path(), &options(), Some(&own)).unwrap();
    for g in &report.garments {
        assert_eq!(g.iou_mean, Some(1.0), "{}", g.name);
        // The truth is 1 cm smaller in radius than the labels it is scored against here.
        let ceiling = g.iou_truth_mean.unwrap();
        assert!(ceiling > 0.9 && ceiling < 0.97, "{}: {ceiling}", g.name);
    }
    assert_eq!(
        report.garments[0].iou_per_frame,
        Some(vec![Some(1.0), None, Some(1.0)])
    );
    // Labels from the truth, 1 cm smaller in radius (25-30 cm): the IoU drops by about 2 * 1/27.
    let truth = Labels::from_meshes(&names, &frames(&|m, k| moved(&m.vertices, k)), (256, 256));
    let report = run(dir.path(), &options(), Some(&truth)).unwrap();
    for g in &report.garments {
        let iou = g.iou_mean.unwrap();
        assert!(iou > 0.9 && iou < 0.97, "{}: {iou}", g.name);
        assert_eq!(g.iou_truth_mean, Some(1.0), "{}", g.name);
    }
    assert!(
        report
            .to_string()
            .contains(&format!("{:.3}", report.garments[1].iou_mean.unwrap()))
    );
    // A label mask of the wrong size is an error naming the frame and garment.
    let wrong = Labels {
        size: (256, 255),
        ..truth
    };
    let err = run(dir.path(), &options(), Some(&wrong)).unwrap_err().to_string();
    assert!(err.contains("frame 0") && err.contains("long_pants"), "{err}");
}

#[test]
fn missing_frames_and_garments_are_errors_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    write_pair(dir.path(), 4);
    // A result with one frame too few.
    let mut seq = result_sequence(3);
    write_result_zip(dir.path(), &seq);
    let err = run(dir.path(), &options(), None).unwrap_err();
    assert!(matches!(err, MetricsError::MissingFile { .. }));
    assert!(
        err.to_string().contains("meshes.zip:long_pants_000003.obj"),
        "{err}"
    );
    // A result garment the truth does not have.
    seq = result_sequence(4);
    seq.garments[1].name = "skirt".into();
    write_result_zip(dir.path(), &seq);
    let err = run(dir.path(), &options(), None).unwrap_err().to_string();
    assert!(
        err.contains("skirt_000000.obj") && err.contains("no ground-truth"),
        "{err}"
    );
    // A gap in the truth.
    write_result_zip(dir.path(), &result_sequence(4));
    fs::remove_file(dir.path().join("gt/meshes/long_pants_000002.obj")).unwrap();
    let err = run(dir.path(), &options(), None).unwrap_err().to_string();
    assert!(err.contains("gt/meshes/long_pants_000002.obj"), "{err}");
    // No meshes at all.
    let err = eval(
        &dir.path().join("nowhere"),
        &dir.path().join("gt"),
        &options(),
        None,
    )
    .unwrap_err();
    assert!(matches!(err, MetricsError::NoMeshes { .. }), "{err}");
}

#[test]
fn a_corrupt_obj_names_its_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    write_pair(dir.path(), 3);
    let path = dir.path().join("gt/meshes/long_sleeve_upper_000001.obj");
    fs::write(&path, "v 0 0 0\nv 1 0 0\nv 0 x 0\nf 1 2 3\n").unwrap();
    let err = run(dir.path(), &options(), None).unwrap_err().to_string();
    assert!(
        err.contains("long_sleeve_upper_000001.obj") && err.contains("line 3"),
        "{err}"
    );
}

#[test]
fn a_changing_topology_is_an_error_naming_the_frame_file() {
    let dir = tempfile::tempdir().unwrap();
    write_pair(dir.path(), 3);
    let other = sphere(0.3, [0.0, -0.3, 2.5], 40, 24);
    write_mesh(
        &dir.path().join("gt/meshes/long_sleeve_upper_000002.obj"),
        &other.vertices,
        &other.faces,
    );
    let err = run(dir.path(), &options(), None).unwrap_err();
    assert!(matches!(err, MetricsError::TopologyChanged { .. }));
    assert!(err.to_string().contains("long_sleeve_upper_000002.obj"), "{err}");
}
