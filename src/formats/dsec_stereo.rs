//! A DSEC stereo sequence folder, as DSEC distributes it (its train events, disparity
//! and calibration archives unpacked into one folder per sequence):
//!
//! ```text
//! <sequence>/
//!   events/left/events.h5     events/left/rectify_map.h5
//!   events/right/events.h5    events/right/rectify_map.h5
//!   calibration/cam_to_cam.yaml
//!   disparity/event/000000.png ...   disparity/timestamps.txt
//! ```
//!
//! `rectify_map.h5` holds `rectify_map`, float32 of shape (height, width, 2): for each
//! raw (distorted) pixel of that camera, its (x, y) in the rectified frame. Disparity
//! maps are uint16 PNGs in the rectified left event camera's frame (`camRect0`),
//! disparity = value / 256, 0 = no ground truth; `timestamps.txt` gives each map's time
//! in µs on the events' clock (`t_offset` + `t`), one a line, in the maps' file order.
//! `cam_to_cam.yaml` gives `intrinsics.camRect0` (`camera_matrix` [fx, fy, cx, cy],
//! `resolution` [width, height]) and `disparity_to_depth.cams_03` (the 4×4 Q matrix of
//! the left–right event pair, whose baseline is 1 / |Q\[3\]\[2\]|).
//!
//! [`StereoSequence::open`] reads one; [`StereoSequenceWriter`] writes one (our
//! simulator's fixture, `eventpoint simulate --stereo`).

use std::path::{Path, PathBuf};

use hdf5_metno as hdf5;

use super::dsec::{DsecEvents, write_events_h5};
use super::{ReadError, WriteError};
use crate::events::{EventBatch, SensorSize};

/// A stereo sequence's files, checked on opening.
pub struct StereoSequence {
    /// The sequence folder.
    pub dir: PathBuf,
    /// The left event camera (the disparity maps' reference view).
    pub left: StereoCamera,
    /// The right event camera.
    pub right: StereoCamera,
    /// The rectified geometry.
    pub calibration: Calibration,
    /// The ground-truth disparity maps, in time order.
    pub disparities: Vec<DisparityFile>,
}

/// One camera of the pair: its events and where its pixels lie once rectified.
pub struct StereoCamera {
    /// `events.h5`.
    pub events: DsecEvents,
    /// `rectify_map.h5`.
    pub rectify: RectifyMap,
}

/// `cam_to_cam.yaml`'s rectified left event camera.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Calibration {
    /// The rectified frame's size (every map and image of the sequence has it).
    pub sensor: SensorSize,
    /// Focal length, pixels.
    pub focal_px: f64,
    /// Principal point, pixels.
    pub centre_px: [f64; 2],
    /// Distance between the event cameras, metres (from Q), where given.
    pub baseline_m: Option<f64>,
}

/// One ground-truth disparity map: its time and file.
#[derive(Clone, Debug, PartialEq)]
pub struct DisparityFile {
    /// The map's number (its file name).
    pub index: u32,
    /// Its time, µs on the events' clock.
    pub t_us: i64,
    /// The PNG.
    pub path: PathBuf,
}

/// A camera's raw pixel → rectified position.
#[derive(Clone, Debug, PartialEq)]
pub struct RectifyMap {
    /// The raw frame's size.
    pub sensor: SensorSize,
    /// Row by row, (x, y) in the rectified frame.
    pub xy: Vec<[f32; 2]>,
}

/// A disparity map: pixel (x, y) of the left view lies at (x − d, y) in the right one.
#[derive(Clone, Debug, PartialEq)]
pub struct DisparityMap {
    /// Its size.
    pub sensor: SensorSize,
    /// Row by row, DSEC's uint16 (disparity × 256; 0 = unknown).
    pub raw: Vec<u16>,
}

