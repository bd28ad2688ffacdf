//! `eventpoint publish`: sends a file's events to a zenoh key as event packets
//! (`eventpoint::source::wire`), paced like the daemon's file source; with `--ros2 TOPIC`,
//! replays a ROS 2 recording's EventPackets as a ROS 2 camera node over rmw_zenoh.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use eventpoint::EventBatch;
use eventpoint::formats::EventReader;
use eventpoint::runtime::zenoh_session::ZenohSection;
use eventpoint::source::wire;
use zenoh::Wait;

use super::InputArgs;

/// Arguments of `eventpoint publish`.
#[derive(clap::Args)]
pub struct Args {
    /// The event file.
    file: PathBuf,
    /// The key to publish on.
    #[arg(long, default_value = "eventpoint/cam0/events")]
    key: String,
    /// Endpoints to connect to (a daemon, a router).
    #[arg(long)]
    connect: Vec<String>,
    /// Event time per packet, milliseconds.
    #[arg(long, default_value_t = 5.0)]
    packet_ms: f64,
    /// Pace: a factor over real time; 0 sends as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Wait this long after connecting, so subscriptions are known before the first packet.
    #[arg(long, default_value_t = 500)]
    settle_ms: u64,
    /// Replay a ROS 2 recording (MCAP log or rosbag2 bag) as a ROS 2 camera publishing its
    /// EventPackets, unchanged, on this ROS 2 topic over rmw_zenoh (`--topic` picks the
    /// recording's topic), paced by their log times.
    #[arg(long, value_name = "TOPIC")]
    ros2: Option<String>,
    /// The ROS 2 domain of `--ros2`.
    #[arg(long, default_value_t = 0)]
    ros_domain_id: u32,
    #[command(flatten)]
    input: InputArgs,
}

pub fn run(args: Args) -> Result<()> {
    if let Some(topic) = &args.ros2 {
        return publish_ros2(&args, topic);
    }
    let mut reader = EventReader::open(&args.file, &args.input.options())?;
    let sensor = reader.sensor().context("the file gives no sensor size; give --sensor")?;
    let section = ZenohSection { enabled: true, connect: args.connect.clone(), ..ZenohSection::default() };
    let session =
        zenoh::open(section.zenoh_config().map_err(anyhow::Error::msg)?).wait().map_err(|e| anyhow!("zenoh: {e}"))?;
    let publisher = session
        .declare_publisher(args.key.clone())
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .wait()
        .map_err(|e| anyhow!("zenoh: {e}"))?;
    std::thread::sleep(Duration::from_millis(args.settle_ms));
    let packet_us = (args.packet_ms * 1e3).round().max(1.0) as i64;
    let (mut batch, mut packet) = (EventBatch::default(), EventBatch::default());
    let (wall0, mut t0, mut packets, mut events) = (Instant::now(), None::<i64>, 0u64, 0u64);
    let mut send = |packet: &mut EventBatch| -> Result<()> {
        let (Some(&first), Some(&last)) = (packet.t_us.first(), packet.t_us.last()) else { return Ok(()) };
        let start = *t0.get_or_insert(first);
        if args.speed > 0.0 {
            let due = Duration::from_secs_f64(((last - start) as f64 * 1e-6 / args.speed).max(0.0));
            if let Some(wait) = due.checked_sub(wall0.elapsed()) {
                std::thread::sleep(wait);
            }
        }
        publisher.put(wire::encode_columns(sensor, packet)).wait().map_err(|e| anyhow!("zenoh put: {e}"))?;
        packets += 1;
        events += packet.len() as u64;
        packet.clear();
        Ok(())
    };
    while reader.next_batch(&mut batch)? {
        for i in 0..batch.len() {
            if packet.t_us.first().is_some_and(|&f| batch.t_us[i] - f >= packet_us) {
                send(&mut packet)?;
            }
            packet.push(batch.get(i));
        }
    }
    send(&mut packet)?;
    println!("{}: {events} events in {packets} packets on {}", args.file.display(), args.key);
    Ok(())
}

/// `--ros2`: the recording's EventPackets as a ROS 2 camera node `eventpoint_publish`.
fn publish_ros2(args: &Args, ros_topic: &str) -> Result<()> {
    use eventpoint::formats::event_packet::EVENT_PACKET;
    use eventpoint::sink::ros2::{Ros2Publisher, declare_node};
    let mut packets = eventpoint::formats::rosbag2::EventPackets::open(&args.file, args.input.topic.clone())?;
    let section = ZenohSection { enabled: true, connect: args.connect.clone(), ..ZenohSection::default() };
    let config = section.zenoh_config().map_err(anyhow::Error::msg)?;
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let (domain, node) = (args.ros_domain_id, "eventpoint_publish");
    let (sent, recorded_topic) = runtime.block_on(async {
        let session = zenoh::open(config).await.map_err(|e| anyhow!("zenoh: {e}"))?;
        let hash = eventpoint::formats::ros2_types::Definitions::shipped().type_hash(EVENT_PACKET);
        let _node = declare_node(&session, domain, node).await.map_err(anyhow::Error::msg)?;
        // A replay waits for the network rather than lose packets.
        let block = zenoh::qos::CongestionControl::Block;
        let publisher = Ros2Publisher::declare(&session, domain, node, 10, ros_topic, EVENT_PACKET, &hash, block)
            .await
            .map_err(anyhow::Error::msg)?;
        tokio::time::sleep(Duration::from_millis(args.settle_ms)).await;
        let (wall0, mut first_ns, mut sent) = (Instant::now(), None::<u64>, 0u64);
        while let Some(m) = packets.next_packet()? {
            let first = *first_ns.get_or_insert(m.log_time_ns);
            if args.speed > 0.0 {
                let due = Duration::from_secs_f64(m.log_time_ns.saturating_sub(first) as f64 * 1e-9 / args.speed);
                if let Some(wait) = due.checked_sub(wall0.elapsed()) {
                    tokio::time::sleep(wait).await;
                }
            }
            publisher.put(m.data).await.map_err(anyhow::Error::msg)?;
            sent += 1;
        }
        // Let the last samples leave before the session closes.
        tokio::time::sleep(Duration::from_millis(200)).await;
        session.close().await.map_err(|e| anyhow!("zenoh: {e}"))?;
        Ok::<_, anyhow::Error>((sent, packets.topic().unwrap_or_default().to_string()))
    })?;
    println!(
        "{}: {sent} EventPackets of {recorded_topic} on ROS 2 topic {ros_topic} (domain {domain})",
        args.file.display()
    );
    Ok(())
}
