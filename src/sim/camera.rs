//! The event camera model: per-pixel log-intensity contrast thresholds.
//!
//! Each pixel remembers the log intensity at its last event. When the current log
//! intensity has moved by its ON (or OFF) threshold from there, it fires and the memory
//! moves by one threshold, as often as the change allows. Between two render steps the
//! log intensity is taken as linear in time, and each event gets the time at which that
//! line crosses its level. Thresholds differ per pixel (Gaussian mismatch), events
//! within the refractory period of the pixel's previous one are suppressed (counted),
//! and background-activity noise adds events at random pixels and times.

use serde::{Deserialize, Serialize};

use super::texture::Texture;
use super::trajectory::Trajectory;
use crate::events::{EventBatch, SensorSize};
use crate::rng::Rng;

/// The sensor's parameters.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Mean ON threshold, in log intensity.
    pub contrast_on: f64,
    /// Mean OFF threshold, in log intensity.
    pub contrast_off: f64,
    /// Standard deviation of the per-pixel threshold mismatch.
    pub threshold_sigma: f64,
    /// Refractory period, microseconds.
    pub refractory_us: i64,
    /// Background-activity noise, events per pixel per second.
    pub noise_rate_hz: f64,
    /// Largest image motion of a render step, pixels (smaller is more exact, slower).
    pub max_step_px: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        Self {
            contrast_on: 0.2,
            contrast_off: 0.2,
            threshold_sigma: 0.03,
            refractory_us: 100,
            noise_rate_hz: 0.1,
            max_step_px: 0.5,
        }
    }
}

impl CameraConfig {
    /// Checks the values are usable, naming the bad one.
    pub fn validate(&self) -> Result<(), String> {
        let checks = [
            ("contrast_on", self.contrast_on, 0.01, 5.0),
            ("contrast_off", self.contrast_off, 0.01, 5.0),
            ("threshold_sigma", self.threshold_sigma, 0.0, 1.0),
            ("refractory_us", self.refractory_us as f64, 0.0, 1e6),
            ("noise_rate_hz", self.noise_rate_hz, 0.0, 1e4),
            ("max_step_px", self.max_step_px, 0.01, 10.0),
        ];
        super::check_ranges("camera", &checks)
    }
}

/// Smallest per-pixel threshold after mismatch, so that no pixel fires without limit.
const MIN_THRESHOLD: f32 = 0.01;
/// Offset added before the logarithm, as real sensors have a dark-current floor.
pub const LOG_EPS: f32 = 0.03;
const MAX_DT_US: f64 = 1000.0;
const MIN_DT_US: f64 = 5.0;

/// Counters of the simulation. They count events as generated, including those of the
/// last step that lie past the requested end and are held back for the next call.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CameraStats {
    /// Render steps taken.
    pub steps: u64,
    /// Contrast events emitted.
    pub signal_events: u64,
    /// Noise events emitted.
    pub noise_events: u64,
    /// Events suppressed by the refractory period.
    pub refractory_suppressed: u64,
}

/// Simulates the sensor over a moving log-intensity texture, step by step.
pub struct EventCamera {
    sensor: SensorSize,
    config: CameraConfig,
    noise: Rng,
    c_on: Vec<f32>,
    c_off: Vec<f32>,
    reference: Vec<f32>,
    last_log: Vec<f32>,
    next_log: Vec<f32>,
    last_event_us: Vec<i64>,
    t_us: i64,
    t_origin_us: i64,
    dt_us: f64,
    step_events: Vec<(i64, u32, bool)>,
    /// Events of the last step at or after the last `until_us`.
    pending: EventBatch,
    stats: CameraStats,
}

impl EventCamera {
    /// A camera looking at `log_texture` along `trajectory`, starting at `t_start_us`
    /// (the trajectory's time zero).
    pub fn new(
        config: CameraConfig,
        trajectory: &Trajectory,
        log_texture: &Texture,
        t_start_us: i64,
        rng: &mut Rng,
    ) -> Self {
        let sensor = trajectory.sensor;
        let n = sensor.pixel_count();
        let mut thresholds = rng.fork(1);
        let mut draw = |mean: f64| -> Vec<f32> {
            (0..n).map(|_| ((mean + config.threshold_sigma * thresholds.normal()) as f32).max(MIN_THRESHOLD)).collect()
        };
        let c_on = draw(config.contrast_on);
        let c_off = draw(config.contrast_off);
        let mut cam = Self {
            sensor,
            config,
            noise: rng.fork(2),
            c_on,
            c_off,
            reference: vec![0.0; n],
            last_log: vec![0.0; n],
            next_log: vec![0.0; n],
            last_event_us: vec![i64::MIN / 2; n],
            t_us: t_start_us,
            t_origin_us: t_start_us,
            dt_us: MAX_DT_US / 4.0,
            step_events: Vec::new(),
            pending: EventBatch::default(),
            stats: CameraStats::default(),
        };
        render(sensor, trajectory, log_texture, 0.0, &mut cam.last_log);
        cam.reference.copy_from_slice(&cam.last_log);
        cam
    }

