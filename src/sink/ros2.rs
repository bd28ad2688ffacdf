//! The ROS 2 sink: every frame's features, matches and homographies as
//! `eventpoint_msgs/msg/{Features,Matches,Homography}` (`ros/eventpoint_msgs`) on the
//! ROS 2 topics `/eventpoint/<camera>/{features,matches,homography}`, and every
//! heartbeat's `eventpoint_msgs/msg/Health` on `/eventpoint/<camera>/health`, published over
//! rmw_zenoh's rules so that `ros2 topic list` / `echo` with rmw_zenoh see them: data keys
//! `<domain>/<topic>/<type>/<RIHS01 hash>`, CDR payloads, an attachment on every sample
//! (sequence number, source timestamp, GID), and liveliness tokens for the node and each
//! publisher. `[ros2] enabled = true` turns it on; it shares the process's zenoh session.

use std::sync::Arc;
use std::sync::atomic::{AtomicI64, Ordering};

use serde_json::{Value, json};
use tokio::sync::mpsc;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Publisher;

use super::messages::{FrameMessages, Header, HealthMessage};
use super::stats::StatsBoard;
use crate::formats::ros2_types::Definitions;
use crate::stage::chain::FrameResult;

/// `[ros2]`.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Ros2Section {
    /// Publish the results as ROS 2 messages.
    pub enabled: bool,
    /// The ROS 2 domain (`ROS_DOMAIN_ID`).
    pub domain_id: u32,
}

impl Ros2Section {
    /// Checks the domain, naming the key.
    pub fn validate(&self) -> Result<(), String> {
        if self.domain_id > 232 {
            return Err(format!("ros2.domain_id = {} must be at most 232", self.domain_id));
        }
        Ok(())
    }
}

/// The QoS rmw_zenoh writes for a default publisher (reliable, volatile, keep last 10).
const DEFAULT_QOS: &str = "::,10:,:,:,,";

/// One ROS 2 publisher by rmw_zenoh's rules: its zenoh publisher on the data key, its
/// liveliness token, its sequence numbers and GID for the attachments.
pub struct Ros2Publisher {
    publisher: Publisher<'static>,
    _token: LivelinessToken,
    next_seq: AtomicI64,
    gid: [u8; 16],
}

/// Announces node `node` of ROS 2 domain `domain` (its liveliness token; keep it).
pub async fn declare_node(session: &zenoh::Session, domain: u32, node: &str) -> Result<LivelinessToken, String> {
    let key = format!("@ros2_lv/{domain}/{}/0/0/NN/%/%/{node}", session.zid());
    session.liveliness().declare_token(key.clone()).await.map_err(|e| format!("zenoh liveliness {key}: {e}"))
}

impl Ros2Publisher {
    /// Declares entity `entity` of `node`: a publisher of `type_name` (hash `type_hash`) on
    /// ROS 2 topic `topic` (without its leading `/`), with `congestion` control.
    #[allow(clippy::too_many_arguments)] // each says where in rmw_zenoh's key it goes
    pub async fn declare(
        session: &zenoh::Session,
        domain: u32,
        node: &str,
        entity: u32,
        topic: &str,
        type_name: &str,
        type_hash: &str,
        congestion: zenoh::qos::CongestionControl,
    ) -> Result<Self, String> {
        let topic = topic.trim_matches('/');
        let key = format!("{domain}/{topic}/{}/{type_hash}", key_type(type_name));
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            .await
            .map_err(|e| format!("zenoh publisher {key}: {e}"))?;
        let token_key = format!(
            "@ros2_lv/{domain}/{}/0/{entity}/MP/%/%/{node}/%{}/{}/{type_hash}/{DEFAULT_QOS}",
            session.zid(),
            topic.replace('/', "%"),
            key_type(type_name)
        );
        let token = session
            .liveliness()
            .declare_token(token_key.clone())
            .await
            .map_err(|e| format!("zenoh liveliness {token_key}: {e}"))?;
        let mut gid = [0u8; 16];
        gid[..12].copy_from_slice(&session.zid().to_le_bytes()[..12]);
        gid[12..].copy_from_slice(&entity.to_le_bytes());
        Ok(Self { publisher, _token: token, next_seq: AtomicI64::new(1), gid })
    }

    /// Publishes one CDR message with rmw_zenoh's attachment.
    pub async fn put(&self, payload: Vec<u8>) -> Result<(), String> {
        let seq = self.next_seq.fetch_add(1, Ordering::Relaxed);
        let now_ns =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos() as i64);
        let mut attachment = Vec::with_capacity(33);
        attachment.extend_from_slice(&seq.to_le_bytes());
        attachment.extend_from_slice(&now_ns.to_le_bytes());
        attachment.push(16);
        attachment.extend_from_slice(&self.gid);
        self.publisher.put(payload).attachment(attachment).await.map_err(|e| format!("zenoh put: {e}"))
    }
}

