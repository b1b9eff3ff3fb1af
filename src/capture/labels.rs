//! Human-parsing label schemes (SCHP's ATR and LIP): label names and which labels are which body part.
//! REC-MV's parsing_SCH_ATR maps use ATR; a capture bundle may use either.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LabelScheme {
    /// SCHP's ATR labels 0..=17.
    Atr,
    /// SCHP's LIP labels 0..=19.
    Lip,
}

/// What a parsing label denotes, shared by both schemes so callers need not know label numbers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum BodyPart {
    Background,
    Hat,
    Hair,
    Glove,
    Sunglasses,
    UpperClothes,
    Coat,
    Dress,
    Jumpsuit,
    Skirt,
    Pants,
    Belt,
    Socks,
    Face,
    LeftArm,
    RightArm,
    LeftLeg,
    RightLeg,
    LeftShoe,
    RightShoe,
    Bag,
    Scarf,
}

use BodyPart as P;

/// ATR order, index = label (SCHP's `dataset_settings['atr']`).
const ATR: [(&str, BodyPart); 18] = [
    ("background", P::Background),
    ("hat", P::Hat),
    ("hair", P::Hair),
    ("sunglasses", P::Sunglasses),
    ("upper-clothes", P::UpperClothes),
    ("skirt", P::Skirt),
    ("pants", P::Pants),
    ("dress", P::Dress),
    ("belt", P::Belt),
    ("left-shoe", P::LeftShoe),
    ("right-shoe", P::RightShoe),
    ("face", P::Face),
    ("left-leg", P::LeftLeg),
    ("right-leg", P::RightLeg),
    ("left-arm", P::LeftArm),
    ("right-arm", P::RightArm),
    ("bag", P::Bag),
    ("scarf", P::Scarf),
];

/// LIP order, index = label (SCHP's `dataset_settings['lip']`).
const LIP: [(&str, BodyPart); 20] = [
    ("background", P::Background),
    ("hat", P::Hat),
    ("hair", P::Hair),
    ("glove", P::Glove),
    ("sunglasses", P::Sunglasses),
    ("upper-clothes", P::UpperClothes),
    ("dress", P::Dress),
    ("coat", P::Coat),
    ("socks", P::Socks),
    ("pants", P::Pants),
    ("jumpsuits", P::Jumpsuit),
    ("scarf", P::Scarf),
    ("skirt", P::Skirt),
    ("face", P::Face),
    ("left-arm", P::LeftArm),
    ("right-arm", P::RightArm),
    ("left-leg", P::LeftLeg),
    ("right-leg", P::RightLeg),
    ("left-shoe", P::LeftShoe),
    ("right-shoe", P::RightShoe),
];

impl LabelScheme {
    pub const ALL: [LabelScheme; 2] = [LabelScheme::Atr, LabelScheme::Lip];

