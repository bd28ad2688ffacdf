//! The event simulator, EventPoint's source of ground truth for training and evaluation.
//!
//! A planar texture ([`texture`], [`procedural`] or an image file) is seen by a camera
//! moving under a homography trajectory ([`trajectory`]); the [`camera`] model turns the
//! changing log intensity into events. [`Scene`] knows the exact sensor → texture
//! homography at any time and, for "shapes" and checkerboard textures, where every
//! corner is on the sensor. Everything is deterministic for a seed.

pub mod camera;
pub mod ncaltech;
pub mod noise;
pub mod procedural;
#[cfg(feature = "dsec")]
pub mod stereo;
pub mod texture;
pub mod trajectory;

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::rng::Rng;
pub use camera::{CameraConfig, CameraStats, EventCamera};
pub use procedural::Procedural;
pub use texture::Texture;
pub use trajectory::{MotionConfig, Trajectory};

use crate::events::{EventBatch, SensorSize};
use crate::geometry::Homography;

/// What the camera looks at.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TextureSource {
    /// A procedural texture.
    Procedural(Procedural),
    /// An image file (PNG or JPEG), converted to gray.
    Image(PathBuf),
}

impl TextureSource {
    /// A texture named on a command line: a procedural kind (any case), else an image file.
    pub fn from_name(name: &str) -> Self {
        match clap::ValueEnum::from_str(name, true) {
            Ok(kind) => Self::Procedural(kind),
            Err(_) => Self::Image(PathBuf::from(name)),
        }
    }

    /// A short name for tables: the procedural kind, or the image's file stem.
    pub fn name(&self) -> String {
        match self {
            Self::Procedural(kind) => {
                clap::ValueEnum::to_possible_value(kind).map_or("procedural".into(), |v| v.get_name().to_string())
            }
            Self::Image(path) => path.file_stem().map_or("image".into(), |s| s.to_string_lossy().into_owned()),
        }
    }
}

/// Everything that defines a simulated recording. In TOML (see `config/sim/`), every
/// key is optional and defaults as [`SceneConfig::default`] says; unknown keys are errors.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SceneConfig {
    /// Sensor size.
    pub sensor: SensorSize,
    /// The texture.
    pub texture: TextureSource,
    /// The camera motion.
    pub motion: MotionConfig,
    /// The sensor model.
    pub camera: CameraConfig,
    /// Seed of every random choice.
    pub seed: u64,
    /// Timestamp of the first instant, microseconds.
    pub t_start_us: i64,
}

impl Default for SceneConfig {
    /// A 320×240 "shapes" scene, seed 0, default motion and camera, starting at t = 0.
    fn default() -> Self {
        Self::procedural(SensorSize::new(320, 240), Procedural::Shapes, 0)
    }
}

impl SceneConfig {
    /// Reads a scene from a TOML file; errors name the file and the line.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self, SimError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SimError::ConfigFile { path: path.to_path_buf(), message: e.to_string() })?;
        toml::from_str(&text).map_err(|e| SimError::ConfigFile { path: path.to_path_buf(), message: e.to_string() })
    }

    /// A procedural scene with default motion and camera.
    pub fn procedural(sensor: SensorSize, kind: Procedural, seed: u64) -> Self {
        Self {
            sensor,
            texture: TextureSource::Procedural(kind),
            motion: MotionConfig::default(),
            camera: CameraConfig::default(),
            seed,
            t_start_us: 0,
        }
    }
}

/// Checks that each `(name, value, lo, hi)` lies in `[lo, hi]`, naming the first that
/// does not as `section.name`.
pub(crate) fn check_ranges(section: &str, checks: &[(&str, f64, f64, f64)]) -> Result<(), String> {
    for &(name, v, lo, hi) in checks {
        if !(v.is_finite() && v >= lo && v <= hi) {
            return Err(format!("{section}.{name} = {v} must lie in [{lo}, {hi}]"));
        }
    }
    Ok(())
}

/// Why a scene could not be made.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A configuration value is out of range.
    #[error("invalid simulation setting: {0}")]
    Config(String),
    /// A scene file could not be read or parsed.
    #[error("{path}: {message}")]
    ConfigFile {
        /// The TOML file.
        path: PathBuf,
        /// What is wrong, with the line.
        message: String,
    },
    /// The texture image could not be loaded.
    #[error("texture {path}: {source}")]
    Texture {
        /// The image file.
        path: PathBuf,
        /// Why it failed.
        source: image::ImageError,
    },
}

/// A scene: texture, trajectory and the exact geometry between sensor and texture.
pub struct Scene {
    /// The configuration it was made from.
    pub config: SceneConfig,
    /// The texture, intensities in [0, 1].
    pub texture: Texture,
    /// `ln(I + LOG_EPS)` of the texture, what the sensor responds to.
    pub log_texture: Texture,
    /// The camera motion.
    pub trajectory: Trajectory,
    /// Factor by which an image texture was enlarged (1 for procedural textures).
    pub image_scale: f64,
}

