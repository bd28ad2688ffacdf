//! What happens to events before the ring: the region of interest, noise filters and
//! the event-rate budget, in that order, each optional and each counting what it drops.
//!
//! - [`roi`]: keep the configured rectangles of the sensor;
//! - [`budget`]: thin a burst to the configured rate (random, spatial or refractory);
//! - [`hot_pixels`]: drop the pixels firing far above the rest, learnt as the stream goes;
//! - [`refractory`]: at most one event per pixel per period;
//! - [`background`]: drop events no neighbour supports (background activity).
//!
//! Spatial selection first (it is the cheapest and shrinks the rest's work), then the
//! budget (a burst costs the filters after it no more than the budget: at 100 Mev/s the
//! noise filters alone would fill a core), hot pixels before the background-activity
//! test (a hot pixel would support its neighbours' noise).

pub mod background;
pub mod budget;
pub mod hot_pixels;
pub mod refractory;
pub mod roi;
mod stamps;

use serde::{Deserialize, Serialize};

pub use budget::Thinning;
pub use roi::Rect;

use crate::events::{EventBatch, SensorSize};

/// `[filter]`: what is dropped before the ring.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FilterSection {
    /// Rectangles `[x, y, width, height]` of the sensor to keep (empty: the whole sensor).
    pub roi: Vec<Rect>,
    /// Event-rate budget, million events per second of sensor time (0: none).
    pub max_rate_mev_s: f64,
    /// How a burst over the budget is thinned.
    pub thinning: Thinning,
    /// Drop hot pixels' events, learnt from their rates.
    pub hot_pixels: bool,
    /// The lowest rate of a hot pixel, events per second.
    pub hot_pixel_rate_hz: f64,
    /// How often hot pixels are relearnt, seconds of sensor time.
    pub hot_pixel_learn_s: f64,
    /// Refractory period per pixel, µs (0: off).
    pub refractory_us: u32,
    /// Background-activity filter: an event without a neighbour event this recent is
    /// dropped, µs (0: off).
    pub background_window_us: u32,
}

impl Default for FilterSection {
    fn default() -> Self {
        Self {
            roi: Vec::new(),
            max_rate_mev_s: 20.0,
            thinning: Thinning::Random,
            hot_pixels: true,
            hot_pixel_rate_hz: 500.0,
            hot_pixel_learn_s: 1.0,
            refractory_us: 0,
            background_window_us: 0,
        }
    }
}

impl FilterSection {
    /// No filter at all: every event passes (the reference the filters are scored against).
    pub fn none() -> Self {
        Self { hot_pixels: false, max_rate_mev_s: 0.0, ..Self::default() }
    }

    /// Checks every value, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.hot_pixel_rate_hz.is_finite() && self.hot_pixel_rate_hz > 0.0) {
            return Err(format!("filter.hot_pixel_rate_hz = {} must be positive", self.hot_pixel_rate_hz));
        }
        if !(self.hot_pixel_learn_s.is_finite() && (0.001..=3600.0).contains(&self.hot_pixel_learn_s)) {
            return Err(format!("filter.hot_pixel_learn_s = {} must be within 0.001 and 3600", self.hot_pixel_learn_s));
        }
        if self.refractory_us > refractory::MAX_PERIOD_US {
            return Err(format!(
                "filter.refractory_us = {} must be at most {}",
                self.refractory_us,
                refractory::MAX_PERIOD_US
            ));
        }
        if self.background_window_us > background::MAX_WINDOW_US {
            return Err(format!(
                "filter.background_window_us = {} must be at most {}",
                self.background_window_us,
                background::MAX_WINDOW_US
            ));
        }
        if !(self.max_rate_mev_s.is_finite() && self.max_rate_mev_s >= 0.0) {
            return Err(format!("filter.max_rate_mev_s = {} must be 0 (no budget) or more", self.max_rate_mev_s));
        }
        Ok(())
    }

    /// The filters for `sensor`; an ROI rectangle off the sensor is an error naming it.
    pub fn build(&self, sensor: SensorSize) -> Result<EventFilters, String> {
        if let Some((i, r)) = self.roi.iter().enumerate().find(|(_, r)| !r.fits(sensor)) {
            return Err(format!(
                "filter.roi[{i}] = [{}, {}, {}, {}] is empty or leaves the {sensor} sensor",
                r.x, r.y, r.width, r.height
            ));
        }
        Ok(EventFilters {
            sensor,
            roi: (!self.roi.is_empty()).then(|| roi::RoiFilter::new(sensor, &self.roi)),
            hot_pixels: self.hot_pixels.then(|| {
                let learn_us = (self.hot_pixel_learn_s * 1e6).round() as i64;
                hot_pixels::HotPixelFilter::new(sensor, learn_us, self.hot_pixel_rate_hz)
            }),
            refractory: (self.refractory_us > 0).then(|| refractory::RefractoryFilter::new(sensor, self.refractory_us)),
            background: (self.background_window_us > 0)
                .then(|| background::BackgroundActivityFilter::new(sensor, self.background_window_us)),
            budget: (self.max_rate_mev_s > 0.0)
                .then(|| budget::RateBudget::new(sensor, self.max_rate_mev_s, self.thinning)),
            stats: FilterStats { budget_keep_share: 1.0, ..FilterStats::default() },
        })
    }
}