    pub fn as_str(self) -> &'static str {
        match self {
            LabelScheme::Atr => "atr",
            LabelScheme::Lip => "lip",
        }
    }

    fn table(self) -> &'static [(&'static str, BodyPart)] {
        match self {
            LabelScheme::Atr => &ATR,
            LabelScheme::Lip => &LIP,
        }
    }

    /// Number of labels; valid labels are 0..count.
    pub fn label_count(self) -> usize {
        self.table().len()
    }

    /// The largest valid label.
    pub fn max_label(self) -> u8 {
        (self.label_count() - 1) as u8
    }

    pub fn is_valid(self, label: u8) -> bool {
        (label as usize) < self.label_count()
    }

    /// All label names, index = label.
    pub fn label_names(self) -> Vec<&'static str> {
        self.table().iter().map(|(n, _)| *n).collect()
    }

    pub fn label_name(self, label: u8) -> Option<&'static str> {
        self.table().get(label as usize).map(|(n, _)| *n)
    }

    pub fn part(self, label: u8) -> Option<BodyPart> {
        self.table().get(label as usize).map(|(_, p)| *p)
    }

    /// The label of a body part, or None when the scheme has no such label (ATR has no coat or glove).
    pub fn label_of(self, part: BodyPart) -> Option<u8> {
        self.table().iter().position(|(_, p)| *p == part).map(|i| i as u8)
    }

    fn labels_of(self, parts: &[BodyPart]) -> Vec<u8> {
        parts.iter().filter_map(|&p| self.label_of(p)).collect()
    }

    /// Upper garments: upper-clothes, and LIP's coat.
    pub fn upper_clothes(self) -> Vec<u8> {
        self.labels_of(&[P::UpperClothes, P::Coat])
    }
    pub fn pants(self) -> Vec<u8> {
        self.labels_of(&[P::Pants])
    }
    pub fn skirt(self) -> Vec<u8> {
        self.labels_of(&[P::Skirt])
    }
    pub fn dress(self) -> Vec<u8> {
        self.labels_of(&[P::Dress])
    }
    /// The labels a parser gives to pixels of this garment type.
    pub fn garment_labels(self, garment: crate::garment::GarmentType) -> Vec<u8> {
        use crate::garment::GarmentType as G;
        match garment {
            G::ShortSleeveUpper | G::LongSleeveUpper | G::NoSleeveUpper | G::Tube | G::Coat => {
                self.upper_clothes()
            }
            G::Dress => self.dress(),
            G::Skirt => self.skirt(),
            G::LongPants | G::ShortPants => self.pants(),
        }
    }
    pub fn face(self) -> Vec<u8> {
        self.labels_of(&[P::Face])
    }
    pub fn hair(self) -> Vec<u8> {
        self.labels_of(&[P::Hair])
    }
    /// Visible arm skin (left and right); hands are part of it.
    pub fn arms(self) -> Vec<u8> {
        self.labels_of(&[P::LeftArm, P::RightArm])
    }
    /// Visible leg skin (left and right).
    pub fn legs(self) -> Vec<u8> {
        self.labels_of(&[P::LeftLeg, P::RightLeg])
    }
    pub fn shoes(self) -> Vec<u8> {
        self.labels_of(&[P::LeftShoe, P::RightShoe])
    }
}

impl fmt::Display for LabelScheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
#[error("unknown label scheme {0:?}; known schemes: atr, lip")]
pub struct UnknownLabelScheme(pub String);

impl FromStr for LabelScheme {
    type Err = UnknownLabelScheme;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        LabelScheme::ALL
            .into_iter()
            .find(|l| l.as_str() == s)
            .ok_or_else(|| UnknownLabelScheme(s.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atr_matches_design_md_numbering() {
        let s = LabelScheme::Atr;
        assert_eq!(s.label_count(), 18);
        assert_eq!(s.max_label(), 17);
        assert_eq!(s.label_name(4), Some("upper-clothes"));
        assert_eq!(s.label_name(17), Some("scarf"));
        assert_eq!(s.label_name(18), None);
        assert_eq!(s.upper_clothes(), vec![4]);
        assert_eq!(s.pants(), vec![6]);
        assert_eq!(s.skirt(), vec![5]);
        assert_eq!(s.dress(), vec![7]);
        assert_eq!(s.face(), vec![11]);
        assert_eq!(s.hair(), vec![2]);
        assert_eq!(s.legs(), vec![12, 13]);
        assert_eq!(s.arms(), vec![14, 15]);
        assert_eq!(s.shoes(), vec![9, 10]);
        assert_eq!(s.label_of(BodyPart::Coat), None);
    }

    #[test]
    fn lip_has_twenty_labels_and_its_own_numbers() {
        let s = LabelScheme::Lip;
        assert_eq!(s.label_count(), 20);
        assert!(s.is_valid(19) && !s.is_valid(20));
        assert_eq!(s.upper_clothes(), vec![5, 7]);
        assert_eq!(s.pants(), vec![9]);
        assert_eq!(s.skirt(), vec![12]);
        assert_eq!(s.dress(), vec![6]);
        assert_eq!(s.face(), vec![13]);
        assert_eq!(s.legs(), vec![16, 17]);
        assert_eq!(s.shoes(), vec![18, 19]);
        assert_eq!(s.part(10), Some(BodyPart::Jumpsuit));
        assert_eq!(s.label_names().len(), 20);
    }

    #[test]
    fn scheme_names_parse() {
        assert_eq!("lip".parse::<LabelScheme>(), Ok(LabelScheme::Lip));
        let e = "pascal".parse::<LabelScheme>().unwrap_err().to_string();
        assert!(e.contains("pascal") && e.contains("atr, lip"), "{e}");
    }
}
