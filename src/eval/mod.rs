//! Evaluation against exact ground truth (simulated planar scenes).
//!
//! [`metrics`] holds the measures of the paper's planar protocol (Sec. 4, HVGA ATIS) and
//! of SuperPoint's homography benchmark, computed from one frame pair; [`planar`] runs
//! the planar protocol over simulated scenes and tabulates it ([`plot`] charts it);
//! [`rpg`] makes qualitative pictures on real recordings; [`baseline`] runs ORB and SIFT;
//! [`track`] runs the daemon itself over simulated sequences and scores what it publishes.

pub mod baseline;
pub mod metrics;
pub mod planar;
pub mod plot;
pub mod rpg;
pub mod track;
