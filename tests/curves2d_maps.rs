//! 2D curve extraction on hand-made label maps with known geometry, REC-MV endpoint pairs snapped to
//! the garment contour, and maps that hold nothing useful (empty, tiny, out-of-range labels).

use image::{GrayImage, Luma, RgbImage};
use recmv::capture::{CurveLabel, Frame, LabelScheme};
use recmv::garment::{CurveName, GarmentType};
use recmv::recon::curves2d::{ExtractOptions, extract_frame, frame_curves, from_curve_labels};

const OUTFIT: [GarmentType; 2] = [GarmentType::LongSleeveUpper, GarmentType::LongPants];
const W: u32 = 200;
const H: u32 = 360;

/// ATR labels: face 11 over an upper-clothes box 4 (x 80..120, y 100..200) over pants 6 (y 200..320),
/// arms 14 (subject's left, image right) and 15 along the box's sides, shoes 9 and 10 under the pants.
fn scene() -> GrayImage {
    let mut m = GrayImage::new(W, H);
    let mut fill = |x0: u32, x1: u32, y0: u32, y1: u32, l: u8| {
        for y in y0..y1 {
            for x in x0..x1 {
                m.put_pixel(x, y, Luma([l]));
            }
        }
    };
    fill(90, 110, 60, 100, 11);
    fill(80, 120, 100, 200, 4);
    fill(80, 100, 200, 320, 6);
    fill(100, 120, 200, 320, 6);
    fill(120, 130, 110, 230, 14);
    fill(70, 80, 110, 230, 15);
    fill(100, 120, 320, 330, 9);
    fill(80, 100, 320, 330, 10);
    m
}

/// A front-facing skeleton matching the scene: the subject's left on the image right.
fn joints() -> [[f32; 2]; 24] {
    let mut j = [[0.0f32; 2]; 24];
    let set = |j: &mut [[f32; 2]; 24], i: usize, p: [f32; 2]| j[i] = p;
    for (i, p) in [
        (0, [100.0, 195.0]),
        (1, [110.0, 200.0]),
        (2, [90.0, 200.0]),
        (3, [100.0, 170.0]),
        (4, [110.0, 260.0]),
        (5, [90.0, 260.0]),
        (6, [100.0, 140.0]),
        (7, [110.0, 318.0]),
        (8, [90.0, 318.0]),
        (9, [100.0, 120.0]),
        (10, [110.0, 328.0]),
        (11, [90.0, 328.0]),
        (12, [100.0, 100.0]),
        (13, [108.0, 102.0]),
        (14, [92.0, 102.0]),
        (15, [100.0, 80.0]),
        (16, [125.0, 112.0]),
        (17, [75.0, 112.0]),
        (18, [125.0, 170.0]),
        (19, [75.0, 170.0]),
        (20, [125.0, 215.0]),
        (21, [75.0, 215.0]),
        (22, [125.0, 228.0]),
        (23, [75.0, 228.0]),
    ] {
        set(&mut j, i, p);
    }
    j
}

fn frame(parsing: GrayImage, curve_labels: Vec<CurveLabel>) -> Frame {
    let (w, h) = parsing.dimensions();
    Frame {
        index: 7,
        image: RgbImage::new(w, h),
        parsing,
        mask: None,
        pose: [0.0; 72],
        trans: [0.0; 3],
        curve_labels,
    }
}

fn points(lines: &[Vec<[f32; 2]>]) -> Vec<[f32; 2]> {
    lines.iter().flatten().copied().collect()
}

#[test]
fn a_box_of_upper_clothes_over_pants_gives_the_exact_hem_and_neckline() {
    let f = frame(scene(), Vec::new());
    let out = extract_frame(
        &f,
        LabelScheme::Atr,
        &OUTFIT,
        &joints(),
        &[],
        &ExtractOptions::default(),
    );
    assert_eq!(out.frame, 7);
    let names: Vec<CurveName> = out.curves.iter().map(|c| c.0).collect();
    assert_eq!(
        names,
        [
            CurveName::Neck,
            CurveName::LeftCuff,
            CurveName::RightCuff,
            CurveName::UpperBottom,
            CurveName::LeftPant,
            CurveName::RightPant
        ]
    );
    // The hem: one line midway between pixel rows 199 and 200, across the box's columns 80..=119.
    let hem = out.get(CurveName::UpperBottom).unwrap();
    assert_eq!(hem.len(), 1, "{hem:?}");
    let p = points(hem);
    assert!(p.iter().all(|q| q[1] == 199.5), "{p:?}");
    let (lo, hi) = p
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), q| (a.min(q[0]), b.max(q[0])));
    assert_eq!((lo, hi), (80.0, 119.0));
    for w in hem[0].windows(2) {
        assert!((w[1][0] - w[0][0]).abs() <= 2.0 + 1e-4);
    }
    // The neckline: between the face's columns 90..=109, midway between rows 99 and 100.
    let neck = points(out.get(CurveName::Neck).unwrap());
    assert!(!neck.is_empty() && neck.iter().all(|q| q[1] == 99.5), "{neck:?}");
    let (lo, hi) = neck
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), q| (a.min(q[0]), b.max(q[0])));
    assert_eq!((lo, hi), (90.0, 109.0));
    // Arms along the box's sides face sideways, not along the arm: an arm beside the garment, not a cuff.
    assert!(out.get(CurveName::LeftCuff).unwrap().is_empty());
    assert!(out.get(CurveName::RightCuff).unwrap().is_empty());
    // Pant hems: the subject's left leg (image right, columns 100..=119) over the left shoe.
    let left = points(out.get(CurveName::LeftPant).unwrap());
    let right = points(out.get(CurveName::RightPant).unwrap());
    assert!(left.iter().all(|q| q[1] == 319.5 && q[0] >= 100.0), "{left:?}");
    assert!(right.iter().all(|q| q[1] == 319.5 && q[0] <= 99.0), "{right:?}");
    assert!(!left.is_empty() && !right.is_empty());
}