/// Why a stereo sequence could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum StereoError {
    /// A file of the layout is not there.
    #[error("{path}: missing ({what})")]
    Missing {
        /// The file that should be there.
        path: PathBuf,
        /// What it holds.
        what: String,
    },
    /// A file is there but wrong.
    #[error("{path}: {what}")]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong, with the line or dataset.
        what: String,
    },
    /// An events file could not be read.
    #[error(transparent)]
    Events(#[from] ReadError),
    /// An events file could not be written.
    #[error(transparent)]
    Write(#[from] WriteError),
}

fn invalid(path: &Path, what: impl Into<String>) -> StereoError {
    StereoError::Invalid { path: path.to_path_buf(), what: what.into() }
}

fn require(path: PathBuf, what: &str) -> Result<PathBuf, StereoError> {
    if path.is_file() { Ok(path) } else { Err(StereoError::Missing { path, what: what.into() }) }
}

impl StereoSequence {
    /// Opens the sequence in `dir`; an error names the first missing or bad file.
    pub fn open(dir: &Path) -> Result<Self, StereoError> {
        let calibration = Calibration::read(&require(
            dir.join("calibration/cam_to_cam.yaml"),
            "the calibration, cam_to_cam.yaml of DSEC's calibration archive",
        )?)?;
        let camera = |side: &str| -> Result<StereoCamera, StereoError> {
            let events = require(dir.join(format!("events/{side}/events.h5")), &format!("the {side} camera's events"))?;
            let map = require(
                dir.join(format!("events/{side}/rectify_map.h5")),
                &format!("the {side} camera's rectification map"),
            )?;
            let rectify = RectifyMap::read(&map)?;
            if rectify.sensor != calibration.sensor {
                return Err(invalid(
                    &map,
                    format!("a {} map for a {} calibration", rectify.sensor, calibration.sensor),
                ));
            }
            Ok(StereoCamera { events: DsecEvents::open(&events)?, rectify })
        };
        let (left, right) = (camera("left")?, camera("right")?);
        let disparities = read_disparity_index(dir)?;
        Ok(Self { dir: dir.to_path_buf(), left, right, calibration, disparities })
    }

    /// The disparity map of `file`, checked to be 16-bit and of the calibration's size.
    pub fn disparity(&self, file: &DisparityFile) -> Result<DisparityMap, StereoError> {
        DisparityMap::read(&file.path, self.calibration.sensor)
    }
}

/// `disparity/timestamps.txt` and the PNGs of `disparity/event/`, paired in file order.
fn read_disparity_index(dir: &Path) -> Result<Vec<DisparityFile>, StereoError> {
    let stamps = require(dir.join("disparity/timestamps.txt"), "the disparity maps' times")?;
    let text = std::fs::read_to_string(&stamps).map_err(|e| invalid(&stamps, e.to_string()))?;
    let mut times = Vec::new();
    for (k, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let t = line.trim().parse::<i64>().map_err(|_| {
            invalid(&stamps, format!("line {}: `{}` is not a time in microseconds", k + 1, line.trim()))
        })?;
        if times.last().is_some_and(|&last| t <= last) {
            return Err(invalid(&stamps, format!("line {}: time {t} does not increase", k + 1)));
        }
        times.push(t);
    }
    let maps_dir = dir.join("disparity/event");
    let listing = std::fs::read_dir(&maps_dir)
        .map_err(|_| StereoError::Missing { path: maps_dir.clone(), what: "the disparity maps (NNNNNN.png)".into() })?;
    let mut maps: Vec<(u32, PathBuf)> = Vec::new();
    for entry in listing {
        let path = entry.map_err(|e| invalid(&maps_dir, e.to_string()))?.path();
        if path.extension().is_some_and(|e| e == "png") {
            let index = path.file_stem().and_then(|s| s.to_str()).and_then(|s| s.parse::<u32>().ok());
            let index = index.ok_or_else(|| invalid(&path, "a disparity map's name is its number, e.g. 000042.png"))?;
            maps.push((index, path));
        }
    }
    maps.sort();
    if maps.len() != times.len() {
        return Err(invalid(
            &stamps,
            format!("{} times for {} disparity maps in {}", times.len(), maps.len(), maps_dir.display()),
        ));
    }
    Ok(maps.into_iter().zip(times).map(|((index, path), t_us)| DisparityFile { index, t_us, path }).collect())
}

impl Calibration {
    /// Reads the rectified left event camera from `cam_to_cam.yaml`.
    pub fn read(path: &Path) -> Result<Self, StereoError> {
        let text = std::fs::read_to_string(path).map_err(|e| invalid(path, e.to_string()))?;
        let yaml: serde_yaml_ng::Value = serde_yaml_ng::from_str(&text).map_err(|e| invalid(path, e.to_string()))?;
        let numbers = |keys: &[&str]| -> Result<Vec<f64>, StereoError> {
            let mut v = &yaml;
            for k in keys {
                v = v.get(k).ok_or_else(|| invalid(path, format!("no `{}`", keys.join("."))))?;
            }
            let flat: Vec<f64> = match v.as_sequence() {
                Some(rows) => rows
                    .iter()
                    .flat_map(|r| r.as_sequence().cloned().unwrap_or_else(|| vec![r.clone()]))
                    .filter_map(|x| x.as_f64())
                    .collect(),
                None => Vec::new(),
            };
            Ok(flat)
        };
        let k = numbers(&["intrinsics", "camRect0", "camera_matrix"])?;
        let size = numbers(&["intrinsics", "camRect0", "resolution"])?;
        let (&[fx, _fy, cx, cy], &[w, h]) = (k.as_slice(), size.as_slice()) else {
            return Err(invalid(
                path,
                "`intrinsics.camRect0` needs camera_matrix [fx, fy, cx, cy] and resolution [width, height]",
            ));
        };
        if !(w >= 8.0 && h >= 8.0 && w <= 4096.0 && h <= 4096.0 && fx > 0.0) {
            return Err(invalid(path, format!("`intrinsics.camRect0`: resolution {w}x{h}, fx {fx}")));
        }
        let q = numbers(&["disparity_to_depth", "cams_03"]).unwrap_or_default();
        let baseline_m = (q.len() == 16 && q[14] != 0.0).then(|| 1.0 / q[14].abs());
        Ok(Self { sensor: SensorSize::new(w as u16, h as u16), focal_px: fx, centre_px: [cx, cy], baseline_m })
    }
}

impl RectifyMap {
    /// The identity map of a camera that needs no rectification.
    pub fn identity(sensor: SensorSize) -> Self {
        let xy = (0..sensor.height).flat_map(|y| (0..sensor.width).map(move |x| [x as f32, y as f32])).collect();
        Self { sensor, xy }
    }

    /// Reads `rectify_map` of `path`.
    pub fn read(path: &Path) -> Result<Self, StereoError> {
        let file = hdf5::File::open(path).map_err(|e| invalid(path, format!("not a readable HDF5 file: {e}")))?;
        let map = file.dataset("rectify_map").map_err(|e| invalid(path, format!("no dataset `rectify_map`: {e}")))?;
        let shape = map.shape();
        let &[h, w, 2] = shape.as_slice() else {
            return Err(invalid(path, format!("`rectify_map` has shape {shape:?}, not (height, width, 2)")));
        };
        if !(8..=4096).contains(&w) || !(8..=4096).contains(&h) {
            return Err(invalid(path, format!("`rectify_map` of {w}x{h} pixels")));
        }
        let flat = map.read_raw::<f32>().map_err(|e| invalid(path, format!("`rectify_map`: {e}")))?;
        let xy = flat.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        Ok(Self { sensor: SensorSize::new(w as u16, h as u16), xy })
    }

    /// Writes it as `rectify_map` of a new `path`.
    pub fn write(&self, path: &Path) -> Result<(), StereoError> {
        let bad = |e: hdf5::Error| invalid(path, e.to_string());
        let (w, h) = (self.sensor.width as usize, self.sensor.height as usize);
        let flat: Vec<f32> = self.xy.iter().flatten().copied().collect();
        let array = ndarray::Array3::from_shape_vec((h, w, 2), flat).map_err(|e| invalid(path, e.to_string()))?;
        let file = hdf5::File::create(path).map_err(bad)?;
        file.new_dataset_builder().with_data(&array).create("rectify_map").map_err(bad)?;
        Ok(())
    }

    /// `events` of the raw frame at their rectified pixels (rounded); events that land
    /// outside the rectified frame are left out and their number returned.
    pub fn rectify(&self, events: &EventBatch, rectified: SensorSize) -> (EventBatch, u64) {
        let mut out = EventBatch::with_capacity(events.len());
        let mut outside = 0;
        for i in 0..events.len() {
            let (x, y) = (events.x[i], events.y[i]);
            let [rx, ry] = if self.sensor.contains(x, y) {
                self.xy[y as usize * self.sensor.width as usize + x as usize]
            } else {
                [-1.0, -1.0]
            };
            let (rx, ry) = (rx.round(), ry.round());
            if rx >= 0.0 && ry >= 0.0 && rectified.contains(rx as u16, ry as u16) && rx < 65535.0 && ry < 65535.0 {
                out.push_raw(events.t_us[i], rx as u16, ry as u16, events.p[i] == 1);
            } else {
                outside += 1;
            }
        }
        (out, outside)
    }
}

impl DisparityMap {
    /// Reads a DSEC disparity PNG that should be of `sensor` size.
    pub fn read(path: &Path, sensor: SensorSize) -> Result<Self, StereoError> {
        let image = image::open(path).map_err(|e| invalid(path, format!("not a readable PNG: {e}")))?;
        let image::DynamicImage::ImageLuma16(gray) = image else {
            return Err(invalid(path, format!("a disparity map is a 16-bit gray PNG, this is {:?}", image.color())));
        };
        let size = SensorSize::new(gray.width().min(65535) as u16, gray.height().min(65535) as u16);
        if size != sensor || gray.width() > 65535 {
            return Err(invalid(
                path,
                format!("a {}x{} disparity map for a {sensor} camera", gray.width(), gray.height()),
            ));
        }
        Ok(Self { sensor, raw: gray.into_raw() })
    }

    /// Writes it as a 16-bit gray PNG.
    pub fn write(&self, path: &Path) -> Result<(), StereoError> {
        let image = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(
            self.sensor.width as u32,
            self.sensor.height as u32,
            self.raw.clone(),
        )
        .ok_or_else(|| invalid(path, "disparity values do not fill the map"))?;
        image.save(path).map_err(|e| invalid(path, e.to_string()))
    }

    /// Disparity at pixel (x, y), pixels; `None` where unknown or outside.
    pub fn at(&self, x: i64, y: i64) -> Option<f64> {
        let (w, h) = (self.sensor.width as i64, self.sensor.height as i64);
        if x < 0 || y < 0 || x >= w || y >= h {
            return None;
        }
        let v = self.raw[(y * w + x) as usize];
        (v > 0).then(|| v as f64 / 256.0)
    }
}

/// Writes a sequence folder in DSEC's layout (see the module's documentation).
pub struct StereoSequenceWriter {
    dir: PathBuf,
}

impl StereoSequenceWriter {
    /// Creates the folders under `dir`.
    pub fn create(dir: &Path) -> Result<Self, StereoError> {
        for sub in ["events/left", "events/right", "calibration", "disparity/event"] {
            let path = dir.join(sub);
            std::fs::create_dir_all(&path).map_err(|e| invalid(&path, e.to_string()))?;
        }
        Ok(Self { dir: dir.to_path_buf() })
    }

    /// One camera's events (sorted) and rectification map.
    pub fn camera(
        &self,
        side: &str,
        events: &EventBatch,
        t_offset_us: i64,
        map: &RectifyMap,
    ) -> Result<(), StereoError> {
        write_events_h5(&self.dir.join(format!("events/{side}/events.h5")), events, t_offset_us)?;
        map.write(&self.dir.join(format!("events/{side}/rectify_map.h5")))
    }

    /// `cam_to_cam.yaml`: the raw cameras (`cam0` left, `cam3` right with radial
    /// distortion `right_k1`), the rectified ones, their extrinsics and the pair's Q
    /// matrix, in DSEC's keys.
    pub fn calibration(&self, calibration: &Calibration, right_k1: f64) -> Result<(), StereoError> {
        let [cx, cy] = calibration.centre_px;
        let (f, (w, h)) = (calibration.focal_px, (calibration.sensor.width, calibration.sensor.height));
        let b = calibration.baseline_m.unwrap_or(1.0);
        let camera = |distortion: [f64; 4]| {
            format!(
                "    camera_model: pinhole\n    camera_matrix: [{f:?}, {f:?}, {cx:?}, {cy:?}]\n    distortion_model: radtan\n    distortion_coeffs: {distortion:?}\n    resolution: [{w}, {h}]\n"
            )
        };
        let rectified = format!(
            "    camera_model: pinhole\n    camera_matrix: [{f:?}, {f:?}, {cx:?}, {cy:?}]\n    resolution: [{w}, {h}]\n"
        );
        let text = format!(
            "# Written by eventpoint (simulated stereo rig); DSEC's cam_to_cam.yaml layout.\nintrinsics:\n  cam0:\n{}  cam3:\n{}  camRect0:\n{rectified}  camRect3:\n{rectified}extrinsics:\n  T_30:\n  - [1.0, 0.0, 0.0, {}]\n  - [0.0, 1.0, 0.0, 0.0]\n  - [0.0, 0.0, 1.0, 0.0]\n  - [0.0, 0.0, 0.0, 1.0]\ndisparity_to_depth:\n  cams_03:\n  - [1.0, 0.0, 0.0, {}]\n  - [0.0, 1.0, 0.0, {}]\n  - [0.0, 0.0, 0.0, {f:?}]\n  - [0.0, 0.0, {}, 0.0]\n",
            camera([0.0; 4]),
            camera([right_k1, 0.0, 0.0, 0.0]),
            -b,
            -cx,
            -cy,
            1.0 / b,
        );
        let path = self.dir.join("calibration/cam_to_cam.yaml");
        std::fs::write(&path, text).map_err(|e| invalid(&path, e.to_string()))
    }

    /// The disparity maps and their times, numbered in order as DSEC numbers them.
    pub fn disparities(&self, maps: &[(u32, i64, DisparityMap)]) -> Result<(), StereoError> {
        let mut stamps = String::new();
        for (index, t_us, map) in maps {
            map.write(&self.dir.join(format!("disparity/event/{index:06}.png")))?;
            stamps += &format!("{t_us}\n");
        }
        let path = self.dir.join("disparity/timestamps.txt");
        std::fs::write(&path, stamps).map_err(|e| invalid(&path, e.to_string()))
    }
}
