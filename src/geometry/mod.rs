//! Plane projective geometry: homographies and their robust estimation from matches.

pub mod estimate;
mod homography;

pub use estimate::{HomographyEstimate, NoHomography, RansacParams, estimate_homography};
pub use homography::Homography;
