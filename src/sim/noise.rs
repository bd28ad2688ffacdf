//! Labelled sensor noise for the filters' tests and evaluation: background activity
//! (events at random pixels and times, a Poisson process per pixel) and hot pixels (a
//! few pixels firing at a high rate whatever the scene), merged into a noise-free
//! simulated stream with a label on every event, so that what a filter removes can be
//! scored as noise removed and signal kept.

use serde::Serialize;

use crate::events::{EventBatch, SensorSize};
use crate::rng::Rng;

/// Background activity at `rate_hz` events per pixel per second over `t0_us..t1_us`:
/// hands each event's time, pixel index (row-major) and polarity to `push`, unsorted,
/// and returns how many it made. The camera model's noise and [`NoiseConfig`]'s share it.
pub fn background_activity(
    rng: &mut Rng,
    pixel_count: usize,
    rate_hz: f64,
    (t0_us, t1_us): (i64, i64),
    mut push: impl FnMut(i64, u32, bool),
) -> u64 {
    let expected = rate_hz * pixel_count as f64 * (t1_us - t0_us) as f64 * 1e-6;
    let count = rng.poisson(expected);
    for _ in 0..count {
        let pixel = rng.below(pixel_count as u64) as u32;
        let t = t0_us + rng.below((t1_us - t0_us).max(1) as u64) as i64;
        push(t, pixel, rng.below(2) == 1);
    }
    count
}

/// The noise added to a clean stream.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct NoiseConfig {
    /// Background activity, events per pixel per second (real sensors: 0.1–10 Hz, more
    /// in the dark).
    pub background_hz: f64,
    /// How many pixels are hot.
    pub hot_pixels: usize,
    /// Each hot pixel's rate, events per second (regular, with a random phase).
    pub hot_rate_hz: f64,
    /// Seed of the noise (pixels, times, polarities).
    pub seed: u64,
}

/// What made an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Label {
    /// The scene: a contrast change the camera saw.
    Signal,
    /// Background activity.
    Background,
    /// A hot pixel.
    HotPixel,
}

/// A stream with a label on every event.
#[derive(Clone, Debug, Default)]
pub struct LabelledEvents {
    /// The events, in time order.
    pub events: EventBatch,
    /// What made each event.
    pub labels: Vec<Label>,
}

impl LabelledEvents {
    /// How many events are noise (background activity or hot pixels).
    pub fn noise_count(&self) -> usize {
        self.labels.iter().filter(|&&l| l != Label::Signal).count()
    }
}

impl NoiseConfig {
    /// `signal` (time-ordered, noise-free) over `t0_us..t1_us` with this noise merged in.
    pub fn add_to(&self, signal: &EventBatch, sensor: SensorSize, (t0_us, t1_us): (i64, i64)) -> LabelledEvents {
        let mut rng = Rng::new(self.seed);
        let mut noise: Vec<(i64, u32, bool, Label)> = Vec::new();
        background_activity(&mut rng, sensor.pixel_count(), self.background_hz, (t0_us, t1_us), |t, pixel, on| {
            noise.push((t, pixel, on, Label::Background))
        });
        if self.hot_pixels > 0 && self.hot_rate_hz > 0.0 {
            let period_us = (1e6 / self.hot_rate_hz).max(1.0);
            for _ in 0..self.hot_pixels {
                let pixel = rng.below(sensor.pixel_count() as u64) as u32;
                let mut t = t0_us as f64 + rng.unit() * period_us;
                while t < t1_us as f64 {
                    noise.push((t as i64, pixel, rng.below(2) == 1, Label::HotPixel));
                    t += period_us;
                }
            }
        }
        noise.sort_by_key(|e| e.0);
        let width = sensor.width as u32;
        let mut out = LabelledEvents {
            events: EventBatch::with_capacity(signal.len() + noise.len()),
            labels: Vec::with_capacity(signal.len() + noise.len()),
        };
        let mut noise = noise.into_iter().peekable();
        let push_noise = |out: &mut LabelledEvents, (t, pixel, on, label): (i64, u32, bool, Label)| {
            out.events.push_raw(t, (pixel % width) as u16, (pixel / width) as u16, on);
            out.labels.push(label);
        };
        for i in 0..signal.len() {
            while let Some(n) = noise.next_if(|n| n.0 < signal.t_us[i]) {
                push_noise(&mut out, n);
            }
            out.events.push_raw(signal.t_us[i], signal.x[i], signal.y[i], signal.p[i] != 0);
            out.labels.push(Label::Signal);
        }
        noise.for_each(|n| push_noise(&mut out, n));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_merged_in_time_order_with_its_rate_and_labels() {
        let sensor = SensorSize::new(100, 50);
        let signal: EventBatch = (0..1000).map(|i| crate::Event { t_us: i * 100, x: 1, y: 1, on: true }).collect();
        let config = NoiseConfig { background_hz: 2.0, hot_pixels: 3, hot_rate_hz: 1000.0, seed: 7 };
        let labelled = config.add_to(&signal, sensor, (0, 100_000));
        assert!(labelled.events.t_us.windows(2).all(|w| w[0] <= w[1]));
        assert_eq!(labelled.events.len() - labelled.noise_count(), 1000);
        // 2 Hz × 5000 pixels × 0.1 s = 1000 background events; 3 × 100 hot-pixel events.
        let noise = labelled.noise_count() as f64;
        assert!((noise - 1300.0).abs() < 150.0, "{noise} noise events");
    }
}
