//! Event representations: frames made from the events of a time window.
//!
//! - [`tencode`]: the paper's Tencode (eq. 3), in RGB and as the network's gray input;
//! - [`time_surface`]: latest timestamp per pixel, normalized or exponentially decayed;
//! - [`time_window`]: the polarity of the latest event per pixel;
//! - [`triplet`]: the three temporal resolutions F_h, F_m, F_l around a base time (Sec. 3.2).
//!
//! Windows are half-open, `[t0_us, t1_us)`, everywhere.

pub mod binning;
pub mod blur;
pub mod frame;
pub mod tencode;
pub mod time_surface;
pub mod time_window;
pub mod triplet;

pub use frame::{GrayFrame, RgbFrame};

use crate::events::{EventBatch, SensorSize};

/// A time window `[t0_us, t1_us)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Window {
    /// First microsecond inside the window.
    pub t0_us: i64,
    /// First microsecond after the window.
    pub t1_us: i64,
}

impl Window {
    /// The window `[t0_us, t0_us + len_us)`.
    pub fn starting_at(t0_us: i64, len_us: i64) -> Self {
        Self { t0_us, t1_us: t0_us + len_us }
    }

    /// The window of length `len_us` centred on `t_us` (Sec. 3.2).
    pub fn centred_on(t_us: i64, len_us: i64) -> Self {
        Self { t0_us: t_us - len_us / 2, t1_us: t_us - len_us / 2 + len_us }
    }

    /// Length in microseconds.
    pub fn len_us(&self) -> i64 {
        self.t1_us - self.t0_us
    }
}

/// The share of a window's events that came before the time its Tencode frame's keypoints
/// show: calibrated on procedural scenes no evaluation scores (`eventpoint eval tracks
/// --texture polygons shapes --given-grid-px 24`: the given points' end error is least
/// there; docs/evaluation.md).
pub const FEATURES_EVENT_SHARE: f64 = 0.15;

/// When the edges were where a Tencode frame of `window` shows its keypoints: the time by
/// which [`FEATURES_EVENT_SHARE`] of its events (times `t_us`) had come. Tencode paints a
/// pixel's oldest events brightest (green grows with age), so a moving edge's trail is
/// brightest near where the edge was first seen in the window, and detectors fire a
/// little after it. Counted in events rather than in time, it holds when the motion
/// speeds up or starts within the window: the events, like the trail, are where the edges
/// moved. The time the tracking evaluations score positions at, and the published
/// `features_t_us`.
pub fn features_t_us(window: Window, t_us: &[i64]) -> i64 {
    t_at_event_share(window, t_us, FEATURES_EVENT_SHARE)
}

/// The time by which `share` of the events `t_us` (sorted, as windows hold them) had come,
/// within `window`; without events, the time `share` of the way through it.
pub fn t_at_event_share(window: Window, t_us: &[i64], share: f64) -> i64 {
    let share = share.clamp(0.0, 1.0);
    match t_us.len() {
        0 => window.t0_us + (window.len_us() as f64 * share).round() as i64,
        n => t_us[((n - 1) as f64 * share).round() as usize].clamp(window.t0_us, window.t1_us),
    }
}

/// Which frame to make from a window's events.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Representation {
    /// Tencode in RGB (eq. 3).
    Tencode,
    /// Tencode as the single-channel network input ([`frame::luma`]).
    TencodeGray,
    /// Latest timestamp per pixel, scaled to [0, 1] over the window.
    TimeSurface,
    /// Latest timestamp per pixel with exponential decay from the window's end.
    TimeSurfaceExp,
    /// Polarity of the latest event per pixel (0.5 where there was none).
    TimeWindow,
}

/// The one-channel frames a network takes as input: what a model's
/// `eventpoint.representation` metadata names, and what training encodes its samples as
/// (the paper's Table 2 compares the three).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum NetworkInput {
    /// Tencode as luma ([`tencode::gray`]): the paper's, and the shipped model's.
    #[default]
    TencodeGray,
    /// Latest timestamp per pixel over the window, in (0, 1], polarity ignored
    /// ([`time_surface::normalized`]).
    TimeSurface,
    /// Polarity of the latest event per pixel, 0.5 where there was none
    /// ([`time_window::polarity`]).
    TimeWindow,
}

impl NetworkInput {
    /// Every kind, in the order of the paper's table.
    pub const ALL: [NetworkInput; 3] = [NetworkInput::TimeSurface, NetworkInput::TimeWindow, NetworkInput::TencodeGray];

