//! Garment types, their feature curves, and the canonical garment templates made from the body model.
//! A template is an open triangle mesh whose boundary loops are exactly its declared curves.

pub mod types;

pub use types::{CurveName, GarmentType};
pub mod template;

pub use template::{POSED_CLEARANCE, Skin, Template, TemplateError, make_template};
pub mod weights;

pub use weights::{GarmentWeights, Hanging, garment_weights, hang_top, hangs};

#[cfg(test)]
mod tests;
