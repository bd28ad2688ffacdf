//! From network outputs to features: keypoints ([`keypoints`]) and their descriptors
//! ([`descriptors`]),
//! descriptor matching ([`matching`], on 8-bit similarities from [`int8`]), match
//! refinement on the frames' patches ([`refine`]), and the frame-pair path built on them
//! ([`pair`]).
//!
//! The outputs follow the SuperPoint convention: `semi` is [65, H/8, W/8] (64 positions
//! of an 8×8 cell plus a "no keypoint" dustbin), `desc` is [D, H/8, W/8].

pub mod descriptors;
pub mod int8;
pub mod keypoints;
pub mod matching;
pub mod pair;
pub mod refine;

pub use descriptors::{Interpolation, sample_descriptors};
pub use keypoints::{DetectorParams, Keypoint, detect, heatmap};
pub use matching::{FloatDescriptors, Match, MatchParams, match_descriptors, match_float};
pub use refine::{PatchFrame, RefineParams};