impl Scene {
    /// Builds the scene of `config`.
    pub fn new(config: SceneConfig) -> Result<Self, SimError> {
        Self::check(&config)?;
        let (w, h) = Self::texture_size(&config);
        let (texture, image_scale) = match &config.texture {
            TextureSource::Procedural(kind) => {
                (procedural::generate(*kind, w, h, &mut Rng::new(config.seed).fork(1)), 1.0)
            }
            TextureSource::Image(path) => {
                Texture::from_image(path, w, h).map_err(|source| SimError::Texture { path: path.clone(), source })?
            }
        };
        Self::with_texture(config, texture, image_scale)
    }

    /// Checks the motion, camera and sensor of `config`.
    fn check(config: &SceneConfig) -> Result<(), SimError> {
        config.motion.validate().map_err(SimError::Config)?;
        config.camera.validate().map_err(SimError::Config)?;
        if config.sensor.width < 8 || config.sensor.height < 8 {
            return Err(SimError::Config(format!("sensor {} is smaller than 8x8", config.sensor)));
        }
        Ok(())
    }

    /// The scene of `config` looking at `texture` (which replaces `config.texture`'s, e.g.
    /// a random view of a photograph), enlarged by `image_scale`. The texture should be at
    /// least [`Scene::texture_size`] big, or the view leaves it near the extremes of the
    /// motion (its border pixels are then repeated).
    pub fn with_texture(config: SceneConfig, texture: Texture, image_scale: f64) -> Result<Self, SimError> {
        Self::check(&config)?;
        let root = Rng::new(config.seed);
        let trajectory =
            Trajectory::new(config.motion, config.sensor, (texture.width, texture.height), &mut root.fork(2));
        let log_texture = texture.map(|v| (v + camera::LOG_EPS).ln());
        Ok(Self { config, texture, log_texture, trajectory, image_scale })
    }

    /// The texture size (columns, rows) the scene of `config` needs so that its view
    /// stays on the texture.
    pub fn texture_size(config: &SceneConfig) -> (usize, usize) {
        Trajectory::texture_size_for(&config.motion, config.sensor)
    }

    /// Exact homography mapping sensor pixels to texture pixels at `t_us`.
    pub fn homography_at(&self, t_us: i64) -> Homography {
        self.trajectory.homography_at((t_us - self.config.t_start_us) as f64 * 1e-6)
    }

    /// Homography mapping sensor pixels at `t1_us` to sensor pixels at `t2_us`.
    pub fn sensor_homography(&self, t1_us: i64, t2_us: i64) -> Option<Homography> {
        Some(self.homography_at(t2_us).inverse()?.compose(&self.homography_at(t1_us)))
    }

    /// Corners on the sensor at `t_us`: (corner index, x, y) for those inside it.
    pub fn corners_at(&self, t_us: i64) -> Vec<(usize, f64, f64)> {
        let Some(inv) = self.homography_at(t_us).inverse() else { return Vec::new() };
        let (w, h) = (self.config.sensor.width as f64 - 0.5, self.config.sensor.height as f64 - 0.5);
        self.texture
            .corners
            .iter()
            .enumerate()
            .filter_map(|(i, c)| {
                let (x, y) = inv.apply(c[0], c[1])?;
                (x >= -0.5 && y >= -0.5 && x < w && y < h).then_some((i, x, y))
            })
            .collect()
    }

    /// A simulator of this scene's events.
    pub fn simulator(&self) -> EventCamera {
        let mut rng = Rng::new(self.config.seed).fork(3);
        EventCamera::new(self.config.camera, &self.trajectory, &self.log_texture, self.config.t_start_us, &mut rng)
    }

    /// Simulates `[t_start, t_start + duration_us)` at once.
    pub fn simulate(&self, duration_us: i64) -> (EventBatch, CameraStats) {
        let mut cam = self.simulator();
        let mut out = EventBatch::default();
        cam.advance(self.config.t_start_us + duration_us, &self.trajectory, &self.log_texture, &mut out);
        (out, cam.stats())
    }

    /// Simulates `[t_start, t_start + duration_us)` in pieces of `chunk_us`, handing each
    /// piece's events to `sink` (constant memory; the events equal [`Scene::simulate`]'s).
    pub fn simulate_into<E>(
        &self,
        duration_us: i64,
        chunk_us: i64,
        mut sink: impl FnMut(&EventBatch, i64) -> Result<(), E>,
    ) -> Result<CameraStats, E> {
        let mut cam = self.simulator();
        let mut batch = EventBatch::default();
        let end = self.config.t_start_us + duration_us.max(0);
        let mut t = self.config.t_start_us;
        while t < end {
            t = (t + chunk_us.max(1)).min(end);
            batch.clear();
            cam.advance(t, &self.trajectory, &self.log_texture, &mut batch);
            sink(&batch, t)?;
        }
        Ok(cam.stats())
    }