/// The publishers of one camera's results.
pub struct Ros2Sink {
    camera: String,
    definitions: Definitions,
    /// Each with its message type.
    features: (&'static str, Ros2Publisher),
    matches: (&'static str, Ros2Publisher),
    homography: (&'static str, Ros2Publisher),
    health: (&'static str, Ros2Publisher),
    _node: LivelinessToken,
}

/// How rmw_zenoh writes a type in keys: `eventpoint_msgs::msg::dds_::Features_`.
fn key_type(type_name: &str) -> String {
    let mut parts = type_name.split('/');
    let (package, kind, name) = (parts.next().unwrap_or(""), parts.next().unwrap_or(""), parts.next().unwrap_or(""));
    format!("{package}::{kind}::dds_::{name}_")
}

impl Ros2Sink {
    /// Declares the node `eventpoint_<camera>` and its four publishers on `session`, with
    /// the `[zenoh] congestion_control` policy.
    pub async fn on(
        session: &zenoh::Session,
        camera: &str,
        section: &Ros2Section,
        congestion: crate::runtime::zenoh_session::Congestion,
    ) -> Result<Self, String> {
        let definitions = Definitions::shipped();
        let domain = section.domain_id;
        let node_name = format!("eventpoint_{camera}");
        let node = declare_node(session, domain, &node_name).await?;
        let declare = async |entity: u32, topic: &str, type_name: &'static str| {
            let publisher = Ros2Publisher::declare(
                session,
                domain,
                &node_name,
                entity,
                &format!("eventpoint/{camera}/{topic}"),
                type_name,
                &definitions.type_hash(type_name),
                congestion.into(),
            )
            .await?;
            Ok::<_, String>((type_name, publisher))
        };
        Ok(Self {
            features: declare(10, "features", "eventpoint_msgs/msg/Features").await?,
            matches: declare(11, "matches", "eventpoint_msgs/msg/Matches").await?,
            homography: declare(12, "homography", "eventpoint_msgs/msg/Homography").await?,
            health: declare(13, "health", "eventpoint_msgs/msg/Health").await?,
            camera: camera.into(),
            definitions,
            _node: node,
        })
    }

    /// The ROS message of one of the typed messages: the JSON fields as they are, the
    /// EventPoint header's fields lifted to the top and a `std_msgs/Header` (stamp:
    /// `stamp_ns`; frame_id: the camera) in its place.
    fn ros_value(&self, message: Value, header: &Header, stamp_ns: i64) -> Value {
        let mut v = message;
        let object = v.as_object_mut().expect("messages are objects");
        object.remove("header");
        object.insert(
            "header".into(),
            json!({"stamp": {"sec": stamp_ns.div_euclid(1_000_000_000), "nanosec": stamp_ns.rem_euclid(1_000_000_000)}, "frame_id": self.camera}),
        );
        object.insert("version".into(), header.version.into());
        object.insert("seq".into(), header.seq.into());
        object.insert("wall_time_ns".into(), header.wall_time_ns.into());
        // A lag the JSON leaves null (no real time) is -1 in ROS, which has no null.
        if let Some(lag) = object.get_mut("lag_ms").filter(|l| l.is_null()) {
            *lag = (-1.0).into();
        }
        v
    }

    /// Publishes one frame's three messages.
    pub async fn frame(&self, result: &FrameResult) -> Result<(), String> {
        let m = FrameMessages::of(&self.camera, result);
        let header = m.features.header.clone();
        // The frame's ROS time where its events came from ROS 2, else its sensor time.
        let stamp_ns = header.ros_time_ns.unwrap_or(result.window.t1_us * 1000);
        let as_value = |v: serde_json::Result<Value>| v.expect("messages serialize");
        for ((type_name, publisher), value) in [
            (&self.features, as_value(serde_json::to_value(&m.features))),
            (&self.matches, as_value(serde_json::to_value(&m.matches))),
            (&self.homography, as_value(serde_json::to_value(&m.homography))),
        ] {
            let cdr = self.definitions.cdr(type_name, &self.ros_value(value, &header, stamp_ns))?;
            publisher.put(cdr).await?;
        }
        Ok(())
    }

    /// Publishes a heartbeat's health, stamped with its wall time.
    pub async fn health(&self, message: &HealthMessage) -> Result<(), String> {
        let value = json!({
            "state": message.health.state,
            "reasons": message.health.reasons,
        });
        let (type_name, publisher) = &self.health;
        let stamp_ns = message.header.wall_time_ns as i64;
        publisher.put(self.definitions.cdr(type_name, &self.ros_value(value, &message.header, stamp_ns))?).await
    }

    /// The sink's task: publishes every result from `results` until the tracker closes
    /// the queue; failures are logged and counted on `board`.
    pub async fn run(self: Arc<Self>, mut results: mpsc::Receiver<Arc<FrameResult>>, board: Arc<StatsBoard>) {
        while let Some(result) = results.recv().await {
            if let Err(e) = self.frame(&result).await {
                tracing::warn!(error = %e, seq = result.seq, "ROS 2 publish failed");
                board.update(|s| s.unpublished += 1);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn types_are_written_in_keys_as_rmw_zenoh_does() {
        assert_eq!(super::key_type("eventpoint_msgs/msg/Features"), "eventpoint_msgs::msg::dds_::Features_");
    }
}
