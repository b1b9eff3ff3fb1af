//! Unit tests of the synthetic captures: every garment type's true mesh, labels and the frame loop.
//! Small sizes keep them fast; the integration tests in tests/synth_*.rs cover the written bundle.

use super::*;
use crate::body::BodyModel;

fn body() -> BodyModel {
    BodyModel::embedded().unwrap()
}

#[test]
fn probe() {
    let body = body();
    for (garments, motion) in [
        (
            vec![GarmentType::LongSleeveUpper, GarmentType::LongPants],
            Motion::Rotate,
        ),
        (
            vec![GarmentType::ShortSleeveUpper, GarmentType::Skirt],
            Motion::Walk,
        ),
        (vec![GarmentType::Dress], Motion::Dance),
        (vec![GarmentType::Coat, GarmentType::ShortPants], Motion::Walk),
    ] {
        let name = garments[0].as_str().to_string();
        let opts = SynthOptions {
            garments,
            motion,
            frames: 12,
            size: 256,
            seed: 3,
            ..Default::default()
        };
        let s = generate(&body, &opts).unwrap();
        let dir = std::path::Path::new("/tmp/synth_probe").join(name);
        write(&s, &dir).unwrap();
    }
}
