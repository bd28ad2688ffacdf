//! Training samples from the simulator, the teacher-free bootstrap of Stage 0: Tencode
//! triplets (Sec. 3.2) of "synthetic shapes" scenes whose corners are known exactly,
//! with 65-channel cell labels in the SuperPoint convention.
//!
//! Each sample is its own small scene (a sensor of the crop's size, a random motion and
//! noise level drawn from the configured ranges), simulated just long enough for its
//! windows. A frame's labels are the corners at its window's end, where Tencode's newest
//! events are (the convention of the evaluation's ground truth too). Corner ids are the
//! same across the three frames, which gives the descriptor stage its correspondences.
//!
//! Beside the triplet, each sample holds a *partner* frame: a short window a random gap
//! later, so the descriptor stage also learns to match across motion (the evaluation's
//! task). Exact homographies tie every frame to F_l.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, OnceLock};

use serde::{Deserialize, Serialize};

use crate::encode::triplet::{self, TripletSpec};
use crate::encode::{GrayFrame, NetworkInput, Window};
use crate::events::SensorSize;
use crate::geometry::Homography;
use crate::rng::Rng;
use crate::sim::{CameraConfig, MotionConfig, Procedural, Scene, SceneConfig, SimError, Texture, TextureSource};

/// The label of a cell without a keypoint (the dustbin channel).
pub const DUSTBIN: u8 = 64;

/// What samples look like; ranges are drawn uniformly per sample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SampleConfig {
    /// Frame size (multiples of 8).
    pub crop: SensorSize,
    /// Δt_h range, microseconds (the paper: 35–50 ms).
    pub dt_high_us: (i64, i64),
    /// Δt_m range, microseconds (the paper: 20–35 ms).
    pub dt_mid_us: (i64, i64),
    /// Δt_l, microseconds (the paper: 20 ms).
    pub dt_low_us: i64,
    /// Range of the partner frame's delay after the triplet, microseconds.
    pub partner_gap_us: (i64, i64),
    /// Range of the partner frame's window, microseconds (shorter than Δt_l prepares the
    /// net for the evaluation's 10 ms frames).
    pub partner_window_us: (i64, i64),
    /// Peak image speed range, pixels per second.
    pub speed_px_s: (f64, f64),
    /// Rotation amplitude range, degrees.
    pub rotation_deg: (f64, f64),
    /// Zoom amplitude range.
    pub zoom: (f64, f64),
    /// Perspective amplitude range.
    pub perspective: (f64, f64),
    /// Background-activity noise range, events per pixel per second.
    pub noise_rate_hz: (f64, f64),
    /// Procedural textures to draw from.
    pub textures: Vec<Procedural>,
    /// Photographs (PNG files) to draw from besides: together they count as one more
    /// texture, drawn as often as each procedural one; a sample sees a random crop of one
    /// at a random magnification. No one drew their corners, so with exact labels their
    /// samples train the descriptor only, unless `photo_corners` is on.
    pub photos: Vec<PathBuf>,
    /// Whether photographs get detector labels too: their strong corners (Shi–Tomasi on
    /// the photo itself, [`Texture::strong_corners`]), carried into every frame by the
    /// simulator's exact homographies like the drawn corners of synthetic shapes.
    pub photo_corners: bool,
    /// What the frames are encoded as (Tencode gray; the other inputs for the paper's
    /// Table 2 ablation). The exported model's metadata names it.
    pub representation: NetworkInput,
}

impl Default for SampleConfig {
    /// The CPU preset of Stage 0: 160×120 crops of shapes scenes.
    fn default() -> Self {
        Self {
            crop: SensorSize::new(160, 120),
            dt_high_us: (35_000, 50_000),
            dt_mid_us: (20_000, 35_000),
            dt_low_us: 20_000,
            partner_gap_us: (10_000, 100_000),
            partner_window_us: (20_000, 20_000),
            speed_px_s: (50.0, 400.0),
            rotation_deg: (0.0, 20.0),
            zoom: (0.0, 0.2),
            perspective: (0.0, 0.15),
            noise_rate_hz: (0.0, 1.0),
            textures: vec![Procedural::Shapes],
            photos: Vec::new(),
            photo_corners: false,
            representation: NetworkInput::TencodeGray,
        }
    }
}

