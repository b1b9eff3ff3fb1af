//! Plausibility ranges on a capture's numbers: shape coefficients, intrinsics and pose angles.
//! Each value outside its range is one problem naming the file and field it came from.

use super::fields::Fields;
use crate::body::{JOINT_NAMES, NUM_JOINTS};
use crate::capture::{Capture, Problem};

/// SMPL's betas are in standard deviations of the shape space; beyond 5 the body is not a person
/// (fitting tools clamp far inside it, and the blend shapes are linear only near the mean).
pub const MAX_ABS_BETA: f32 = 5.0;
/// The field of view across each image axis, in degrees: narrower than a 1° telephoto or wider than a
/// 160° fisheye is a focal length in the wrong unit (normalized, millimetres) rather than a lens.
pub const MIN_FOV_DEG: f64 = 1.0;
pub const MAX_FOV_DEG: f64 = 160.0;
/// fx / fy: pixels of real sensors are square to a few percent; 2:1 is a swapped or mixed-up pair.
pub const MAX_FOCAL_ASPECT: f64 = 2.0;
/// The principal point may sit off-centre (crops) but not more than half an image outside it.
pub const PRINCIPAL_POINT_SLACK: f64 = 0.5;
/// An axis-angle rotation longer than one full turn is not an angle an estimator puts out; the usual
/// cause is degrees where radians belong.
pub const MAX_AXIS_ANGLE: f32 = std::f32::consts::TAU;

/// A number as a person reads it: plain near 1, in exponent form when huge or tiny.
fn num(x: f64) -> String {
    if x != 0.0 && x.is_finite() && !(1e-3..1e6).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// Every number of `capture` outside its range, in file order.
pub fn number_problems(capture: &Capture) -> Vec<Problem> {
    let names = Fields::of(capture.format);
    let mut out = Vec::new();
    for (i, &b) in capture.body.betas.iter().enumerate() {
        if !b.is_finite() || b.abs() > MAX_ABS_BETA {
            out.push(names.beta(
                i,
                format!(
                    "{} is outside [-{MAX_ABS_BETA}, {MAX_ABS_BETA}]",
                    num(f64::from(b))
                ),
            ));
        }
    }
    out.extend(camera_problems(capture, &names));
    for (fi, frame) in capture.frames.iter().enumerate() {
        for j in 0..NUM_JOINTS {
            let aa = &frame.pose[3 * j..3 * j + 3];
            let norm = (aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]).sqrt();
            if !norm.is_finite() {
                out.push(names.pose(fi, 3 * j, format!("joint {j} ({}) is not finite", JOINT_NAMES[j])));
            } else if norm > MAX_AXIS_ANGLE {
                out.push(names.pose(
                    fi,
                    3 * j,
                    format!(
                        "joint {j} ({}): axis-angle norm {norm:.2} rad is over one turn (2π); \
                         degrees instead of radians?",
                        JOINT_NAMES[j]
                    ),
                ));
            }
        }
        if frame.trans.iter().any(|t| !t.is_finite()) {
            out.push(names.trans(fi, format!("{:?} is not finite", frame.trans)));
        }
    }
    out
}