    /// Ground truth sampled every `step_us` over `[t_start, t_start + duration_us]`.
    pub fn ground_truth(&self, duration_us: i64, step_us: i64) -> GroundTruth {
        let step_us = step_us.max(1);
        let t0 = self.config.t_start_us;
        let samples: Vec<GroundTruthSample> = (0..=duration_us / step_us)
            .map(|k| {
                let t_us = t0 + k * step_us;
                GroundTruthSample {
                    t_us,
                    sensor_to_texture: self.homography_at(t_us),
                    corners: self.corners_at(t_us).into_iter().map(|(i, x, y)| (i, [x, y])).collect(),
                }
            })
            .collect();
        GroundTruth {
            config: self.config.clone(),
            texture_size: [self.texture.width, self.texture.height],
            image_scale: self.image_scale,
            trajectory: self.trajectory.clone(),
            corners_texture: self.texture.corners.clone(),
            samples,
        }
    }
}

/// The exact geometry of a simulated recording, as `eventpoint simulate` saves it (JSON).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GroundTruth {
    /// The scene's configuration (rebuilds the scene exactly).
    pub config: SceneConfig,
    /// Texture width and height, pixels.
    pub texture_size: [usize; 2],
    /// Enlargement of an image texture.
    pub image_scale: f64,
    /// The drawn trajectory (gives `H(t)` at any time through [`Trajectory::homography_at`]).
    pub trajectory: Trajectory,
    /// Corner positions in texture pixels, indexed by corner id.
    pub corners_texture: Vec<[f64; 2]>,
    /// Samples over time.
    pub samples: Vec<GroundTruthSample>,
}

/// Geometry at one instant.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GroundTruthSample {
    /// Time, microseconds.
    pub t_us: i64,
    /// Sensor pixel → texture pixel.
    pub sensor_to_texture: Homography,
    /// Corners on the sensor: (corner id, [x, y]).
    pub corners: Vec<(usize, [f64; 2])>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scene_files_parse_and_bad_keys_are_named() {
        let dir = std::env::temp_dir().join(format!("ep-scene-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.toml");
        std::fs::write(&good, "seed = 4\ntexture = { procedural = \"stripes\" }\n[sensor]\nwidth = 64\nheight = 48\n[motion]\nspeed_px_s = 50.0\n").unwrap();
        let cfg = SceneConfig::from_toml_file(&good).unwrap();
        assert_eq!((cfg.seed, cfg.sensor, cfg.motion.speed_px_s), (4, SensorSize::new(64, 48), 50.0));
        assert_eq!(cfg.texture, TextureSource::Procedural(Procedural::Stripes));
        assert_eq!(cfg.camera, CameraConfig::default());
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "seed = 1\n[camera]\ncontrast = 0.2\n").unwrap();
        let e = SceneConfig::from_toml_file(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("contrast") && e.contains("line 3"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn same_seed_same_events_and_other_seed_other_events() {
        let cfg = SceneConfig::procedural(SensorSize::new(64, 48), Procedural::Shapes, 5);
        let (a, _) = Scene::new(cfg.clone()).unwrap().simulate(20_000);
        let (b, _) = Scene::new(cfg.clone()).unwrap().simulate(20_000);
        assert_eq!(a, b);
        assert!(a.len() > 100, "{} events", a.len());
        assert!(a.t_us.windows(2).all(|w| w[0] <= w[1]), "sorted");
        let (c, _) = Scene::new(SceneConfig { seed: 6, ..cfg }).unwrap().simulate(20_000);
        assert_ne!(a, c);
    }

    #[test]
    fn streaming_in_pieces_gives_exactly_the_events_of_one_go() {
        let scene = Scene::new(SceneConfig::procedural(SensorSize::new(48, 32), Procedural::Checkerboard, 2)).unwrap();
        let (whole, _) = scene.simulate(30_000);
        let mut cam = scene.simulator();
        let mut parts = EventBatch::default();
        for until in [7_000, 10_000, 10_001, 23_456, 30_000] {
            cam.advance(until, &scene.trajectory, &scene.log_texture, &mut parts);
        }
        assert_eq!(whole, parts);
        assert!(*whole.t_us.last().unwrap() < 30_000);
    }

    #[test]
    fn events_appear_where_corners_move() {
        let mut cfg = SceneConfig::procedural(SensorSize::new(160, 120), Procedural::Shapes, 11);
        cfg.camera.noise_rate_hz = 0.0;
        let scene = Scene::new(cfg).unwrap();
        let (ev, stats) = scene.simulate(30_000);
        assert_eq!(stats.noise_events, 0);
        let corners = scene.corners_at(15_000);
        assert!(!corners.is_empty());
        // Most corners have an event within 2 px during the middle 10 ms.
        let range = ev.window(10_000, 20_000);
        let near = corners
            .iter()
            .filter(|(_, cx, cy)| {
                range.clone().any(|i| (ev.x[i] as f64 - cx).abs() <= 2.0 && (ev.y[i] as f64 - cy).abs() <= 2.0)
            })
            .count();
        assert!(near * 10 >= corners.len() * 8, "{near} of {} corners saw events", corners.len());
    }
}