/// What the filters dropped so far, each event counted once, by the first filter that
/// dropped it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
pub struct FilterStats {
    /// Events that reached the filters.
    pub events_in: u64,
    /// Outside the region of interest.
    pub outside_roi: u64,
    /// From hot pixels.
    pub hot_pixel: u64,
    /// Within a pixel's refractory period.
    pub refractory: u64,
    /// Without a neighbour's support (background activity).
    pub background: u64,
    /// Thinned to the rate budget.
    pub thinned: u64,
    /// Pixels hot now.
    pub hot_pixels_now: u64,
    /// The share of events the rate budget keeps now (1: no thinning).
    pub budget_keep_share: f64,
}

impl FilterStats {
    /// Events the filters dropped.
    pub fn dropped(&self) -> u64 {
        self.outside_roi + self.hot_pixel + self.refractory + self.background + self.thinned
    }

    /// What a person should know in words at the end of a run: what was dropped, by
    /// which filter (nothing when nothing was).
    pub fn notes(&self) -> Vec<String> {
        let share = |n: u64| 100.0 * n as f64 / self.events_in.max(1) as f64;
        let mut notes = Vec::new();
        let dropped = [
            (self.outside_roi, "outside the region of interest".to_string()),
            (self.thinned, "to the event-rate budget (filter.max_rate_mev_s)".to_string()),
            (self.hot_pixel, format!("from hot pixels ({} pixels hot at the end)", self.hot_pixels_now)),
            (self.refractory, "within a pixel's refractory period".to_string()),
            (self.background, "as background activity (no neighbour's support)".to_string()),
        ];
        for (count, why) in dropped.into_iter().filter(|(count, _)| *count > 0) {
            notes.push(format!("{count} of {} events ({:.2} %) dropped {why}", self.events_in, share(count)));
        }
        notes
    }
}

/// The configured filters of one sensor, applied in order.
pub struct EventFilters {
    sensor: SensorSize,
    roi: Option<roi::RoiFilter>,
    hot_pixels: Option<hot_pixels::HotPixelFilter>,
    refractory: Option<refractory::RefractoryFilter>,
    background: Option<background::BackgroundActivityFilter>,
    budget: Option<budget::RateBudget>,
    stats: FilterStats,
}

impl EventFilters {
    /// Whether any filter is on: when none is, events need not be copied to be filtered.
    pub fn any(&self) -> bool {
        self.roi.is_some()
            || self.hot_pixels.is_some()
            || self.refractory.is_some()
            || self.background.is_some()
            || self.budget.is_some()
    }

    /// Drops from `batch` (time-ordered) what the filters drop, counting it.
    pub fn apply(&mut self, batch: &mut EventBatch) {
        let (w, h) = (self.sensor.width, self.sensor.height);
        let s = &mut self.stats;
        s.events_in += batch.len() as u64;
        if let Some(f) = &self.roi {
            s.outside_roi += f.retain(batch) as u64;
        }
        if let Some(f) = &mut self.budget {
            s.thinned += f.retain(batch, w, h) as u64;
            s.budget_keep_share = f.keep_share();
        }
        if let Some(f) = &mut self.hot_pixels {
            s.hot_pixel += f.retain(batch) as u64;
            s.hot_pixels_now = f.hot_count() as u64;
        }
        if let Some(f) = &mut self.refractory {
            s.refractory += f.retain(batch, w, h) as u64;
        }
        if let Some(f) = &mut self.background {
            s.background += f.retain(batch, w, h) as u64;
        }
    }

