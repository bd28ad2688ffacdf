//! The model's input for large sensors: the window's events binned by a power of two
//! (2×2 pixels as one at 1280×720), as a sensor of that coarser resolution would have
//! sent them, so the model runs on a frame of the size it was trained near, at a
//! quarter of the cost. Keypoints found there are put back on the sensor's pixel grid;
//! the match refinement still compares full-resolution patches.

use crate::events::{EventBatch, SensorSize};

/// How many sensor pixels, along each axis, make one pixel of the model's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Binning {
    factor: u16,
}

impl Binning {
    /// No binning: the model sees every pixel.
    pub const NONE: Binning = Binning { factor: 1 };

    /// The smallest power-of-two binning that brings `sensor` to at most
    /// `max_input_megapixels` (0: never binned).
    pub fn for_sensor(sensor: SensorSize, max_input_megapixels: f64) -> Self {
        let pixels = sensor.pixel_count() as f64;
        let mut factor = 1u16;
        while max_input_megapixels > 0.0 && pixels / (factor as f64 * factor as f64) > max_input_megapixels * 1e6 {
            factor *= 2;
        }
        Self { factor }
    }

    /// Sensor pixels per input pixel along each axis.
    pub fn factor(self) -> u16 {
        self.factor
    }

    /// The model's input size for `sensor` (a partial bin at the right or bottom edge
    /// counts as a pixel).
    pub fn input_size(self, sensor: SensorSize) -> SensorSize {
        let f = self.factor;
        SensorSize::new(sensor.width.div_ceil(f), sensor.height.div_ceil(f))
    }

    /// The events `range` of `events` with their pixels binned, into `out` (cleared first).
    pub fn bin_events(self, events: &EventBatch, range: std::ops::Range<usize>, out: &mut EventBatch) {
        out.clear();
        out.t_us.extend_from_slice(&events.t_us[range.clone()]);
        out.p.extend_from_slice(&events.p[range.clone()]);
        let shift = self.factor.trailing_zeros();
        out.x.extend(events.x[range.clone()].iter().map(|&x| x >> shift));
        out.y.extend(events.y[range].iter().map(|&y| y >> shift));
    }

    /// A coordinate of the binned frame on the sensor's pixel grid: input pixel `i`
    /// covers sensor pixels `f·i ..= f·i + f − 1`, whose centre is `f·i + (f − 1) / 2`.
    pub fn to_sensor_px(self, v: f32) -> f32 {
        let f = self.factor as f32;
        v * f + (f - 1.0) / 2.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hd_sensors_are_binned_2x2_and_points_go_back_to_the_sensor_grid() {
        assert_eq!(Binning::for_sensor(SensorSize::new(640, 480), 0.5), Binning::NONE);
        let hd = Binning::for_sensor(SensorSize::new(1280, 720), 0.5);
        assert_eq!(hd.factor(), 2);
        assert_eq!(hd.input_size(SensorSize::new(1280, 720)), SensorSize::new(640, 360));
        assert_eq!(Binning::for_sensor(SensorSize::new(2560, 1440), 0.5).factor(), 4);
        assert_eq!(Binning::for_sensor(SensorSize::new(1280, 720), 0.0), Binning::NONE);
        let mut events = EventBatch::default();
        events.push_raw(5, 1279, 719, true);
        events.push_raw(6, 2, 3, false);
        let mut binned = EventBatch::default();
        hd.bin_events(&events, 0..2, &mut binned);
        assert_eq!((binned.x.as_slice(), binned.y.as_slice()), ([639, 1].as_slice(), [359, 1].as_slice()));
        // Input pixel (1, 1) covers sensor pixels 2..=3: its centre is 2.5.
        assert_eq!(hd.to_sensor_px(1.0), 2.5);
        assert_eq!(Binning::NONE.to_sensor_px(7.25), 7.25);
    }
}
