//! The garment types REC-MV names (plus an open-front coat) and the feature curves each one carries.
//! Names are REC-MV's, so its configs and dataset folders map one to one.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GarmentType {
    ShortSleeveUpper,
    LongSleeveUpper,
    NoSleeveUpper,
    Tube,
    Dress,
    Skirt,
    LongPants,
    ShortPants,
    Coat,
}

/// A feature curve: a closed boundary loop of a garment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CurveName {
    Neck,
    LeftCuff,
    RightCuff,
    UpperBottom,
    BottomCurve,
    LeftPant,
    RightPant,
    Opening,
}

impl GarmentType {
    pub const ALL: [GarmentType; 9] = [
        GarmentType::ShortSleeveUpper,
        GarmentType::LongSleeveUpper,
        GarmentType::NoSleeveUpper,
        GarmentType::Tube,
        GarmentType::Dress,
        GarmentType::Skirt,
        GarmentType::LongPants,
        GarmentType::ShortPants,
        GarmentType::Coat,
    ];

    pub fn as_str(self) -> &'static str {
        match self {
            GarmentType::ShortSleeveUpper => "short_sleeve_upper",
            GarmentType::LongSleeveUpper => "long_sleeve_upper",
            GarmentType::NoSleeveUpper => "no_sleeve_upper",
            GarmentType::Tube => "tube",
            GarmentType::Dress => "dress",
            GarmentType::Skirt => "skirt",
            GarmentType::LongPants => "long_pants",
            GarmentType::ShortPants => "short_pants",
            GarmentType::Coat => "coat",
        }
    }

    /// The feature curves of this type, as DESIGN.md's table lists them.
    pub fn curves(self) -> &'static [CurveName] {
        use CurveName::*;
        match self {
            GarmentType::ShortSleeveUpper | GarmentType::LongSleeveUpper => {
                &[Neck, LeftCuff, RightCuff, UpperBottom]
            }
            GarmentType::NoSleeveUpper | GarmentType::Dress => &[Neck, LeftCuff, RightCuff, BottomCurve],
            GarmentType::Tube => &[Neck, BottomCurve],
            GarmentType::LongPants | GarmentType::ShortPants => &[UpperBottom, LeftPant, RightPant],
            GarmentType::Skirt => &[UpperBottom, BottomCurve],
            GarmentType::Coat => &[LeftCuff, RightCuff, Opening],
        }
    }

    /// Upper garments cover the torso from above; bottoms start at the waist. Dresses are both.
    pub fn is_bottom(self) -> bool {
        matches!(
            self,
            GarmentType::Skirt | GarmentType::LongPants | GarmentType::ShortPants
        )
    }
}

impl CurveName {
    pub fn as_str(self) -> &'static str {
        match self {
            CurveName::Neck => "neck",
            CurveName::LeftCuff => "left_cuff",
            CurveName::RightCuff => "right_cuff",
            CurveName::UpperBottom => "upper_bottom",
            CurveName::BottomCurve => "bottom_curve",
            CurveName::LeftPant => "left_pant",
            CurveName::RightPant => "right_pant",
            CurveName::Opening => "opening",
        }
    }
}

impl fmt::Display for GarmentType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl fmt::Display for CurveName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error(
    "unknown garment type {0:?}; known types: short_sleeve_upper, long_sleeve_upper, no_sleeve_upper, tube, dress, skirt, long_pants, short_pants, coat"
)]
pub struct UnknownGarmentType(pub String);

impl FromStr for GarmentType {
    type Err = UnknownGarmentType;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        GarmentType::ALL
            .into_iter()
            .find(|g| g.as_str() == s)
            .ok_or_else(|| UnknownGarmentType(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_through_str_and_serde() {
        for g in GarmentType::ALL {
            assert_eq!(g.as_str().parse::<GarmentType>(), Ok(g));
            assert_eq!(serde_json::to_string(&g).unwrap(), format!("\"{}\"", g.as_str()));
        }
        assert!("poncho".parse::<GarmentType>().is_err());
    }

    #[test]
    fn upper_hem_and_bottom_waist_share_one_curve() {
        assert!(
            GarmentType::LongSleeveUpper
                .curves()
                .contains(&CurveName::UpperBottom)
        );
        assert!(GarmentType::LongPants.curves().contains(&CurveName::UpperBottom));
        assert!(GarmentType::Skirt.curves().contains(&CurveName::UpperBottom));
        assert_eq!(GarmentType::Coat.curves().len(), 3);
    }
}
