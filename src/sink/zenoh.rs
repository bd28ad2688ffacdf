//! The zenoh sink: publishes every frame's [`FrameMessages`] and the heartbeat's
//! [`StatsMessage`] and [`HealthMessage`] under
//! `eventpoint/<camera>/{features,matches,homography,stats,health}`, on
//! the process's one session, each sample tagged `application/json` with its schema name
//! (`eventpoint.Features/2`, ...) and sent with `[zenoh] congestion_control`.
//!
//! It runs as an async task fed by a small queue from the tracker thread, so a slow
//! network never holds up tracking beyond what the congestion policy allows.

use std::sync::Arc;

use tokio::sync::mpsc;
use zenoh::bytes::Encoding;
use zenoh::pubsub::Publisher;

use super::messages::{FrameMessages, HealthMessage, StatsMessage, encoding_schema};
use super::stats::StatsBoard;
use crate::runtime::zenoh_session::ZenohSection;
use crate::stage::chain::FrameResult;

/// Results waiting for the sink before the tracker drops or waits (by the congestion policy).
pub const QUEUE_FRAMES: usize = 8;

/// The publishers of one camera.
pub struct ZenohSink {
    camera: String,
    features: Publisher<'static>,
    matches: Publisher<'static>,
    homography: Publisher<'static>,
    stats: Publisher<'static>,
    health: Publisher<'static>,
}

impl ZenohSink {
    /// Declares the publishers of `camera` on `session`, with `section`'s congestion policy.
    pub async fn on(session: &zenoh::Session, camera: &str, section: &ZenohSection) -> Result<Self, String> {
        let declare = async |topic: &str| {
            session
                .declare_publisher(format!("eventpoint/{camera}/{topic}"))
                .encoding(Encoding::APPLICATION_JSON.with_schema(encoding_schema(topic)))
                .congestion_control(section.congestion_control.into())
                .await
                .map_err(|e| format!("zenoh publisher {topic}: {e}"))
        };
        Ok(Self {
            camera: camera.into(),
            features: declare("features").await?,
            matches: declare("matches").await?,
            homography: declare("homography").await?,
            stats: declare("stats").await?,
            health: declare("health").await?,
        })
    }

    /// Publishes one frame's features, matches and homographies.
    pub async fn frame(&self, result: &FrameResult) -> Result<(), String> {
        let m = FrameMessages::of(&self.camera, result);
        for (publisher, bytes) in [
            (&self.features, serde_json::to_vec(&m.features)),
            (&self.matches, serde_json::to_vec(&m.matches)),
            (&self.homography, serde_json::to_vec(&m.homography)),
        ] {
            publisher.put(bytes.expect("messages serialize")).await.map_err(|e| format!("zenoh put: {e}"))?;
        }
        Ok(())
    }

    /// Publishes the heartbeat's counters, and its health on the topic of its own.
    pub async fn stats(&self, message: &StatsMessage) -> Result<(), String> {
        let bytes = serde_json::to_vec(message).expect("messages serialize");
        self.stats.put(bytes).await.map_err(|e| format!("zenoh put: {e}"))?;
        let bytes = serde_json::to_vec(&HealthMessage::of(message)).expect("messages serialize");
        self.health.put(bytes).await.map_err(|e| format!("zenoh put: {e}"))
    }

    /// The sink's task: publishes every result from `results` until the tracker closes
    /// the queue; failures are logged and counted on `board`, and publishing goes on.
    pub async fn run(self: Arc<Self>, mut results: mpsc::Receiver<Arc<FrameResult>>, board: Arc<StatsBoard>) {
        while let Some(result) = results.recv().await {
            if let Err(e) = self.frame(&result).await {
                tracing::warn!(error = %e, seq = result.seq, "zenoh publish failed");
                board.update(|s| s.unpublished += 1);
            }
        }
    }
}
