//! Pictures of results: keypoints and matches drawn on a pair of frames ([`pairs`]), and
//! the SVG charts that evaluation and training write ([`charts`]).

pub mod charts;
pub mod pairs;