fn camera_problems(capture: &Capture, names: &Fields) -> Vec<Problem> {
    let c = &capture.camera;
    let [w, h] = capture.image_size.map(f64::from);
    let mut out = Vec::new();
    for (key, f, side) in [("fx", c.fx, w), ("fy", c.fy, h)] {
        let fov = 2.0 * (side / (2.0 * f)).atan().to_degrees();
        if !(f.is_finite() && f > 0.0 && (MIN_FOV_DEG..=MAX_FOV_DEG).contains(&fov)) {
            out.push(names.camera(
                key,
                format!(
                    "{} px gives a field of view of {} degrees across {side} px, outside \
                     [{MIN_FOV_DEG}, {MAX_FOV_DEG}] (a focal length in another unit?)",
                    num(f),
                    num(fov)
                ),
            ));
        }
    }
    let aspect = c.fx / c.fy;
    if out.is_empty() && !(1.0 / MAX_FOCAL_ASPECT..=MAX_FOCAL_ASPECT).contains(&aspect) {
        out.push(names.camera(
            "fy",
            format!("fx / fy = {aspect:.3} is beyond {MAX_FOCAL_ASPECT}:1; pixels are nearly square"),
        ));
    }
    for (key, p, side) in [("cx", c.cx, w), ("cy", c.cy, h)] {
        let (lo, hi) = (
            -PRINCIPAL_POINT_SLACK * side,
            (1.0 + PRINCIPAL_POINT_SLACK) * side,
        );
        if !(lo..=hi).contains(&p) {
            out.push(names.camera(
                key,
                format!(
                    "{} px is more than half an image outside the image (allowed [{lo}, {hi}])",
                    num(p)
                ),
            ));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::capture::{BodyModelId, BodySpec, CaptureFormat, Frame, LabelScheme};
    use image::{GrayImage, RgbImage};

    fn capture(format: CaptureFormat) -> Capture {
        Capture {
            fps: 30.0,
            image_size: [100, 80],
            camera: Camera::identity(100.0, 100.0, 50.0, 40.0),
            body: BodySpec {
                model: BodyModelId::OpenBodyV1,
                betas: [0.0; 10],
            },
            scheme: LabelScheme::Atr,
            garments: Vec::new(),
            frames: (0..3)
                .map(|index| Frame {
                    index,
                    image: RgbImage::new(100, 80),
                    parsing: GrayImage::new(100, 80),
                    mask: None,
                    pose: [0.0; 72],
                    trans: [0.0, 0.0, 3.0],
                    curve_labels: Vec::new(),
                })
                .collect(),
            format,
        }
    }

    fn fields(problems: &[Problem]) -> Vec<String> {
        problems
            .iter()
            .map(|p| format!("{}: {}", p.file, p.field.clone().unwrap_or_default()))
            .collect()
    }

    #[test]
    fn sane_numbers_have_no_problems() {
        assert_eq!(number_problems(&capture(CaptureFormat::Bundle)), vec![]);
    }

    #[test]
    fn each_range_names_its_field() {
        let mut c = capture(CaptureFormat::Bundle);
        c.body.betas[2] = 1e9;
        c.body.betas[4] = -5.5;
        c.frames[2].pose[3] = 90.0; // joint 1 in degrees
        c.frames[1].pose[7] = f32::NAN;
        c.frames[0].trans[2] = f32::INFINITY;
        assert_eq!(
            fields(&number_problems(&c)),
            vec![
                "capture.json: body.betas[2]",
                "capture.json: body.betas[4]",
                "capture.json: frames[0].trans",
                "capture.json: frames[1].pose[6]",
                "capture.json: frames[2].pose[3]",
            ]
        );
        let mut c = capture(CaptureFormat::RecMv);
        c.body.betas[0] = 6.0;
        c.frames[2].pose[3] = 90.0;
        assert_eq!(
            fields(&number_problems(&c)),
            vec!["smpl_rec.npz: shape[0]", "smpl_rec.npz: poses[2][3]"]
        );
    }

    #[test]
    fn camera_ranges() {
        // 1e300 px: a field of view of ~0°; 5 px across 100: 168°.
        for (fx, want) in [
            (1e300, vec!["capture.json: camera.fx"]),
            (5.0, vec!["capture.json: camera.fx"]),
        ] {
            let mut c = capture(CaptureFormat::Bundle);
            c.camera.fx = fx;
            assert_eq!(fields(&number_problems(&c)), want, "fx {fx}");
        }
        let mut c = capture(CaptureFormat::Bundle);
        c.camera.fy = 300.0;
        assert_eq!(fields(&number_problems(&c)), vec!["capture.json: camera.fy"]);
        c.camera.fy = 100.0;
        c.camera.cx = 151.0;
        c.camera.cy = -40.0;
        assert_eq!(fields(&number_problems(&c)), vec!["capture.json: camera.cx"]);
        // The edges of the allowed fields of view: 2·atan(50/f) = 160° and 1°.
        c.camera.cx = 50.0;
        for f in [
            50.0 / 80f64.to_radians().tan() + 0.01,
            50.0 / 0.5f64.to_radians().tan() - 1.0,
        ] {
            c.camera.fx = f;
            c.camera.fy = f * 0.8;
            assert_eq!(number_problems(&c), vec![], "f {f}");
        }
        let mut c = capture(CaptureFormat::RecMv);
        c.camera.cy = 1e6;
        assert_eq!(fields(&number_problems(&c)), vec!["camera.npz: cy"]);
    }
}
