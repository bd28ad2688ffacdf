//! The tracks' baseline of `eventpoint eval tracks`: OpenCV's pyramidal Lucas–Kanade
//! (KLT) following the daemon's first-frame keypoints from one published Tencode frame to
//! the next — the same seeds, the same frames, the same scoring as the daemon's tracks.

use super::EvalFrame;
use super::baseline::{BaselineError, CvWorker};
use crate::events::{EventBatch, SensorSize};
use crate::stage::carry::TrackPoint;
use crate::stage::chain::FrameResult;

/// KLT's tracks over the frames of `results` (one sequence, in order), in the form
/// [`super::feature_age`] scores: the first frame as the daemon published it (its
/// keypoints and their ids are the seeds), every later one with the points KLT still
/// follows as its `tracks` (a point it lost, or that left the sensor, is gone from then
/// on). `events`: the sequence's, from which each frame's Tencode is made.
pub fn klt_results(
    events: &EventBatch,
    results: &[FrameResult],
    sensor: SensorSize,
    worker: &mut CvWorker,
) -> Result<Vec<FrameResult>, BaselineError> {
    let Some(first) = results.first() else { return Ok(Vec::new()) };
    let on_sensor =
        |p: &[f32; 2]| p[0] >= 0.0 && p[1] >= 0.0 && p[0] < sensor.width as f32 && p[1] < sensor.height as f32;
    let mut live: Vec<(u64, [f32; 2])> =
        first.keypoints.iter().zip(&first.track_ids).map(|(k, &id)| (id, [k.x, k.y])).collect();
    let mut previous = EvalFrame::new(events, first.window, sensor).tencode;
    let mut out = vec![first.clone()];
    for result in &results[1..] {
        let frame = EvalFrame::new(events, result.window, sensor).tencode;
        let points: Vec<[f32; 2]> = live.iter().map(|&(_, p)| p).collect();
        let found = worker.klt(&previous, &frame, &points)?;
        live = live.iter().zip(found).filter_map(|(&(id, _), p)| Some((id, p.filter(on_sensor)?))).collect();
        let tracks = live
            .iter()
            .map(|&(track_id, [x, y])| TrackPoint {
                track_id,
                x,
                y,
                zncc: None,
                keypoint: None,
                missed_frames: 0,
                given: None,
            })
            .collect();
        out.push(FrameResult { tracks, tracks_born: Vec::new(), ..result.clone() });
        previous = frame;
    }
    Ok(out)
}
