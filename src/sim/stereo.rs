//! A simulated stereo rig of two event cameras in DSEC's layout: the fixture of the
//! paper's disparity protocol (Sec. 4.2), with exact disparity.
//!
//! Both cameras share the rectified geometry of a rig with a horizontal `baseline_m`
//! and focal length `focal_px`, and look at one textured plane: fronto-parallel at
//! `depth_m` (disparity f·B/Z everywhere), or slanted (turned about the vertical and
//! the horizontal axis, so that disparity changes across the view). For a plane,
//! disparity is affine in the left view's pixels, d(x, y) = c + a·(x − cx) + b·(y − cy),
//! so the right camera's pixel (x − d, y) sees what the left one's (x, y) sees: the
//! right camera is the left one's scene through that plane-induced map, exactly. The
//! texture slides over the plane under the simulator's motion (as a rig driving past a
//! wall would see it), so the disparity of each left pixel stays what it is.
//!
//! The right camera is, on request, radially distorted (k1 about the principal point):
//! its events are moved to where a distorted sensor would record them, and its
//! `rectify_map.h5` undoes that, as DSEC's do; the left camera is rectified already
//! (its map is the identity). `dark` scenes are dim (the texture at a sixth of its
//! brightness, near the sensor's dark-current floor) with much more background noise,
//! as the paper's night sequences.

use std::path::Path;

use serde::Serialize;

use super::{Procedural, Scene, SceneConfig, SimError, Texture, TextureSource, procedural};
use crate::events::{EventBatch, SensorSize};
use crate::formats::dsec_stereo::{Calibration, DisparityMap, RectifyMap, StereoError, StereoSequenceWriter};
use crate::geometry::Homography;
use crate::rng::Rng;
use crate::sim::EventCamera;

/// The plane the rig looks at.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Plane {
    /// Facing the rig: one disparity everywhere.
    Fronto,
    /// Turned 30° about the vertical axis and 10° about the horizontal one.
    Slanted,
}

/// How the scene is lit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Lighting {
    /// The simulator's usual brightness and noise.
    Bright,
    /// Dim and noisy.
    Dark,
}

/// One stereo sequence to simulate.
#[derive(Clone, Debug)]
pub struct StereoConfig {
    /// Sensor, texture, motion, camera model, seed and start time (of both cameras).
    pub scene: SceneConfig,
    /// The plane.
    pub plane: Plane,
    /// Distance to the plane along the optical axis at the view's centre, metres.
    pub depth_m: f64,
    /// Distance between the cameras, metres.
    pub baseline_m: f64,
    /// Focal length, pixels (`None`: 0.875 × the sensor width, DSEC's ratio).
    pub focal_px: Option<f64>,
    /// Radial distortion of the right camera (0: none).
    pub right_k1: f64,
    /// Lighting.
    pub lighting: Lighting,
    /// Disparity maps per second (DSEC: 10).
    pub disparity_hz: f64,
    /// Length, µs.
    pub duration_us: i64,
}

/// Dark scenes: texture brightness factor, background noise (events per pixel per
/// second) and threshold mismatch.
const DARK_BRIGHTNESS: f32 = 1.0 / 6.0;
const DARK_NOISE_HZ: f64 = 8.0;
const DARK_THRESHOLD_SIGMA: f64 = 0.06;

/// Slant of [`Plane::Slanted`] about the vertical and the horizontal axis, degrees.
const SLANT_DEG: [f64; 2] = [30.0, 10.0];

/// What [`simulate`] wrote.
#[derive(Clone, Debug, Serialize)]
pub struct StereoSummary {
    /// Events of the left and the right camera.
    pub events: [u64; 2],
    /// Right-camera events the distortion moved off the sensor.
    pub distorted_off_sensor: u64,
    /// Smallest and largest true disparity in the view, pixels.
    pub disparity_range_px: [f64; 2],
    /// Disparity maps written.
    pub disparity_maps: usize,
    /// The calibration written.
    pub calibration: Calibration,
}

