//! The classical baselines: ORB, SIFT and ECC through OpenCV (the `opencv-python-headless`
//! wheel, which `scripts/setup` installs), run on the same Tencode frames as EventPoint,
//! and the paper's event-corner detectors ([`super::corners`]) on the same events, their
//! corners described by ORB on the window's time surface. A persistent python3 worker
//! (`cv_features.py`, embedded in the binary) answers one frame (or, for ECC, one frame
//! pair) at a time over pipes, so OpenCV starts once per evaluation.

use std::io::{BufRead, BufReader, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use ndarray::Array2;

use super::EvalFrame;
use super::corners::{self, CornerDetector};
use crate::encode::{GrayFrame, time_surface};
use crate::features::Keypoint;
use crate::features::matching::{Descriptors, FloatDescriptors};
use crate::features::pair::Features;
use crate::geometry::Homography;

const WORKER: &str = include_str!("cv_features.py");

/// A classical method: a detector-descriptor on Tencode frames, an event-corner detector
/// (its corners described by ORB on the time surface), or a dense aligner.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Baseline {
    /// ORB (oriented FAST, rotated BRIEF; binary descriptors, Hamming matching).
    Orb,
    /// SIFT (float descriptors, L2-normalized, matched like EventPoint's).
    Sift,
    /// Dense homography alignment: OpenCV's `findTransformECC` (enhanced correlation
    /// coefficient) coarse to fine over a pyramid of the blurred frames, from the
    /// identity. No keypoints or matches: only its homography is scored.
    Ecc,
    /// evHarris (Vasco et al. 2016): Harris on the binary patch of each event's 25 newest
    /// neighbours of its polarity.
    #[value(name = "evharris")]
    EvHarris,
    /// evFAST (Mueggler et al. 2017): the newest timestamps around each event form a
    /// corner-length arc on two circles.
    #[value(name = "evfast")]
    EvFast,
    /// Arc* (Alzugaray & Chli 2018): evFAST's circles searched from the newest element,
    /// on a surface that skips a pixel's repeated events.
    #[value(name = "arcstar")]
    ArcStar,
    /// luvHarris (Glover et al. 2021): Harris over a threshold ordinal surface, computed
    /// every millisecond and looked up per event.
    #[value(name = "luvharris")]
    LuvHarris,
    /// KLT: OpenCV's pyramidal Lucas–Kanade following the daemon's first-frame keypoints
    /// from Tencode frame to Tencode frame (`eval tracks`'s baseline; it gives tracks, not
    /// homographies).
    Klt,
}

/// Pyramid levels of [`Baseline::Ecc`]: the coarsest is an eighth of the frame, where a
/// 50 ms step at 700 px/s is a few pixels.
pub const ECC_LEVELS: usize = 4;

/// Gaussian blur of the Tencode frames before [`Baseline::Ecc`], pixels: a 10 ms frame
/// is a sparse sample of its edges, and ECC needs a smooth image to descend on.
pub const ECC_BLUR_SIGMA_PX: f64 = 2.0;

impl Baseline {
    /// Lowercase name.
    pub fn name(self) -> &'static str {
        match self {
            Baseline::Orb => "orb",
            Baseline::Sift => "sift",
            Baseline::Ecc => "ecc",
            Baseline::EvHarris => "evharris",
            Baseline::EvFast => "evfast",
            Baseline::ArcStar => "arcstar",
            Baseline::LuvHarris => "luvharris",
            Baseline::Klt => "klt",
        }
    }

    /// The event-corner detector behind it, if it is one.
    pub fn corner_detector(self) -> Option<CornerDetector> {
        match self {
            Baseline::EvHarris => Some(CornerDetector::EvHarris),
            Baseline::EvFast => Some(CornerDetector::EvFast),
            Baseline::ArcStar => Some(CornerDetector::ArcStar),
            Baseline::LuvHarris => Some(CornerDetector::LuvHarris),
            Baseline::Orb | Baseline::Sift | Baseline::Ecc | Baseline::Klt => None,
        }
    }

    /// Whether it aligns frame pairs directly instead of giving features per frame.
    pub fn is_dense(self) -> bool {
        self == Baseline::Ecc
    }

    /// Whether it follows points (tracks) rather than giving a frame pair's homography.
    pub fn is_tracker(self) -> bool {
        self == Baseline::Klt
    }
}

/// Why a baseline could not run.
#[derive(Debug, thiserror::Error)]
pub enum BaselineError {
    /// python3 or OpenCV is missing, or the worker died.
    #[error("OpenCV worker: {0}; install OpenCV with `scripts/setup` (pip install opencv-python-headless)")]
    Worker(String),
    /// The worker refused a frame.
    #[error("OpenCV {method}: {message}")]
    Frame {
        /// The method.
        method: &'static str,
        /// What OpenCV said.
        message: String,
    },
}

