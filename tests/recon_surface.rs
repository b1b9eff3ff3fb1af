//! The implicit-surface stages in the full pipeline, at small sizes on a small synthetic dress: the
//! registered mesh is denser than the template, holds its curve loops and one topology in every frame,
//! is closer to the true garment than the curve-aligned template, and a re-run resumes from checkpoints.

use recmv::body::BodyModel;
use recmv::garment::GarmentType;
use recmv::metrics::{ChamferOptions, chamfer};
use recmv::recon::surface::SurfaceOptions;
use recmv::recon::surface::consistency::ConsistencyOptions;
use recmv::recon::surface::igr::IgrOptions;
use recmv::recon::surface::net::SdfConfig;
use recmv::recon::{
    self, CancelToken, CheckpointStore, CollectProgress, MemoryCheckpoints, Preset, ProgressEvent,
    ReconOptions,
};
use recmv::synth::{Motion, SynthOptions, generate};

/// Sizes a debug build runs in seconds: a narrow network, short fits, coarse grids.
fn small_sizes() -> SurfaceOptions {
    SurfaceOptions {
        sdf: SdfConfig {
            width: 64,
            hidden_layers: 3,
            ..SdfConfig::default()
        },
        igr: IgrOptions {
            steps: 100,
            surface_batch: 512,
            space_batch: 256,
            ..IgrOptions::default()
        },
        template_samples: 10_000,
        consistency: ConsistencyOptions {
            iterations: 24,
            remesh_every: 8,
            cells: 40,
            ..ConsistencyOptions::default()
        },
        working_side: 192,
        final_cells: 48,
        registered_vertices: 10_000,
    }
}

fn stage_progress(events: &CollectProgress, name: &str) -> usize {
    events
        .0
        .lock()
        .unwrap()
        .iter()
        .filter(|e| matches!(e, ProgressEvent::Progress { stage, .. } if stage == name))
        .count()
}

#[test]
fn surfaces_bring_a_dress_closer_to_the_truth_and_resume_from_their_checkpoints() {
    let body = BodyModel::embedded().unwrap();
    let synth = generate(
        &body,
        &SynthOptions {
            garments: vec![GarmentType::Dress],
            motion: Motion::Rotate,
            frames: 8,
            size: 192,
            seed: 5,
            noise: 0,
        },
    )
    .unwrap();
    let run = |sizes: Option<SurfaceOptions>, checkpoints: &MemoryCheckpoints, progress: &CollectProgress| {
        let options = ReconOptions {
            garments: vec![GarmentType::Dress],
            preset: Preset::Preview,
            template_only: false,
            sizes,
            dynamics_sizes: None,
        };
        recon::run(
            &synth.capture,
            &body,
            &options,
            progress,
            &CancelToken::new(),
            checkpoints,
        )
        .unwrap()
    };
    let curves_only = run(None, &MemoryCheckpoints::default(), &CollectProgress::default());
    let (checkpoints, progress) = (MemoryCheckpoints::default(), CollectProgress::default());
    let surfaces = run(Some(small_sizes()), &checkpoints, &progress);

    let truth = &synth.garments[0].mesh;
    let cd = |mesh| chamfer(mesh, truth, &ChamferOptions::default()).unwrap().cd_cm;
    let (aligned, registered) = (&curves_only.templates[0], &surfaces.templates[0]);
    let (before, after) = (cd(&aligned.mesh), cd(&registered.mesh));
    println!(
        "canonical CD to the truth: curve-aligned template {before:.3} cm ({} vertices), registered \
         {after:.3} cm ({} vertices)",
        aligned.mesh.vertices.len(),
        registered.mesh.vertices.len()
    );
    assert!(
        after < 0.9 * before,
        "registered {after} cm vs aligned {before} cm"
    );
    assert!(registered.mesh.vertices.len() >= 2 * aligned.mesh.vertices.len());
    registered.check().unwrap();
    assert!(surfaces.report.method.contains("implicit"));
    let track = &surfaces.sequence.garments[0];
    assert_eq!(track.faces, registered.mesh.faces);
    assert!(
        track
            .frames
            .iter()
            .all(|f| f.len() == registered.mesh.vertices.len())
    );

    assert!(stage_progress(&progress, "surface") > 0 && stage_progress(&progress, "register") > 0);
    assert!(checkpoints.load("surface").is_some() && checkpoints.load("register").is_some());
    let again = CollectProgress::default();
    let resumed = run(Some(small_sizes()), &checkpoints, &again);
    assert_eq!(
        stage_progress(&again, "surface") + stage_progress(&again, "register"),
        0
    );
    assert!(resumed.templates == surfaces.templates, "restored meshes differ");
}