    /// The counters so far.
    pub fn stats(&self) -> FilterStats {
        self.stats
    }
}

#[cfg(test)]
mod tests {
    //! Each filter on a labelled stream: a simulated scene with background activity and
    //! hot pixels merged in, every event knowing what made it.

    use super::*;
    use crate::sim::noise::{Label, LabelledEvents, NoiseConfig};
    use crate::sim::{CameraConfig, Procedural, Scene, SceneConfig};

    const SENSOR: SensorSize = SensorSize::new(160, 120);

    /// 400 ms of a moving checkerboard with `noise`.
    fn labelled(noise: NoiseConfig) -> LabelledEvents {
        let mut config = SceneConfig::procedural(SENSOR, Procedural::Checkerboard, 3);
        config.camera = CameraConfig { noise_rate_hz: 0.0, ..CameraConfig::default() };
        let (signal, _) = Scene::new(config).unwrap().simulate(400_000);
        noise.add_to(&signal, SENSOR, (0, 400_000))
    }

    /// Runs `section` over `stream` in packets; returns the share of each label kept
    /// (signal, background, hot pixel) and the counters.
    fn kept_shares(section: &FilterSection, stream: &LabelledEvents) -> ([f64; 3], FilterStats, EventBatch) {
        let mut filters = section.build(SENSOR).unwrap();
        let mut kept = EventBatch::default();
        for start in (0..stream.events.len()).step_by(5000) {
            let mut packet = stream.events.slice(start..(start + 5000).min(stream.events.len()));
            filters.apply(&mut packet);
            kept.extend_from(&packet);
        }
        // Kept events are a subsequence of the stream: walk both to label them.
        let (mut totals, mut kept_by) = ([0usize; 3], [0usize; 3]);
        let mut j = 0;
        for (i, &label) in stream.labels.iter().enumerate() {
            let slot = label as usize;
            totals[slot] += 1;
            let e = &stream.events;
            if j < kept.len() && (kept.t_us[j], kept.x[j], kept.y[j]) == (e.t_us[i], e.x[i], e.y[i]) {
                kept_by[slot] += 1;
                j += 1;
            }
        }
        assert_eq!(j, kept.len(), "the filters kept events that were not in the stream");
        let stats = filters.stats();
        assert_eq!(stats.events_in, stream.events.len() as u64);
        assert_eq!(stats.events_in - stats.dropped(), kept.len() as u64, "every dropped event is counted once");
        (std::array::from_fn(|k| kept_by[k] as f64 / totals[k].max(1) as f64), stats, kept)
    }

    #[test]
    fn background_activity_is_removed_and_edges_kept() {
        let noise = NoiseConfig { background_hz: 5.0, hot_pixels: 0, hot_rate_hz: 0.0, seed: 1 };
        let stream = labelled(noise);
        let section = FilterSection { background_window_us: 3000, ..FilterSection::none() };
        let ([signal, background, _], stats, _) = kept_shares(&section, &stream);
        assert!(background < 0.3, "{:.1} % of the background activity kept", 100.0 * background);
        assert!(signal > 0.9, "{:.1} % of the signal kept", 100.0 * signal);
        assert!(stats.background > 0 && stats.hot_pixel == 0);
    }

    #[test]
    fn hot_pixels_are_learnt_and_dropped_and_the_scene_is_not() {
        let noise = NoiseConfig { background_hz: 0.5, hot_pixels: 20, hot_rate_hz: 3000.0, seed: 2 };
        let stream = labelled(noise);
        let section = FilterSection { hot_pixels: true, ..FilterSection::none() };
        let ([signal, _, hot], stats, kept) = kept_shares(&section, &stream);
        // Learning takes two periods (50 and 100 ms): what passes is from the first ones.
        assert!(hot < 0.3, "{:.1} % of the hot pixels' events kept", 100.0 * hot);
        let hot_pixels: std::collections::HashSet<(u16, u16)> = (0..stream.labels.len())
            .filter(|&i| stream.labels[i] == Label::HotPixel)
            .map(|i| (stream.events.x[i], stream.events.y[i]))
            .collect();
        let late = kept.iter().filter(|e| e.t_us >= 200_000 && hot_pixels.contains(&(e.x, e.y))).count();
        assert_eq!(late, 0, "hot pixels' events kept after 200 ms");
        assert!(signal > 0.995, "{:.2} % of the signal kept", 100.0 * signal);
        assert!((18..=22).contains(&stats.hot_pixels_now), "{} pixels hot", stats.hot_pixels_now);
    }