#[test]
fn sleeve_ends_are_cuffs_on_their_own_side() {
    // Arms leave the box downwards at its lower corners: sleeve ends facing the hands.
    let mut m = scene();
    for y in 110..230 {
        for x in 70..80 {
            m.put_pixel(x, y, Luma([0]));
        }
        for x in 120..130 {
            m.put_pixel(x, y, Luma([0]));
        }
    }
    for y in 150..200 {
        for x in 120..130 {
            m.put_pixel(x, y, Luma([4]));
        }
        for x in 70..80 {
            m.put_pixel(x, y, Luma([4]));
        }
    }
    for y in 200..240 {
        for x in 120..130 {
            m.put_pixel(x, y, Luma([14]));
        }
        for x in 70..80 {
            m.put_pixel(x, y, Luma([15]));
        }
    }
    let f = frame(m, Vec::new());
    let out = extract_frame(
        &f,
        LabelScheme::Atr,
        &OUTFIT,
        &joints(),
        &[],
        &ExtractOptions::default(),
    );
    let left = points(out.get(CurveName::LeftCuff).unwrap());
    let right = points(out.get(CurveName::RightCuff).unwrap());
    assert!(
        !left.is_empty() && left.iter().all(|q| q[1] == 199.5 && q[0] >= 120.0),
        "{left:?}"
    );
    assert!(
        !right.is_empty() && right.iter().all(|q| q[1] == 199.5 && q[0] <= 79.0),
        "{right:?}"
    );
}

#[test]
fn labelme_endpoint_pairs_snap_to_the_garment_contour() {
    let labels = vec![
        // One pair a few pixels off the hem's ends.
        CurveLabel {
            label: "upper_bottom".into(),
            points: vec![[82.0, 204.0], [117.0, 203.0]],
        },
        // A polyline is kept as given.
        CurveLabel {
            label: "neck".into(),
            points: (0..10).map(|i| [91.0 + 2.0 * i as f32, 99.0]).collect(),
        },
        // Far from any contour: kept raw. Unknown names are skipped.
        CurveLabel {
            label: "left_pant".into(),
            points: vec![[10.0, 10.0], [20.0, 10.0]],
        },
        CurveLabel {
            label: "collar".into(),
            points: vec![[0.0, 0.0], [1.0, 1.0]],
        },
    ];
    let f = frame(scene(), labels);
    let out = from_curve_labels(&f, LabelScheme::Atr, &OUTFIT, &ExtractOptions::default()).unwrap();
    let hem = out.get(CurveName::UpperBottom).unwrap();
    assert_eq!(hem.len(), 1);
    let p = &hem[0];
    assert!(p.iter().all(|q| q[1] == 199.5), "{p:?}");
    assert_eq!((p[0][0], p[p.len() - 1][0]), (82.0, 117.0));
    assert_eq!(out.get(CurveName::Neck).unwrap()[0].len(), 10);
    assert_eq!(
        out.get(CurveName::LeftPant).unwrap(),
        &[vec![[10.0, 10.0], [20.0, 10.0]]]
    );
    assert!(out.get(CurveName::RightCuff).unwrap().is_empty());
    // frame_curves prefers the labels; a frame without labels is extracted.
    assert_eq!(
        frame_curves(
            &f,
            LabelScheme::Atr,
            &OUTFIT,
            &joints(),
            &[],
            &ExtractOptions::default()
        ),
        out
    );
    let bare = frame(scene(), Vec::new());
    assert!(from_curve_labels(&bare, LabelScheme::Atr, &OUTFIT, &ExtractOptions::default()).is_none());
}

#[test]
fn empty_and_odd_maps_give_empty_curves() {
    let opts = ExtractOptions::default();
    let empty = |out: &recmv::recon::curves::stage::FrameCurves| out.curves.iter().all(|(_, l)| l.is_empty());
    let cases = [
        GrayImage::new(W, H),
        GrayImage::new(1, 1),
        GrayImage::new(0, 0),
        GrayImage::from_pixel(64, 64, Luma([255])),
        GrayImage::from_pixel(64, 64, Luma([4])),
    ];
    for m in cases {
        let f = frame(m, Vec::new());
        for j in [joints(), [[f32::NAN; 2]; 24], [[0.0; 2]; 24]] {
            let out = extract_frame(&f, LabelScheme::Atr, &OUTFIT, &j, &[], &opts);
            assert!(empty(&out), "{out:?}");
            assert!(empty(&extract_frame(
                &f,
                LabelScheme::Lip,
                &OUTFIT,
                &j,
                &[],
                &opts
            )));
        }
    }
    // Random labels of every value, unknown joints, no outfit: no panic.
    let mut m = GrayImage::new(50, 40);
    let mut state = 12345u32;
    for p in m.pixels_mut() {
        state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
        *p = Luma([(state >> 16) as u8]);
    }
    let f = frame(m, Vec::new());
    let _ = extract_frame(&f, LabelScheme::Atr, &OUTFIT, &[[f32::NAN; 2]; 24], &[], &opts);
    let _ = extract_frame(
        &f,
        LabelScheme::Lip,
        &[GarmentType::Coat, GarmentType::Skirt],
        &joints(),
        &[],
        &opts,
    );
    assert!(
        extract_frame(&f, LabelScheme::Atr, &[], &joints(), &[], &opts)
            .curves
            .is_empty()
    );
}
