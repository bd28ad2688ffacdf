//! Results for Foxglove, through the `foxglove` crate and its well-known schemas
//! (protobuf): [`FoxgloveChannels`], the channels every Foxglove sink logs a frame to —
//!
//! - `/eventpoint/<camera>/frame`: the frame's Tencode picture (`foxglove.RawImage`);
//! - `/eventpoint/<camera>/annotations`: keypoints and tracks (`foxglove.ImageAnnotations`:
//!   the keypoints as points, each inlier match as a segment from where the keypoint was
//!   in the previous frame to where it is now);
//! - `/eventpoint/<camera>/{features,matches,homography}`: the typed messages (JSON, with
//!   their JSON Schemas) —
//!
//! logged at the frame's sensor time; [`FoxgloveSink`], the live WebSocket server
//! (`[foxglove] listen = "127.0.0.1:8765"`) that the Foxglove app opens (Open connection →
//! Foxglove WebSocket); and the MCAP recorder ([`super::mcap`]) writes the same channels.
//!
//! Foxglove puts pixel (0, 0)'s top-left corner at (0, 0), so a keypoint at pixel centre
//! (x, y) is drawn at (x + 0.5, y + 0.5). Live frames are drawn on the sink's own thread
//! from a queue of two: a slow viewer loses live frames (counted), never the tracker's time.

use std::sync::Arc;

use foxglove::WebSocketServerHandle;
use foxglove::schemas::{Color, ImageAnnotations, Point2, PointsAnnotation, RawImage, Timestamp, points_annotation};
use foxglove::{Channel, ChannelBuilder, Context, RawChannel, Schema, WebSocketServer};

use super::messages::{FrameMessages, schema_name, schemas};
use crate::encode::{RgbFrame, tencode};
use crate::events::SensorSize;
use crate::features::Keypoint;
use crate::stage::chain::{Frame, FrameResult};

/// `[foxglove]`.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FoxgloveSection {
    /// Serve live data on this `host:port` (absent: no server).
    pub listen: Option<String>,
}

impl FoxgloveSection {
    /// The host and port of `listen`, naming the key when it is not one.
    pub fn host_port(&self) -> Result<Option<(String, u16)>, String> {
        let Some(listen) = &self.listen else { return Ok(None) };
        let (host, port) = listen
            .rsplit_once(':')
            .and_then(|(h, p)| Some((h.to_string(), p.parse::<u16>().ok()?)))
            .ok_or_else(|| format!("foxglove.listen = {listen:?} must be host:port, e.g. \"127.0.0.1:8765\""))?;
        Ok(Some((host, port)))
    }
}

/// Frames waiting for the live view before new ones are dropped.
pub const QUEUE_FRAMES: usize = 2;

/// The channels of one camera's results in a Foxglove context.
pub struct FoxgloveChannels {
    camera: String,
    image: Channel<RawImage>,
    annotations: Channel<ImageAnnotations>,
    /// `features`, `matches`, `homography`, in that order.
    messages: [Arc<RawChannel>; 3],
    /// The previous frame's keypoints, where tracks start.
    previous: Option<Vec<Keypoint>>,
}

impl FoxgloveChannels {
    /// The channels of `camera` in `context`.
    pub fn on(context: &Arc<Context>, camera: &str) -> Result<Self, String> {
        let topic = |t: &str| format!("/eventpoint/{camera}/{t}");
        let image = ChannelBuilder::new(topic("frame")).context(context).build::<RawImage>();
        let annotations = ChannelBuilder::new(topic("annotations")).context(context).build::<ImageAnnotations>();
        let json = |key: &str| {
            let (_, schema) = schemas().into_iter().find(|(k, _)| *k == key).expect("every frame message has a schema");
            ChannelBuilder::new(topic(key))
                .context(context)
                .message_encoding("json")
                .schema(Schema::new(schema_name(key), "jsonschema", schema.to_string().into_bytes()))
                .build_raw()
                .map_err(|e| format!("foxglove channel {key}: {e}"))
        };
        let messages = [json("features")?, json("matches")?, json("homography")?];
        Ok(Self { camera: camera.into(), image, annotations, messages, previous: None })
    }

