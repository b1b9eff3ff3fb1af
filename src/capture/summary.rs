//! A capture's summary: size, labels present, and the garment types its parsing maps suggest.
//! The suggestions are area-ratio heuristics with their evidence attached, not a classifier.

use rayon::prelude::*;
use serde::Serialize;

use super::labels::LabelScheme;
use super::{BodyModelId, Capture, CaptureFormat};
use crate::garment::GarmentType;

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CaptureSummary {
    pub format: CaptureFormat,
    pub frames: usize,
    pub image_size: [u32; 2],
    pub fps: f32,
    pub scheme: LabelScheme,
    pub body_model: BodyModelId,
    /// The garments the capture names (capture.json's hint).
    pub garments: Vec<GarmentType>,
    pub frames_with_mask: usize,
    pub frames_with_curve_labels: usize,
    /// Labels that occur at least once, in label order.
    pub labels: Vec<LabelStat>,
    pub suggested_garments: Vec<GarmentSuggestion>,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabelStat {
    pub label: u8,
    pub name: &'static str,
    /// Share of all pixels of all frames.
    pub pixel_fraction: f64,
    /// Share of the person's pixels (all non-background labels).
    pub person_fraction: f64,
    /// Frames in which the label occurs.
    pub frames: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GarmentSuggestion {
    pub garment: GarmentType,
    /// The measurement behind the suggestion, in words.
    pub evidence: String,
}

/// A garment label must cover this share of the person to count: parsing networks sprinkle stray labels.
const PRESENT: f64 = 0.02;
/// Visible arm skin (hands included) over arm skin + upper clothes. With long sleeves only the hands
/// show, about 8% of the pair for an adult; short sleeves bare the forearms, about 25-30%.
const LONG_SLEEVE_MAX_ARM_SHARE: f64 = 0.15;
/// Visible leg skin over leg skin + pants. Long pants show none (a little at the ankles); shorts bare the
/// lower legs, which are about half the leg.
const LONG_PANTS_MAX_LEG_SHARE: f64 = 0.15;

pub fn summarize(capture: &Capture) -> CaptureSummary {
    let count = capture.scheme.label_count();
    // Per label: pixel count and number of frames where it occurs.
    let (pixels, frames_present) = capture
        .frames
        .par_iter()
        .map(|f| {
            let mut hist = vec![0u64; 256];
            for &v in f.parsing.as_raw() {
                hist[v as usize] += 1;
            }
            let present: Vec<u64> = hist.iter().map(|&c| u64::from(c > 0)).collect();
            (hist, present)
        })
        .reduce(
            || (vec![0u64; 256], vec![0u64; 256]),
            |(mut a, mut b), (c, d)| {
                for i in 0..256 {
                    a[i] += c[i];
                    b[i] += d[i];
                }
                (a, b)
            },
        );
    let total: u64 = pixels.iter().sum();
    let person: u64 = pixels.iter().skip(1).take(count.saturating_sub(1)).sum();
    let labels = (0..count)
        .filter(|&l| pixels[l] > 0)
        .map(|l| LabelStat {
            label: l as u8,
            name: capture.scheme.label_name(l as u8).unwrap_or("?"),
            pixel_fraction: pixels[l] as f64 / total.max(1) as f64,
            person_fraction: if l == 0 {
                0.0
            } else {
                pixels[l] as f64 / person.max(1) as f64
            },
            frames: frames_present[l] as usize,
        })
        .collect();
    let area = |labels: Vec<u8>| -> u64 { labels.iter().map(|&l| pixels[l as usize]).sum() };
    let s = capture.scheme;
    let areas = Areas {
        person,
        upper: area(s.upper_clothes()),
        coat: s
            .label_of(super::BodyPart::Coat)
            .map_or(0, |l| pixels[l as usize]),
        pants: area(s.pants()),
        skirt: area(s.skirt()),
        dress: area(s.dress()),
        arms: area(s.arms()),
        legs: area(s.legs()),
    };
    CaptureSummary {
        format: capture.format,
        frames: capture.frames.len(),
        image_size: capture.image_size,
        fps: capture.fps,
        scheme: capture.scheme,
        body_model: capture.body.model,
        garments: capture.garments.clone(),
        frames_with_mask: capture.frames.iter().filter(|f| f.mask.is_some()).count(),
        frames_with_curve_labels: capture
            .frames
            .iter()
            .filter(|f| !f.curve_labels.is_empty())
            .count(),
        labels,
        suggested_garments: suggest(&areas),
    }
}

/// Pixel totals over all frames of the label groups the heuristics use.
struct Areas {
    person: u64,
    upper: u64,
    coat: u64,
    pants: u64,
    skirt: u64,
    dress: u64,
    arms: u64,
    legs: u64,
}

fn share(part: u64, whole: u64) -> f64 {
    part as f64 / whole.max(1) as f64
}

fn suggest(a: &Areas) -> Vec<GarmentSuggestion> {
    let present = |x: u64| share(x, a.person) >= PRESENT;
    let pct = |x: f64| format!("{:.0}%", 100.0 * x);
    let mut out = Vec::new();
    if present(a.dress) && a.dress > a.upper && a.dress > a.pants + a.skirt {
        out.push(GarmentSuggestion {
            garment: GarmentType::Dress,
            evidence: format!(
                "dress label covers {} of the person, more than upper clothes and bottoms",
                pct(share(a.dress, a.person))
            ),
        });
        return out;
    }
    if present(a.upper) {
        if a.coat * 2 > a.upper {
            out.push(GarmentSuggestion {
                garment: GarmentType::Coat,
                evidence: format!(
                    "coat label is {} of the upper clothes",
                    pct(share(a.coat, a.upper))
                ),
            });
        } else {
            let arm_share = share(a.arms, a.arms + a.upper);
            let (garment, word) = if arm_share <= LONG_SLEEVE_MAX_ARM_SHARE {
                (GarmentType::LongSleeveUpper, "at most")
            } else {
                (GarmentType::ShortSleeveUpper, "over")
            };
            out.push(GarmentSuggestion {
                garment,
                evidence: format!(
                    "visible arm skin is {} of arms + upper clothes ({word} {})",
                    pct(arm_share),
                    pct(LONG_SLEEVE_MAX_ARM_SHARE)
                ),
            });
        }
    }
    if present(a.pants) && a.pants >= a.skirt {
        let leg_share = share(a.legs, a.legs + a.pants);
        let (garment, word) = if leg_share <= LONG_PANTS_MAX_LEG_SHARE {
            (GarmentType::LongPants, "at most")
        } else {
            (GarmentType::ShortPants, "over")
        };
        out.push(GarmentSuggestion {
            garment,
            evidence: format!(
                "visible leg skin is {} of legs + pants ({word} {})",
                pct(leg_share),
                pct(LONG_PANTS_MAX_LEG_SHARE)
            ),
        });
    } else if present(a.skirt) {
        out.push(GarmentSuggestion {
            garment: GarmentType::Skirt,
            evidence: format!(
                "skirt label covers {} of the person",
                pct(share(a.skirt, a.person))
            ),
        });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Camera;
    use crate::capture::{BodySpec, Frame};
    use image::{GrayImage, Luma, RgbImage};

    /// A 2-frame capture whose parsing maps hold `rows`: (label, number of 10-pixel rows).
    fn capture(scheme: LabelScheme, rows: &[(u8, u32)]) -> Capture {
        let h: u32 = rows.iter().map(|r| r.1).sum::<u32>() + 10;
        let map = GrayImage::from_fn(10, h, |_, y| {
            let mut top = 0;
            for &(label, n) in rows {
                if y < top + n {
                    return Luma([label]);
                }
                top += n;
            }
            Luma([0])
        });
        let frame = |index| Frame {
            index,
            image: RgbImage::new(10, h),
            parsing: map.clone(),
            mask: None,
            pose: [0.0; 72],
            trans: [0.0; 3],
            curve_labels: Vec::new(),
        };
        Capture {
            fps: 30.0,
            image_size: [10, h],
            camera: Camera::identity(10.0, 10.0, 5.0, 5.0),
            body: BodySpec {
                model: BodyModelId::OpenBodyV1,
                betas: [0.0; 10],
            },
            scheme,
            garments: Vec::new(),
            frames: vec![frame(0), frame(1)],
            format: CaptureFormat::Bundle,
        }
    }

    fn suggested(c: &Capture) -> Vec<GarmentType> {
        summarize(c)
            .suggested_garments
            .iter()
            .map(|g| g.garment)
            .collect()
    }

    #[test]
    fn label_fractions_count_pixels_and_frames() {
        // 10 rows hair, 30 rows upper clothes, 10 rows background: 50 rows of 10 pixels.
        let s = summarize(&capture(LabelScheme::Atr, &[(2, 10), (4, 30)]));
        assert_eq!(s.frames, 2);
        let names: Vec<&str> = s.labels.iter().map(|l| l.name).collect();
        assert_eq!(names, vec!["background", "hair", "upper-clothes"]);
        let upper = &s.labels[2];
        assert!((upper.pixel_fraction - 0.6).abs() < 1e-12);
        assert!((upper.person_fraction - 0.75).abs() < 1e-12);
        assert_eq!(upper.frames, 2);
        let json = serde_json::to_value(&s).unwrap();
        assert_eq!(json["labels"][1]["name"], "hair");
        assert_eq!(json["format"], "bundle");
    }

    #[test]
    fn sleeves_and_pants_length_follow_skin_share() {
        // Long: arms 2/(2+30) = 6%, legs 0.
        let long = capture(LabelScheme::Atr, &[(4, 30), (14, 2), (6, 30), (9, 2)]);
        assert_eq!(
            suggested(&long),
            vec![GarmentType::LongSleeveUpper, GarmentType::LongPants]
        );
        // Short: arms 10/(10+25) = 29%, legs 15/(15+15) = 50%.
        let short = capture(LabelScheme::Atr, &[(4, 25), (15, 10), (6, 15), (12, 15)]);
        assert_eq!(
            suggested(&short),
            vec![GarmentType::ShortSleeveUpper, GarmentType::ShortPants]
        );
    }

    #[test]
    fn skirt_dress_and_lip_coat() {
        let skirt = capture(LabelScheme::Atr, &[(4, 30), (5, 20), (12, 10)]);
        assert_eq!(
            suggested(&skirt),
            vec![GarmentType::LongSleeveUpper, GarmentType::Skirt]
        );
        let dress = capture(LabelScheme::Atr, &[(4, 5), (7, 40), (13, 10)]);
        assert_eq!(suggested(&dress), vec![GarmentType::Dress]);
        // LIP: coat 7 dominates upper clothes 5; pants are 9 there.
        let coat = capture(LabelScheme::Lip, &[(7, 30), (5, 5), (9, 30)]);
        assert_eq!(suggested(&coat), vec![GarmentType::Coat, GarmentType::LongPants]);
        // A stray pixel row of pants (1 of 61 rows < 2%) suggests nothing.
        let stray = capture(LabelScheme::Atr, &[(4, 60), (6, 1)]);
        assert_eq!(suggested(&stray), vec![GarmentType::LongSleeveUpper]);
    }
}
