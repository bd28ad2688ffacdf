//! Plane projective geometry: homographies and their robust estimation from matches.

pub mod estimate;
mod homography;

pub use estimate::{estimate_homography, HomographyEstimate, NoHomography, RansacParams};
pub use homography::Homography;