/// Why a stereo sequence could not be simulated.
#[derive(Debug, thiserror::Error)]
pub enum StereoSimError {
    /// The scene could not be made.
    #[error(transparent)]
    Scene(#[from] SimError),
    /// The layout could not be written.
    #[error(transparent)]
    Write(#[from] StereoError),
}

/// The rig's disparity model in the left view: d = c + a·(x − cx) + b·(y − cy).
#[derive(Clone, Copy, Debug)]
struct DisparityPlane {
    c: f64,
    a: f64,
    b: f64,
    centre: [f64; 2],
}

impl DisparityPlane {
    fn new(config: &StereoConfig, focal_px: f64, centre: [f64; 2]) -> Self {
        let c = focal_px * config.baseline_m / config.depth_m;
        // A plane Z = Z0 + tan(θ)·X + tan(φ)·Y: 1/Z, and so disparity, is affine in the
        // image, d = c·(1 − tan θ·(x − cx)/f − tan φ·(y − cy)/f).
        let (a, b) = match config.plane {
            Plane::Fronto => (0.0, 0.0),
            Plane::Slanted => {
                let [theta, phi] = SLANT_DEG.map(f64::to_radians);
                (-c * theta.tan() / focal_px, -c * phi.tan() / focal_px)
            }
        };
        Self { c, a, b, centre }
    }

    fn at(&self, x: f64, y: f64) -> f64 {
        self.c + self.a * (x - self.centre[0]) + self.b * (y - self.centre[1])
    }

    /// Right pixel → left pixel: x_L = x_R + d(x_L, y), solved for x_L.
    fn right_to_left(&self) -> Homography {
        let [cx, cy] = self.centre;
        let k = 1.0 / (1.0 - self.a);
        Homography([[k, self.b * k, (self.c - self.a * cx - self.b * cy) * k], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    }
}

/// Radial distortion about the principal point, in units of the focal length.
#[derive(Clone, Copy, Debug)]
struct Radial {
    k1: f64,
    focal_px: f64,
    centre: [f64; 2],
}

impl Radial {
    /// Rectified → raw position.
    fn distort(&self, p: [f64; 2]) -> [f64; 2] {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let g = 1.0 + self.k1 * (dx * dx + dy * dy) / (self.focal_px * self.focal_px);
        [self.centre[0] + dx * g, self.centre[1] + dy * g]
    }

    /// Raw → rectified position (fixed-point iteration; the distortions used here are
    /// mild, so it converges to well under a thousandth of a pixel).
    fn undistort(&self, raw: [f64; 2]) -> [f64; 2] {
        let mut q = raw;
        for _ in 0..30 {
            let (dx, dy) = (q[0] - self.centre[0], q[1] - self.centre[1]);
            let g = 1.0 + self.k1 * (dx * dx + dy * dy) / (self.focal_px * self.focal_px);
            q = [self.centre[0] + (raw[0] - self.centre[0]) / g, self.centre[1] + (raw[1] - self.centre[1]) / g];
        }
        q
    }
}

/// Simulates the sequence of `config` into `dir` in DSEC's layout.
pub fn simulate(config: &StereoConfig, dir: &Path) -> Result<StereoSummary, StereoSimError> {
    let mut scene_config = config.scene.clone();
    let sensor = scene_config.sensor;
    if config.lighting == Lighting::Dark {
        scene_config.camera.noise_rate_hz = DARK_NOISE_HZ;
        scene_config.camera.threshold_sigma = DARK_THRESHOLD_SIGMA;
    }
    let (w, h) = (sensor.width as f64, sensor.height as f64);
    let focal_px = config.focal_px.unwrap_or(0.875 * w);
    let centre = [(w - 1.0) / 2.0, (h - 1.0) / 2.0];
    let plane = DisparityPlane::new(config, focal_px, centre);
    let corners = [[0.0, 0.0], [w - 1.0, 0.0], [0.0, h - 1.0], [w - 1.0, h - 1.0]];
    let disparities = corners.map(|[x, y]| plane.at(x, y));
    let (d_min, d_max) = disparities.iter().fold((f64::MAX, f64::MIN), |(lo, hi), &d| (lo.min(d), hi.max(d)));
    if d_min <= 0.5 || d_max >= w / 2.0 {
        return Err(SimError::Config(format!(
            "disparities of {d_min:.1}..{d_max:.1} px: choose depth, baseline and focal length for 1..{} px",
            w / 2.0
        ))
        .into());
    }

    // One texture for both views, wide enough for the right view's shift too.
    let wider = SensorSize::new((w + d_max).ceil().min(65535.0) as u16, sensor.height);
    let (tw, th) = super::Trajectory::texture_size_for(&scene_config.motion, wider);
    let (mut texture, image_scale) = match &scene_config.texture {
        TextureSource::Procedural(kind) => {
            (procedural::generate(*kind, tw, th, &mut Rng::new(scene_config.seed).fork(1)), 1.0)
        }
        TextureSource::Image(path) => {
            Texture::from_image(path, tw, th).map_err(|source| SimError::Texture { path: path.clone(), source })?
        }
    };
    if config.lighting == Lighting::Dark {
        texture = texture.map(|v| v * DARK_BRIGHTNESS);
    }
    let left = Scene::with_texture(scene_config.clone(), texture, image_scale)?;
    let duration_us = config.duration_us.max(0);
    let (left_events, _) = left.simulate(duration_us);

    let mut right_trajectory = left.trajectory.clone();
    right_trajectory.view = Some(plane.right_to_left());
    let t_start = scene_config.t_start_us;
    let mut rng = Rng::new(scene_config.seed).fork(4);
    let mut right_camera =
        EventCamera::new(scene_config.camera, &right_trajectory, &left.log_texture, t_start, &mut rng);
    let mut rectified_right = EventBatch::default();
    right_camera.advance(t_start + duration_us, &right_trajectory, &left.log_texture, &mut rectified_right);

    let radial = Radial { k1: config.right_k1, focal_px, centre };
    let (right_events, off_sensor) =
        if config.right_k1 == 0.0 { (rectified_right, 0) } else { distort_events(&rectified_right, &radial, sensor) };
    let right_map = if config.right_k1 == 0.0 {
        RectifyMap::identity(sensor)
    } else {
        let xy = (0..sensor.height)
            .flat_map(|y| (0..sensor.width).map(move |x| [x as f64, y as f64]))
            .map(|p| radial.undistort(p).map(|v| v as f32))
            .collect();
        RectifyMap { sensor, xy }
    };

    let calibration = Calibration { sensor, focal_px, centre_px: centre, baseline_m: Some(config.baseline_m) };
    let writer = StereoSequenceWriter::create(dir)?;
    writer.camera("left", &left_events, t_start, &RectifyMap::identity(sensor))?;
    writer.camera("right", &right_events, t_start, &right_map)?;
    writer.calibration(&calibration, config.right_k1)?;
    let map = disparity_map(&plane, sensor);
    let period_us = (1e6 / config.disparity_hz.max(1e-3)).round() as i64;
    let maps: Vec<(u32, i64, DisparityMap)> = (0..)
        .map(|k: u32| (k, t_start + k as i64 * period_us))
        .take_while(|&(_, t)| t <= t_start + duration_us)
        // DSEC numbers its maps by the 20 Hz image they belong to: every other number.
        .map(|(k, t)| (2 * k, t, map.clone()))
        .collect();
    writer.disparities(&maps)?;
    Ok(StereoSummary {
        events: [left_events.len() as u64, right_events.len() as u64],
        distorted_off_sensor: off_sensor,
        disparity_range_px: [d_min, d_max],
        disparity_maps: maps.len(),
        calibration,
    })
}

/// The true disparity of every left pixel whose match lies on the right sensor.
fn disparity_map(plane: &DisparityPlane, sensor: SensorSize) -> DisparityMap {
    let raw = (0..sensor.height)
        .flat_map(|y| (0..sensor.width).map(move |x| (x as f64, y as f64)))
        .map(|(x, y)| {
            let d = plane.at(x, y);
            if d > 0.0 && x - d >= 0.0 { (d * 256.0).round().clamp(1.0, 65535.0) as u16 } else { 0 }
        })
        .collect();
    DisparityMap { sensor, raw }
}

/// Rectified events moved to where the distorted sensor records them (rounded); those
/// it would not see are left out and counted.
fn distort_events(events: &EventBatch, radial: &Radial, sensor: SensorSize) -> (EventBatch, u64) {
    let mut out = EventBatch::with_capacity(events.len());
    let mut off = 0;
    for i in 0..events.len() {
        let [x, y] = radial.distort([events.x[i] as f64, events.y[i] as f64]).map(f64::round);
        if x >= 0.0 && y >= 0.0 && x < sensor.width as f64 && y < sensor.height as f64 {
            out.push_raw(events.t_us[i], x as u16, y as u16, events.p[i] == 1);
        } else {
            off += 1;
        }
    }
    (out, off)
}

/// The texture of the fixture when none is named: blobs, the procedural kind no
/// training uses.
pub const DEFAULT_TEXTURE: Procedural = Procedural::Blobs;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_right_view_is_the_left_shifted_by_the_disparity() {
        let config = StereoConfig {
            scene: SceneConfig::procedural(SensorSize::new(64, 48), DEFAULT_TEXTURE, 1),
            plane: Plane::Slanted,
            depth_m: 5.0,
            baseline_m: 0.5,
            focal_px: None,
            right_k1: 0.0,
            lighting: Lighting::Bright,
            disparity_hz: 10.0,
            duration_us: 0,
        };
        let plane = DisparityPlane::new(&config, 56.0, [31.5, 23.5]);
        let s = plane.right_to_left();
        for (x, y) in [(3.0, 4.0), (40.0, 30.0), (60.0, 2.0)] {
            let d = plane.at(x, y);
            let (xl, yl) = s.apply(x - d, y).unwrap();
            assert!((xl - x).abs() < 1e-9 && (yl - y).abs() < 1e-12, "({x}, {y}) → ({xl}, {yl})");
        }
        assert!(plane.at(0.0, 0.0) > plane.at(63.0, 0.0), "slanted: nearer on the left");
    }

    #[test]
    fn undistortion_inverts_the_distortion() {
        let radial = Radial { k1: -0.08, focal_px: 300.0, centre: [160.0, 120.0] };
        for p in [[0.0, 0.0], [319.0, 239.0], [200.0, 10.0]] {
            let back = radial.undistort(radial.distort(p));
            assert!((back[0] - p[0]).abs() < 1e-6 && (back[1] - p[1]).abs() < 1e-6, "{p:?} → {back:?}");
        }
        let moved = radial.distort([0.0, 0.0]);
        assert!(moved[0] > 0.5, "a corner moves inward with k1 < 0: {moved:?}");
    }
}