    /// Counters so far.
    pub fn stats(&self) -> CameraStats {
        self.stats
    }

    /// Simulates up to `until_us`, appending the events before it (sorted by time) to
    /// `out`. Steps never depend on `until_us`, so calling this in pieces gives exactly
    /// the events of one call.
    pub fn advance(&mut self, until_us: i64, trajectory: &Trajectory, log_texture: &Texture, out: &mut EventBatch) {
        let ready = self.pending.t_us.partition_point(|&t| t < until_us);
        out.extend_from_range(&self.pending, 0..ready);
        self.pending = self.pending.slice(ready..self.pending.len());
        while self.t_us < until_us {
            let t0 = self.t_us;
            let t1 = t0 + self.choose_dt(trajectory).round().max(1.0) as i64;
            let ts = (t1 - self.t_origin_us) as f64 * 1e-6;
            render(self.sensor, trajectory, log_texture, ts, &mut self.next_log);
            self.fire(t0, t1);
            std::mem::swap(&mut self.last_log, &mut self.next_log);
            self.add_noise(t0, t1);
            self.step_events.sort_by_key(|e| e.0);
            let w = self.sensor.width as u32;
            out.reserve(self.step_events.len());
            for &(t, pixel, on) in &self.step_events {
                let dest = if t < until_us { &mut *out } else { &mut self.pending };
                dest.push_raw(t, (pixel % w) as u16, (pixel / w) as u16, on);
            }
            self.step_events.clear();
            self.t_us = t1;
            self.stats.steps += 1;
        }
    }

    /// The next step length: the largest (up to 1 ms) whose image motion stays under
    /// `max_step_px` at the sensor's corners and centre.
    fn choose_dt(&mut self, trajectory: &Trajectory) -> f64 {
        let t = (self.t_us - self.t_origin_us) as f64 * 1e-6;
        let (w, h) = (self.sensor.width as f64 - 1.0, self.sensor.height as f64 - 1.0);
        let probes = [(0.0, 0.0), (w, 0.0), (0.0, h), (w, h), (w / 2.0, h / 2.0)];
        let a = trajectory.homography_at(t);
        let mut dt = (self.dt_us * 1.25).min(MAX_DT_US);
        loop {
            let b = trajectory.homography_at(t + dt * 1e-6);
            let motion = probes
                .iter()
                .filter_map(|&(x, y)| {
                    let (ax, ay) = a.apply(x, y)?;
                    let (bx, by) = b.apply(x, y)?;
                    Some((ax - bx).hypot(ay - by))
                })
                .fold(0.0, f64::max);
            if motion <= self.config.max_step_px || dt <= MIN_DT_US {
                break;
            }
            dt *= 0.5;
        }
        self.dt_us = dt;
        dt
    }

    /// Threshold crossings of every pixel between `last_log` (at t0) and `next_log` (at t1).
    fn fire(&mut self, t0: i64, t1: i64) {
        let span = (t1 - t0) as f32;
        let refractory = self.config.refractory_us;
        for i in 0..self.reference.len() {
            let (l0, l1) = (self.last_log[i], self.next_log[i]);
            let mut r = self.reference[i];
            let dl = l1 - l0;
            let (c_on, c_off) = (self.c_on[i], self.c_off[i]);
            while l1 - r >= c_on || r - l1 >= c_off {
                let on = l1 > r;
                r += if on { c_on } else { -c_off };
                let frac = if dl.abs() > 1e-12 { ((r - l0) / dl).clamp(0.0, 1.0) } else { 1.0 };
                let t = t0 + (frac * span) as i64;
                if t - self.last_event_us[i] >= refractory {
                    self.last_event_us[i] = t;
                    self.step_events.push((t, i as u32, on));
                    self.stats.signal_events += 1;
                } else {
                    self.stats.refractory_suppressed += 1;
                }
            }
            self.reference[i] = r;
        }
    }

    fn add_noise(&mut self, t0: i64, t1: i64) {
        let events = &mut self.step_events;
        let count = super::noise::background_activity(
            &mut self.noise,
            self.sensor.pixel_count(),
            self.config.noise_rate_hz,
            (t0, t1),
            |t, pixel, on| events.push((t, pixel, on)),
        );
        self.stats.noise_events += count;
    }
}

/// The log-intensity image the sensor sees at trajectory time `t_s`.
pub fn render(sensor: SensorSize, trajectory: &Trajectory, log_texture: &Texture, t_s: f64, out: &mut [f32]) {
    let h = trajectory.homography_at(t_s).0;
    let w = sensor.width as usize;
    for (y, row) in out.chunks_exact_mut(w).enumerate() {
        let y = y as f64;
        // Numerators and denominator are affine in x along a row.
        let (mut nx, mut ny, mut d) = (h[0][1] * y + h[0][2], h[1][1] * y + h[1][2], h[2][1] * y + h[2][2]);
        for v in row.iter_mut() {
            let inv = 1.0 / d;
            *v = log_texture.sample((nx * inv) as f32, (ny * inv) as f32);
            nx += h[0][0];
            ny += h[1][0];
            d += h[2][0];
        }
    }
}