/// The running OpenCV worker.
pub struct CvWorker {
    child: Child,
    stdin: ChildStdin,
    stdout: BufReader<ChildStdout>,
}

impl CvWorker {
    /// Starts python3 with the embedded worker; fails at once when OpenCV is missing.
    pub fn start() -> Result<Self, BaselineError> {
        let check = Command::new("python3").args(["-c", "import cv2"]).output();
        match check {
            Ok(o) if o.status.success() => {}
            Ok(o) => {
                return Err(BaselineError::Worker(
                    String::from_utf8_lossy(&o.stderr).trim().lines().last().unwrap_or("").to_string(),
                ));
            }
            Err(e) => return Err(BaselineError::Worker(format!("cannot run python3: {e}"))),
        }
        let mut child = Command::new("python3")
            .args(["-c", WORKER])
            // One thread: BLAS workers spinning beside the timed methods would skew them.
            .env("OPENBLAS_NUM_THREADS", "1")
            .env("OMP_NUM_THREADS", "1")
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| BaselineError::Worker(format!("cannot run python3: {e}")))?;
        let stdin = child.stdin.take().expect("piped");
        let stdout = BufReader::new(child.stdout.take().expect("piped"));
        Ok(Self { child, stdin, stdout })
    }

    /// Sends `request` and `frames` (as 8-bit gray) and reads the reply, which is an
    /// error when it says so.
    fn ask(
        &mut self,
        method: Baseline,
        request: serde_json::Value,
        frames: &[&GrayFrame],
    ) -> Result<serde_json::Value, BaselineError> {
        let died = |e: std::io::Error| BaselineError::Worker(format!("worker pipe: {e}"));
        writeln!(self.stdin, "{request}").map_err(died)?;
        for frame in frames {
            self.stdin.write_all(&frame.to_u8()).map_err(died)?;
        }
        self.stdin.flush().map_err(died)?;
        let mut line = String::new();
        if self.stdout.read_line(&mut line).map_err(died)? == 0 {
            return Err(BaselineError::Worker("the worker exited".into()));
        }
        let reply: serde_json::Value =
            serde_json::from_str(&line).map_err(|e| BaselineError::Worker(format!("bad reply: {e}")))?;
        match reply.get("error") {
            Some(e) => Err(BaselineError::Frame { method: method.name(), message: e.to_string() }),
            None => Ok(reply),
        }
    }

    /// The homography from `first`'s pixels to `second`'s that [`Baseline::Ecc`] finds
    /// (frames of the same size); `None` when it does not converge.
    pub fn align(&mut self, first: &GrayFrame, second: &GrayFrame) -> Result<Option<Homography>, BaselineError> {
        let method = Baseline::Ecc;
        let request = serde_json::json!({"method": method.name(), "width": first.width, "height": first.height, "levels": ECC_LEVELS, "blur_sigma": ECC_BLUR_SIGMA_PX});
        let reply = self.ask(method, request, &[first, second])?;
        let h = &reply["homography"];
        if h.is_null() {
            return Ok(None);
        }
        let value = |r: usize, c: usize| h[r][c].as_f64();
        let rows: Option<Vec<[f64; 3]>> = (0..3).map(|r| Some([value(r, 0)?, value(r, 1)?, value(r, 2)?])).collect();
        let rows =
            rows.ok_or_else(|| BaselineError::Frame { method: method.name(), message: format!("bad homography {h}") })?;
        Ok(Some(Homography([rows[0], rows[1], rows[2]])))
    }

    /// Each of `points` (pixels of `first`) followed into `second` by [`Baseline::Klt`]
    /// (frames of the same size); `None` where it lost the point.
    pub fn klt(
        &mut self,
        first: &GrayFrame,
        second: &GrayFrame,
        points: &[[f32; 2]],
    ) -> Result<Vec<Option<[f32; 2]>>, BaselineError> {
        let method = Baseline::Klt;
        let request = serde_json::json!({"method": method.name(), "width": first.width, "height": first.height, "points": points});
        let reply = self.ask(method, request, &[first, second])?;
        let bad = || BaselineError::Frame { method: method.name(), message: format!("bad points in {reply}") };
        let found = reply["points"].as_array().filter(|p| p.len() == points.len()).ok_or_else(bad)?;
        found
            .iter()
            .map(|p| match p.as_array() {
                None if p.is_null() => Ok(None),
                Some(xy) if xy.len() == 2 => {
                    Ok(Some([xy[0].as_f64().ok_or_else(bad)? as f32, xy[1].as_f64().ok_or_else(bad)? as f32]))
                }
                _ => Err(bad()),
            })
            .collect()
    }

    /// Keypoints and descriptors of `method` on `frame`: OpenCV's detectors on its
    /// Tencode frame, the event-corner detectors on its events (at most `max_keypoints`).
    pub fn frame_features(
        &mut self,
        method: Baseline,
        frame: &EvalFrame,
        max_keypoints: usize,
    ) -> Result<Features, BaselineError> {
        let Some(detector) = method.corner_detector() else {
            return self.features(method, &frame.tencode, max_keypoints);
        };
        let found = corners::corner_events(detector, frame.events, frame.window, frame.sensor);
        let keypoints = corners::keypoints(&found, frame.window, frame.sensor, CORNER_NMS_RADIUS_PX, max_keypoints);
        let range = frame.events.window(frame.window.t0_us, frame.window.t1_us);
        let surface = time_surface::normalized(frame.events, range, frame.window, frame.sensor);
        let request = serde_json::json!({
            "method": "describe",
            "width": surface.width,
            "height": surface.height,
            "keypoints": keypoints.iter().map(|k| [k.x, k.y, k.score]).collect::<Vec<_>>(),
        });
        let reply = self.ask(method, request, &[&surface])?;
        parse_features(method, &reply, DescriptorKind::Binary)
    }

    /// Keypoints and descriptors of OpenCV's detector `method` (ORB or SIFT) on `frame`
    /// (converted to 8-bit gray).
    pub fn features(
        &mut self,
        method: Baseline,
        frame: &GrayFrame,
        max_keypoints: usize,
    ) -> Result<Features, BaselineError> {
        let kind = match method {
            Baseline::Orb => DescriptorKind::Binary,
            Baseline::Sift => DescriptorKind::Sift,
            _ => {
                let message = "not an OpenCV detector: a dense aligner gives no keypoints, an event-corner detector needs the events";
                return Err(BaselineError::Frame { method: method.name(), message: message.into() });
            }
        };
        let request = serde_json::json!({"method": method.name(), "width": frame.width, "height": frame.height, "max_keypoints": max_keypoints});
        let reply = self.ask(method, request, &[frame])?;
        parse_features(method, &reply, kind)
    }
}