/// Frames of a [`Sample`], in order.
pub const FRAMES: usize = 4;
/// Index of F_l, the frame every other frame's homography maps to.
pub const LOW: usize = 2;
/// Index of the partner frame.
pub const PARTNER: usize = 3;

/// One training sample.
#[derive(Clone, Debug, PartialEq)]
pub struct Sample {
    /// F_h, F_m, F_l (as [`SampleConfig::representation`]) and the partner frame (a window like F_l's, later).
    pub frames: [GrayFrame; FRAMES],
    /// Per frame: corners at its window's end, as (corner id, x, y) inside the crop.
    pub corners: [Vec<(usize, f32, f32)>; FRAMES],
    /// Per frame: one label per cell, row-major over (H/8, W/8): the corner's position in
    /// its cell (0..63, row-major) or [`DUSTBIN`].
    pub labels: [Vec<u8>; FRAMES],
    /// Per frame: the exact homography from its pixels to F_l's pixels.
    pub to_low: [Homography; FRAMES],
    /// The partner's delay after the triplet, microseconds.
    pub partner_gap_us: i64,
    /// The triplet's base time, microseconds.
    pub t_base_us: i64,
    /// The window lengths used.
    pub spec: TripletSpec,
    /// Whether `corners` and `labels` hold every corner of the scene (a texture with
    /// exactly known corners, or a photograph with `photo_corners`); false for other
    /// photographs and textures without corners, whose labels are all [`DUSTBIN`] and
    /// must not train the detector.
    pub corners_known: bool,
}

impl SampleConfig {
    /// Checks the settings, naming the bad one.
    pub fn validate(&self) -> Result<(), String> {
        if !self.crop.width.is_multiple_of(8)
            || !self.crop.height.is_multiple_of(8)
            || self.crop.width < 16
            || self.crop.height < 16
        {
            return Err(format!("crop {} must be at least 16x16 and a multiple of 8", self.crop));
        }
        let ordered = |(a, b): (f64, f64)| a.is_finite() && b.is_finite() && a <= b && a >= 0.0;
        for (name, r) in [
            ("speed_px_s", self.speed_px_s),
            ("rotation_deg", self.rotation_deg),
            ("zoom", self.zoom),
            ("perspective", self.perspective),
            ("noise_rate_hz", self.noise_rate_hz),
        ] {
            if !ordered(r) {
                return Err(format!("{name} = {r:?} must be an ordered pair of non-negative numbers"));
            }
        }
        let (h, m, l) = (self.dt_high_us, self.dt_mid_us, self.dt_low_us);
        if !(l > 0 && m.0 <= m.1 && m.1 > l && h.0 <= h.1 && h.1 > m.1) {
            return Err(format!(
                "window ranges must allow high {h:?} > mid {m:?} > low {l} > 0 (ranges may touch, as the paper's do)"
            ));
        }
        if !(self.partner_gap_us.0 >= 0 && self.partner_gap_us.0 <= self.partner_gap_us.1) {
            return Err(format!("partner_gap_us = {:?} must be an ordered pair >= 0", self.partner_gap_us));
        }
        if !(self.partner_window_us.0 > 0 && self.partner_window_us.0 <= self.partner_window_us.1) {
            return Err(format!("partner_window_us = {:?} must be an ordered pair > 0", self.partner_window_us));
        }
        if self.textures.is_empty() && self.photos.is_empty() {
            return Err("textures and photos are both empty: name at least one texture".into());
        }
        Ok(())
    }

