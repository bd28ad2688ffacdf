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

    /// When the edges were where a Tencode frame of this window shows its features: the
    /// window's start. Tencode paints a pixel's oldest events brightest (green grows
    /// with age), so a moving edge's trail is brightest where the edge was first seen,
    /// and that is where detectors fire: scored at the starts, homographies of a fast
    /// zoom over 100 ms have a median corner error of 1.2 px, at the ends 5.1 px.
    pub fn features_t_us(&self) -> i64 {
        self.t0_us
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