    /// The metadata name (`tencode-gray`, `time-surface`, `time-window`).
    pub fn name(self) -> &'static str {
        match self {
            NetworkInput::TencodeGray => "tencode-gray",
            NetworkInput::TimeSurface => "time-surface",
            NetworkInput::TimeWindow => "time-window",
        }
    }

    /// The kind a metadata name names.
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// The frame of the events `range` of `events` in `window`, as this input.
    pub fn encode(
        self,
        events: &EventBatch,
        range: std::ops::Range<usize>,
        window: Window,
        sensor: SensorSize,
    ) -> GrayFrame {
        let mut frame = GrayFrame::zeros(sensor);
        self.encode_into(events, range, window, &mut frame);
        frame
    }

    /// As [`NetworkInput::encode`], into an existing frame (every pixel is written).
    pub fn encode_into(
        self,
        events: &EventBatch,
        range: std::ops::Range<usize>,
        window: Window,
        frame: &mut GrayFrame,
    ) {
        match self {
            NetworkInput::TencodeGray => {
                frame.data.fill(0.0);
                tencode::gray_into(events, range, window, frame);
            }
            NetworkInput::TimeSurface => time_surface::normalized_into(events, range, window, frame),
            NetworkInput::TimeWindow => time_window::polarity_into(events, range, frame),
        }
    }
}

/// Options shared by the representations.
#[derive(Clone, Copy, Debug)]
pub struct EncodeParams {
    /// Decay constant of [`Representation::TimeSurfaceExp`], in microseconds.
    pub decay_tau_us: f64,
}

impl Default for EncodeParams {
    fn default() -> Self {
        Self { decay_tau_us: 10_000.0 }
    }
}

/// A frame of either kind.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyFrame {
    /// Three channels, 8 bits.
    Rgb(RgbFrame),
    /// One channel, [0, 1].
    Gray(GrayFrame),
}

impl AnyFrame {
    /// Writes the frame as PNG.
    pub fn save_png(&self, path: &std::path::Path) -> Result<(), image::ImageError> {
        match self {
            AnyFrame::Rgb(f) => f.save_png(path),
            AnyFrame::Gray(f) => f.save_png(path),
        }
    }
}

/// Encodes the events of `window` (taken from the sorted `events`) as `repr`.
pub fn encode(
    repr: Representation,
    events: &EventBatch,
    window: Window,
    sensor: SensorSize,
    params: &EncodeParams,
) -> AnyFrame {
    let range = events.window(window.t0_us, window.t1_us);
    match repr {
        Representation::Tencode => AnyFrame::Rgb(tencode::rgb(events, range, window, sensor)),
        Representation::TencodeGray => AnyFrame::Gray(tencode::gray(events, range, window, sensor)),
        Representation::TimeSurface => AnyFrame::Gray(time_surface::normalized(events, range, window, sensor)),
        Representation::TimeSurfaceExp => {
            AnyFrame::Gray(time_surface::exponential(events, range, window, sensor, params.decay_tau_us))
        }
        Representation::TimeWindow => AnyFrame::Gray(time_window::polarity(events, range, sensor)),
    }
}

#[cfg(test)]
mod network_input_tests {
    use super::*;

    #[test]
    fn each_input_names_itself_and_overwrites_a_reused_frame() {
        let sensor = SensorSize::new(6, 4);
        let mut events = EventBatch::with_capacity(4);
        for (t_us, x, y, on) in [(100, 0, 0, true), (400, 1, 2, false), (900, 5, 3, true)] {
            events.push_raw(t_us, x, y, on);
        }
        let window = Window { t0_us: 0, t1_us: 1000 };
        for input in NetworkInput::ALL {
            assert_eq!(NetworkInput::from_name(input.name()), Some(input));
            let fresh = input.encode(&events, 0..3, window, sensor);
            let mut reused = GrayFrame::filled(sensor, 0.7);
            input.encode_into(&events, 0..3, window, &mut reused);
            assert_eq!(fresh, reused, "{input:?}");
            assert_ne!(fresh.data[3 * 6 + 5], fresh.data[1], "{input:?}: an event's pixel is not an empty one's");
        }
        assert_eq!(NetworkInput::from_name("tencode"), None, "RGB Tencode is not a network input");
    }
}

#[cfg(test)]
mod features_time_tests {
    use super::*;

    #[test]
    fn the_features_time_follows_the_events_not_the_clock() {
        let window = Window { t0_us: 1_000, t1_us: 11_000 };
        // Events at a steady rate: 15 % of them by 15 % of the window.
        let steady: Vec<i64> = (0..1000).map(|k| 1_000 + k * 10).collect();
        assert_eq!(features_t_us(window, &steady), 1_000 + 150 * 10);
        // A motion that starts in the window's second half: its events, and so its
        // edges, come late, and the features' time with them.
        let late: Vec<i64> = (0..1000).map(|k| 6_000 + k * 5).collect();
        assert_eq!(features_t_us(window, &late), 6_000 + 150 * 5);
        // No events: the share of the window's length.
        assert_eq!(features_t_us(window, &[]), 1_000 + 1_500);
        assert_eq!(t_at_event_share(window, &steady, 0.0), 1_000);
        assert_eq!(t_at_event_share(window, &steady, 1.0), 10_990);
    }
}