    /// Logs one frame — its Tencode picture `rgb`, the annotations, the messages — at its
    /// sensor time.
    pub fn log(&mut self, rgb: &RgbFrame, result: &FrameResult) {
        let t_ns = (result.window.t1_us.max(0) as u64) * 1000;
        let stamp = Timestamp::new((t_ns / 1_000_000_000) as u32, (t_ns % 1_000_000_000) as u32);
        self.image.log_with_time(
            &RawImage {
                timestamp: Some(stamp),
                frame_id: self.camera.clone(),
                width: rgb.width as u32,
                height: rgb.height as u32,
                encoding: "rgb8".into(),
                step: 3 * rgb.width as u32,
                data: rgb.data.clone().into(),
            },
            t_ns,
        );
        // Pixel centres at integers here, at +0.5 in Foxglove.
        let at = |x: f32, y: f32| Point2 { x: x as f64 + 0.5, y: y as f64 + 0.5 };
        let color = |r: f64, g: f64, b: f64| Some(Color { r, g, b, a: 1.0 });
        let keypoints = PointsAnnotation {
            timestamp: Some(stamp),
            r#type: points_annotation::Type::Points as i32,
            points: result.keypoints.iter().map(|k| at(k.x, k.y)).collect(),
            outline_color: color(0.0, 1.0, 0.0),
            fill_color: color(0.0, 1.0, 0.0),
            thickness: 3.0,
            ..PointsAnnotation::default()
        };
        // Tracks only across consecutive frames of one clock (matches name their frame).
        let tracks = self.previous.as_ref().filter(|_| result.previous.is_some()).map(|previous| PointsAnnotation {
            timestamp: Some(stamp),
            r#type: points_annotation::Type::LineList as i32,
            points: result
                .matches_to_previous
                .iter()
                .filter(|m| m.inlier)
                .filter_map(|m| previous.get(m.i as usize).map(|p| [at(p.x, p.y), at(m.x, m.y)]))
                .flatten()
                .collect(),
            outline_color: color(1.0, 0.8, 0.0),
            thickness: 1.0,
            ..PointsAnnotation::default()
        });
        self.annotations.log_with_time(
            &ImageAnnotations {
                timestamp: Some(stamp),
                points: std::iter::once(keypoints).chain(tracks).collect(),
                ..ImageAnnotations::default()
            },
            t_ns,
        );
        let m = FrameMessages::of(&self.camera, result);
        let json = [serde_json::to_vec(&m.features), serde_json::to_vec(&m.matches), serde_json::to_vec(&m.homography)];
        for (channel, bytes) in self.messages.iter().zip(json) {
            channel
                .log_with_meta(&bytes.expect("messages serialize"), foxglove::PartialMetadata { log_time: Some(t_ns) });
        }
        self.previous = Some(result.keypoints.clone());
    }
}

/// The live server and its channels.
pub struct FoxgloveSink {
    /// The channels' context: they close when it goes.
    _context: Arc<Context>,
    sensor: SensorSize,
    server: WebSocketServerHandle,
    channels: FoxgloveChannels,
}

impl FoxgloveSink {
    /// Starts the server on `host:port` for `camera`'s frames of `sensor`.
    pub async fn start(host: &str, port: u16, camera: &str, sensor: SensorSize) -> Result<Self, String> {
        let context = Context::new();
        let server = WebSocketServer::new()
            .name(format!("eventpoint {camera}"))
            .context(&context)
            .bind(host, port)
            .start()
            .await
            .map_err(|e| format!("foxglove server on {host}:{port}: {e}"))?;
        let channels = FoxgloveChannels::on(&context, camera)?;
        tracing::info!(address = %format!("ws://{host}:{}", server.port()), "Foxglove live view");
        Ok(Self { _context: context, sensor, server, channels })
    }

    /// The port served (the one asked for, or the one given for port 0).
    pub fn port(&self) -> u16 {
        self.server.port()
    }

    /// Draws and sends one frame.
    pub fn frame(&mut self, frame: &Frame, result: &FrameResult) {
        let rgb = tencode::rgb(&frame.events, 0..frame.events.len(), frame.window, self.sensor);
        self.channels.log(&rgb, result);
    }

    /// Stops the server, closing its connections.
    pub async fn stop(self) {
        self.server.stop().wait().await;
    }
}