    /// The sample of `seed` (deterministic).
    pub fn sample(&self, seed: u64) -> Result<Sample, SimError> {
        self.validate().map_err(SimError::Config)?;
        let mut rng = Rng::new(seed);
        let mut draw = |(lo, hi): (f64, f64)| rng.range(lo, hi.max(lo + f64::EPSILON));
        let motion = MotionConfig {
            speed_px_s: draw(self.speed_px_s),
            rotation_deg: draw(self.rotation_deg),
            zoom: draw(self.zoom),
            perspective: draw(self.perspective),
            ..MotionConfig::default()
        };
        let camera = CameraConfig { noise_rate_hz: draw(self.noise_rate_hz), ..CameraConfig::default() };
        let range = |(lo, hi): (i64, i64), rng: &mut Rng| lo + rng.below((hi - lo + 1) as u64) as i64;
        // Touching ranges (the paper's 20–35 and 35–50 ms) are drawn so that the order is strict.
        let mid_us = range((self.dt_mid_us.0.max(self.dt_low_us + 1), self.dt_mid_us.1), &mut rng);
        let high_us = range((self.dt_high_us.0.max(mid_us + 1), self.dt_high_us.1), &mut rng);
        let spec = TripletSpec { high_us, mid_us, low_us: self.dt_low_us };
        let kinds = self.textures.len() + usize::from(!self.photos.is_empty());
        let kind = rng.below(kinds as u64) as usize;
        let scene_config =
            |texture, seed| SceneConfig { sensor: self.crop, texture, motion, camera, seed, t_start_us: 0 };
        let (scene, corners_known) = match self.textures.get(kind) {
            Some(&texture) => {
                let scene = Scene::new(scene_config(TextureSource::Procedural(texture), rng.next_u64()))?;
                (scene, texture.corners_known())
            }
            None => {
                let path = &self.photos[rng.below(self.photos.len() as u64) as usize];
                let config = scene_config(TextureSource::Image(path.clone()), rng.next_u64());
                let (w, h) = Scene::texture_size(&config);
                let photo = load_photo(path)?;
                // 1 to 2 sensor pixels per photo pixel; the evaluation enlarges its photos
                // to fit the view, about 1.5x.
                let scale = rng.range(PHOTO_SCALE.0, PHOTO_SCALE.1) as f32;
                let free = |size: usize, need: usize| (size as f32 - 1.0 - scale * (need as f32 - 1.0)).max(0.0);
                let origin = [
                    rng.range(0.0, free(photo.width, w) as f64 + f64::EPSILON) as f32,
                    rng.range(0.0, free(photo.height, h) as f64 + f64::EPSILON) as f32,
                ];
                let view = if self.photo_corners {
                    photo.view_with_corners(origin, scale, w, h)
                } else {
                    photo.view(origin, scale, w, h)
                };
                (Scene::with_texture(config, view, 1.0 / scale as f64)?, self.photo_corners)
            }
        };
        // Simulate some time before the longest window so pixels have settled.
        let t_base_us = spec.high_us / 2 + 20_000 + rng.below(20_000) as i64;
        let partner_gap_us = range(self.partner_gap_us, &mut rng);
        let [wh, wm, wl] = spec.windows(t_base_us);
        let wp = Window::centred_on(t_base_us + partner_gap_us, range(self.partner_window_us, &mut rng));
        let windows = [wh, wm, wl, wp];
        let end_us = windows.iter().map(|w| w.t1_us).max().unwrap_or(0);
        let (events, _) = scene.simulate(end_us + 1);
        let input = self.representation;
        let [fh, fm, fl] = triplet::encode(&events, t_base_us, &spec, input, self.crop);
        let fp = input.encode(&events, events.window(wp.t0_us, wp.t1_us), wp, self.crop);
        let corners = windows.map(|w| {
            scene.corners_at(w.t1_us).into_iter().map(|(id, x, y)| (id, x as f32, y as f32)).collect::<Vec<_>>()
        });
        let labels = std::array::from_fn(|k| cell_labels(&corners[k], self.crop, &mut rng.fork(k as u64)));
        let to_low = windows.map(|w| scene.sensor_homography(w.t1_us, wl.t1_us).unwrap_or(Homography::IDENTITY));
        Ok(Sample { frames: [fh, fm, fl, fp], corners, labels, to_low, partner_gap_us, t_base_us, spec, corners_known })
    }

    /// Reads every photograph, so that a missing or unreadable one is reported before
    /// training starts rather than at the first sample that draws it.
    pub fn check_photos(&self) -> Result<(), SimError> {
        self.photos.iter().try_for_each(|path| load_photo(path).map(drop))
    }
}

