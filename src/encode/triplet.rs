//! The network input of Sec. 3.2: frames of three temporal resolutions Δt_h > Δt_m >
//! Δt_l, each over the window of its length centred on a base time (Tencode in the paper;
//! any [`NetworkInput`] for its Table 2).

use serde::{Deserialize, Serialize};

use super::frame::GrayFrame;
use super::{NetworkInput, Window};
use crate::events::{EventBatch, SensorSize};

/// The three window lengths, in microseconds.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct TripletSpec {
    /// Δt_h, the longest.
    pub high_us: i64,
    /// Δt_m.
    pub mid_us: i64,
    /// Δt_l, the shortest.
    pub low_us: i64,
}

impl Default for TripletSpec {
    /// 40 / 30 / 20 ms: inside the paper's training ranges (Δt_h ∈ [35, 50] ms,
    /// Δt_m ∈ [20, 35] ms, Δt_l = 20 ms).
    fn default() -> Self {
        Self { high_us: 40_000, mid_us: 30_000, low_us: 20_000 }
    }
}

impl TripletSpec {
    /// Checks `Δt_h > Δt_m > Δt_l > 0`.
    pub fn validate(&self) -> Result<(), String> {
        if self.low_us > 0 && self.mid_us > self.low_us && self.high_us > self.mid_us {
            Ok(())
        } else {
            Err(format!(
                "window lengths must satisfy high > mid > low > 0, got {} / {} / {} us",
                self.high_us, self.mid_us, self.low_us
            ))
        }
    }

    /// The three windows around `t_base_us`, longest first.
    pub fn windows(&self, t_base_us: i64) -> [Window; 3] {
        [self.high_us, self.mid_us, self.low_us].map(|len| Window::centred_on(t_base_us, len))
    }
}

/// F_h, F_m, F_l as `input` frames around `t_base_us`, from sorted `events`.
pub fn encode(
    events: &EventBatch,
    t_base_us: i64,
    spec: &TripletSpec,
    input: NetworkInput,
    sensor: SensorSize,
) -> [GrayFrame; 3] {
    spec.windows(t_base_us).map(|w| input.encode(events, events.window(w.t0_us, w.t1_us), w, sensor))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_are_nested_and_centred() {
        let spec = TripletSpec::default();
        spec.validate().unwrap();
        let [h, m, l] = spec.windows(100_000);
        assert_eq!((h.t0_us, h.t1_us), (80_000, 120_000));
        assert!(h.t0_us < m.t0_us && m.t0_us < l.t0_us && l.t1_us < m.t1_us && m.t1_us < h.t1_us);
        assert!(TripletSpec { high_us: 10, mid_us: 20, low_us: 5 }.validate().is_err());
    }
}