/// Pixels apart (in both axes) that the event-corner baselines' keypoints are kept, as
/// the model's non-maximum suppression keeps its own.
pub const CORNER_NMS_RADIUS_PX: usize = 4;

/// What the worker's descriptors are.
#[derive(Clone, Copy, PartialEq)]
enum DescriptorKind {
    /// 32 bytes (ORB), matched by Hamming distance.
    Binary,
    /// 128 little-endian f32 (SIFT), L2-normalized here.
    Sift,
}

/// The keypoints and descriptors of a worker's reply.
fn parse_features(
    method: Baseline,
    reply: &serde_json::Value,
    kind: DescriptorKind,
) -> Result<Features, BaselineError> {
    let bad = |message: String| BaselineError::Frame { method: method.name(), message };
    let keypoints: Vec<Keypoint> = reply["keypoints"]
        .as_array()
        .ok_or_else(|| bad("no keypoints in the reply".into()))?
        .iter()
        .map(|k| Keypoint {
            x: k[0].as_f64().unwrap_or(0.0) as f32,
            y: k[1].as_f64().unwrap_or(0.0) as f32,
            score: k[2].as_f64().unwrap_or(0.0) as f32,
        })
        .collect();
    let hex = reply["descriptors"].as_str().unwrap_or("");
    let bytes: Vec<u8> =
        (0..hex.len() / 2).filter_map(|i| u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).ok()).collect();
    let n = keypoints.len();
    let descriptor_bytes = if kind == DescriptorKind::Binary { 32 } else { 512 };
    if bytes.len() != descriptor_bytes * n {
        return Err(bad(format!("{} descriptor bytes for {n} keypoints", bytes.len())));
    }
    let descriptors = if kind == DescriptorKind::Binary {
        Descriptors::Binary(bytes.chunks_exact(32).map(|c| c.try_into().expect("32 bytes")).collect())
    } else {
        let v: Vec<f32> = bytes.chunks_exact(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        let mut d = Array2::from_shape_vec((n, 128), v).expect("n x 128");
        for mut row in d.rows_mut() {
            let norm = row.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
            row.mapv_inplace(|x| x / norm);
        }
        Descriptors::Float(FloatDescriptors::new(d))
    };
    Ok(Features { keypoints, descriptors, patches: None })
}

impl Drop for CvWorker {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}