/// Photo texture pixels per sensor pixel, drawn per sample.
const PHOTO_SCALE: (f64, f64) = (0.5, 1.0);

/// A photograph's strong corners: at least this share of its strongest corner response
/// (Shi–Tomasi, which grows with the square of the contrast) ...
const PHOTO_CORNER_THRESHOLD: f32 = 0.1;
/// ... and at least this far apart, photo pixels (1–2 sensor pixels each).
const PHOTO_CORNER_DISTANCE_PX: usize = 4;

/// The photograph at `path` as a gray texture with its strong corners, read once per
/// process (every sample that draws it shares it).
fn load_photo(path: &Path) -> Result<Arc<Texture>, SimError> {
    static PHOTOS: OnceLock<Mutex<HashMap<PathBuf, Arc<Texture>>>> = OnceLock::new();
    let cache = PHOTOS.get_or_init(Default::default);
    if let Some(photo) = cache.lock().unwrap_or_else(|e| e.into_inner()).get(path) {
        return Ok(photo.clone());
    }
    let (mut photo, _) =
        Texture::from_image(path, 1, 1).map_err(|source| SimError::Texture { path: path.to_path_buf(), source })?;
    photo.corners = photo.strong_corners(PHOTO_CORNER_THRESHOLD, PHOTO_CORNER_DISTANCE_PX);
    let photo = Arc::new(photo);
    cache.lock().unwrap_or_else(|e| e.into_inner()).insert(path.to_path_buf(), photo.clone());
    Ok(photo)
}

