//! Evaluation against exact ground truth (simulated planar scenes).
//!
//! [`metrics`] holds the measures of the paper's planar protocol (Sec. 4, HVGA ATIS) and
//! of SuperPoint's homography benchmark, computed from one frame pair.

pub mod metrics;