    #[test]
    fn refractory_keeps_one_event_per_pixel_per_period() {
        let noise = NoiseConfig { background_hz: 1.0, hot_pixels: 5, hot_rate_hz: 5000.0, seed: 3 };
        let stream = labelled(noise);
        let section = FilterSection { refractory_us: 1000, ..FilterSection::none() };
        let mut filters = section.build(SENSOR).unwrap();
        let mut events = stream.events.clone();
        filters.apply(&mut events);
        let mut last = vec![i64::MIN / 2; SENSOR.pixel_count()];
        for e in events.iter() {
            let i = e.y as usize * SENSOR.width as usize + e.x as usize;
            assert!(e.t_us - last[i] >= 1000, "({}, {}) twice within 1 ms", e.x, e.y);
            last[i] = e.t_us;
        }
        // The hot pixels fire every 200 µs: four of five events go.
        let ([_, _, hot], _, _) = kept_shares(&section, &stream);
        assert!((0.15..0.25).contains(&hot), "{:.1} % of the hot pixels' events kept", 100.0 * hot);
    }

    #[test]
    fn the_roi_keeps_its_rectangles_only() {
        let stream = labelled(NoiseConfig { background_hz: 1.0, hot_pixels: 0, hot_rate_hz: 0.0, seed: 4 });
        let rects = vec![Rect::from([0, 0, 40, 30]), Rect::from([100, 60, 60, 60])];
        let mut filters = FilterSection { roi: rects.clone(), ..FilterSection::none() }.build(SENSOR).unwrap();
        let mut events = stream.events.clone();
        filters.apply(&mut events);
        let inside =
            |x: u16, y: u16| rects.iter().any(|r| x >= r.x && x < r.x + r.width && y >= r.y && y < r.y + r.height);
        assert!(events.iter().all(|e| inside(e.x, e.y)));
        let expected = stream.events.iter().filter(|e| inside(e.x, e.y)).count();
        assert_eq!(events.len(), expected);
        assert_eq!(filters.stats().outside_roi as usize, stream.events.len() - expected);
        let off = FilterSection { roi: vec![Rect::from([150, 0, 20, 10])], ..FilterSection::none() }.build(SENSOR);
        assert!(off.err().unwrap().contains("filter.roi[0]"));
        // As the config writes it.
        let section: FilterSection = toml::from_str("roi = [[0, 0, 40, 30], [100, 60, 60, 60]]").unwrap();
        assert_eq!(section.roi, rects);
    }

    #[test]
    fn a_burst_is_thinned_to_the_budget_by_every_policy() {
        // 2.4 Mev/s of uniform events against a budget of 0.8 Mev/s, then a quiet part.
        let mut burst = EventBatch::default();
        let mut rng = crate::rng::Rng::new(5);
        for k in 0..240_000i64 {
            burst.push_raw(k * 5 / 12, rng.below(160) as u16, rng.below(120) as u16, k % 2 == 0);
        }
        for k in 0..1_000i64 {
            burst.push_raw(100_000 + k * 50, rng.below(160) as u16, rng.below(120) as u16, true);
        }
        for policy in [Thinning::Random, Thinning::Spatial, Thinning::Refractory] {
            let section = FilterSection { max_rate_mev_s: 0.8, thinning: policy, ..FilterSection::none() };
            let mut filters = section.build(SENSOR).unwrap();
            let mut kept = EventBatch::default();
            for start in (0..burst.len()).step_by(4000) {
                let mut packet = burst.slice(start..(start + 4000).min(burst.len()));
                filters.apply(&mut packet);
                kept.extend_from(&packet);
            }
            // After its first buckets, the burst comes through at about the budget.
            let in_burst = kept.window(20_000, 100_000).len() as f64 / 0.08 / 1e6;
            assert!((0.6..1.0).contains(&in_burst), "{policy:?}: {in_burst:.2} Mev/s kept of the burst");
            // The quiet part (20 kev/s) passes whole once the burst is over.
            assert!(kept.window(110_000, 150_000).len() >= 795, "{policy:?}: the quiet part thinned");
            let stats = filters.stats();
            assert_eq!(stats.thinned as usize, burst.len() - kept.len(), "{policy:?}: thinned events counted");
        }
    }
}