/// Cell labels from points: each point is rounded to its pixel; a cell holding several
/// keeps one chosen at random (as SuperPoint's labels do); empty cells get [`DUSTBIN`].
pub fn cell_labels(points: &[(usize, f32, f32)], size: SensorSize, rng: &mut Rng) -> Vec<u8> {
    let (wc, hc) = (size.width as usize / 8, size.height as usize / 8);
    let mut labels = vec![DUSTBIN; wc * hc];
    let mut seen = vec![0u32; wc * hc];
    for &(_, x, y) in points {
        let (px, py) = (x.round(), y.round());
        if px < 0.0 || py < 0.0 || px >= (wc * 8) as f32 || py >= (hc * 8) as f32 {
            continue;
        }
        let (px, py) = (px as usize, py as usize);
        let cell = (py / 8) * wc + px / 8;
        seen[cell] += 1;
        // Reservoir sampling keeps each of a cell's points with equal probability.
        if rng.below(seen[cell] as u64) == 0 {
            labels[cell] = ((py % 8) * 8 + px % 8) as u8;
        }
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_place_points_in_their_cells() {
        let size = SensorSize::new(32, 16);
        let pts = [(0, 9.2, 3.6), (1, 31.4, 15.4), (2, -3.0, 4.0)];
        let l = cell_labels(&pts, size, &mut Rng::new(1));
        assert_eq!(l.len(), 8);
        assert_eq!(l[1], (4 * 8 + 1) as u8, "(9, 4) is cell (0, 1), position (4, 1)");
        assert_eq!(l[7], (7 * 8 + 7) as u8, "(31, 15) is the last cell's last pixel");
        assert_eq!(l.iter().filter(|&&v| v == DUSTBIN).count(), 6);
    }

    /// The partner's corners map onto F_l's through its homography (some are in both).
    fn assert_partner_corners_map_onto_low(a: &Sample) {
        let low: std::collections::BTreeMap<_, _> = a.corners[LOW].iter().map(|c| (c.0, (c.1, c.2))).collect();
        let mut checked = 0;
        for &(id, x, y) in &a.corners[PARTNER] {
            if let Some(&(lx, ly)) = low.get(&id) {
                let (px, py) = a.to_low[PARTNER].apply(x as f64, y as f64).unwrap();
                assert!((px - lx as f64).abs() < 1e-3 && (py - ly as f64).abs() < 1e-3);
                checked += 1;
            }
        }
        assert!(checked > 0);
    }

    #[test]
    fn samples_are_deterministic_triplets_with_labelled_corners() {
        let config = SampleConfig::default();
        let a = config.sample(11).unwrap();
        assert_eq!(a, config.sample(11).unwrap());
        assert_ne!(a.frames, config.sample(12).unwrap().frames);
        assert!(a.spec.high_us > a.spec.mid_us && a.spec.mid_us > a.spec.low_us);
        for k in 0..FRAMES {
            assert_eq!((a.frames[k].width, a.frames[k].height), (160, 120));
            assert!(a.frames[k].data.iter().filter(|&&v| v > 0.0).count() > 200, "frame {k} has events");
            assert!(!a.corners[k].is_empty());
            assert_eq!(a.labels[k].len(), 20 * 15);
            assert!(a.labels[k].iter().any(|&l| l != DUSTBIN));
        }
        // The same corner id appears in every frame: correspondences across resolutions.
        let ids = |k: usize| a.corners[k].iter().map(|c| c.0).collect::<std::collections::BTreeSet<_>>();
        assert!(ids(0).intersection(&ids(2)).count() * 2 >= ids(2).len());
        assert_partner_corners_map_onto_low(&a);
        let bad = SampleConfig { dt_mid_us: (10_000, 15_000), ..SampleConfig::default() };
        assert!(bad.validate().unwrap_err().contains("high"));
    }

    #[test]
    fn photo_samples_have_events_but_no_labels() {
        let dir = tempfile::tempdir().unwrap();
        let photo = dir.path().join("photo.png");
        crate::sim::procedural::generate(Procedural::Blobs, 300, 200, &mut Rng::new(5)).save_png(&photo).unwrap();
        let config = SampleConfig { textures: vec![], photos: vec![photo.clone()], ..SampleConfig::default() };
        config.validate().unwrap();
        config.check_photos().unwrap();
        let a = config.sample(3).unwrap();
        assert_eq!(a, config.sample(3).unwrap(), "deterministic");
        assert!(!a.corners_known);
        assert_ne!(a.frames, config.sample(4).unwrap().frames, "another crop, magnification and motion");
        for k in 0..FRAMES {
            assert!(a.frames[k].data.iter().filter(|&&v| v > 0.0).count() > 200, "frame {k} has events");
            assert!(a.labels[k].iter().all(|&l| l == DUSTBIN));
        }
        // Shapes and the photo alternate: each counts as one texture.
        let mixed = SampleConfig { textures: vec![Procedural::Shapes], ..config };
        let known: Vec<bool> = (0..40).map(|seed| mixed.sample(seed).unwrap().corners_known).collect();
        let shapes = known.iter().filter(|&&k| k).count();
        assert!((10..=30).contains(&shapes), "{shapes} of 40 shapes samples");
    }

    #[test]
    fn photo_corners_label_photographs_where_the_homography_carries_them() {
        let dir = tempfile::tempdir().unwrap();
        let photo = dir.path().join("polygons.png");
        crate::sim::procedural::generate(Procedural::Polygons, 320, 240, &mut Rng::new(5)).save_png(&photo).unwrap();
        let config =
            SampleConfig { textures: vec![], photos: vec![photo], photo_corners: true, ..SampleConfig::default() };
        let a = config.sample(3).unwrap();
        assert!(a.corners_known);
        for k in 0..FRAMES {
            assert!(a.labels[k].iter().any(|&l| l != DUSTBIN), "frame {k} has labels");
        }
        assert_partner_corners_map_onto_low(&a);
        // Off, the same photograph trains the descriptor only.
        let off = SampleConfig { photo_corners: false, ..config }.sample(3).unwrap();
        assert!(!off.corners_known && off.corners.iter().all(|c| c.is_empty()));
        assert_eq!(off.frames, a.frames, "the same scene either way");
    }

    #[test]
    fn a_missing_photo_is_named() {
        let missing = PathBuf::from("/nonexistent/photo.png");
        let config = SampleConfig { photos: vec![missing], ..SampleConfig::default() };
        let err = config.check_photos().unwrap_err().to_string();
        assert!(err.contains("/nonexistent/photo.png"), "{err}");
        let empty = SampleConfig { textures: vec![], ..SampleConfig::default() };
        assert!(empty.validate().unwrap_err().contains("textures and photos"));
    }
}
