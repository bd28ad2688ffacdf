//! Event representations: frames made from the events of a time window.
//!
//! - [`tencode`]: the paper's Tencode (eq. 3), in RGB and as the network's gray input;
//! - [`time_surface`]: latest timestamp per pixel, normalized or exponentially decayed;
//! - [`time_window`]: the polarity of the latest event per pixel;
//! - [`triplet`]: the three temporal resolutions F_h, F_m, F_l around a base time (Sec. 3.2).
//!
//! Windows are half-open, `[t0_us, t1_us)`, everywhere.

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
