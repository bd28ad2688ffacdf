//! The wire format of event packets on zenoh (`eventpoint publish`, the daemon's zenoh
//! source): little-endian, columnar, one packet per message.
//!
//! ```text
//! magic "EPEV" | version u16 = 1 | encoding u8 (0 = columns, 1 = EVT3 words)
//! | width u16 | height u16 | count u32 | payload
//! columns: t_us i64 × count, x u16 × count, y u16 × count, p u8 × count
//! EVT3:    the raw EVT 3.0 words of a continuous stream (count = payload bytes)
//! ```

use crate::events::{EventBatch, SensorSize};

/// The first bytes of every packet.
pub const MAGIC: &[u8; 4] = b"EPEV";
/// The version written.
pub const VERSION: u16 = 1;
const HEADER_BYTES: usize = 4 + 2 + 1 + 2 + 2 + 4;

/// A decoded packet.
#[derive(Clone, Debug, PartialEq)]
pub enum Packet {
    /// Events as columns.
    Columns(SensorSize, EventBatch),
    /// EVT3 words continuing a stream.
    Evt3(SensorSize, Vec<u8>),
}

/// Encodes events as a columns packet.
pub fn encode_columns(sensor: SensorSize, events: &EventBatch) -> Vec<u8> {
    let n = events.len();
    let mut out = Vec::with_capacity(HEADER_BYTES + 13 * n);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.push(0);
    out.extend_from_slice(&sensor.width.to_le_bytes());
    out.extend_from_slice(&sensor.height.to_le_bytes());
    out.extend_from_slice(&(n as u32).to_le_bytes());
    events.t_us.iter().for_each(|t| out.extend_from_slice(&t.to_le_bytes()));
    events.x.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    events.y.iter().for_each(|v| out.extend_from_slice(&v.to_le_bytes()));
    out.extend_from_slice(&events.p);
    out
}

/// Decodes a packet; errors say what is wrong and where.
pub fn decode(bytes: &[u8]) -> Result<Packet, String> {
    if bytes.len() < HEADER_BYTES {
        return Err(format!("packet of {} bytes is shorter than the {HEADER_BYTES}-byte header", bytes.len()));
    }
    if &bytes[..4] != MAGIC {
        return Err("not an EventPoint event packet (bad magic)".into());
    }
    let version = u16::from_le_bytes([bytes[4], bytes[5]]);
    if version != VERSION {
        return Err(format!("packet version {version}, this build reads {VERSION}"));
    }
    let sensor = SensorSize::new(u16::from_le_bytes([bytes[7], bytes[8]]), u16::from_le_bytes([bytes[9], bytes[10]]));
    let n = u32::from_le_bytes(bytes[11..15].try_into().expect("4 bytes")) as usize;
    let payload = &bytes[HEADER_BYTES..];
    match bytes[6] {
        0 => {
            if payload.len() != n.checked_mul(13).ok_or("count overflows")? {
                return Err(format!("{n} events need {} payload bytes, the packet has {}", 13 * n, payload.len()));
            }
            let (t, rest) = payload.split_at(8 * n);
            let (x, rest) = rest.split_at(2 * n);
            let (y, p) = rest.split_at(2 * n);
            let mut events = EventBatch::with_capacity(n);
            events.t_us.extend(t.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes"))));
            events.x.extend(x.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])));
            events.y.extend(y.chunks_exact(2).map(|c| u16::from_le_bytes([c[0], c[1]])));
            events.p.extend(p.iter().map(|&v| (v != 0) as u8));
            Ok(Packet::Columns(sensor, events))
        }
        1 if payload.len() == n => Ok(Packet::Evt3(sensor, payload.to_vec())),
        1 => Err(format!("EVT3 packet says {n} bytes, carries {}", payload.len())),
        e => Err(format!("unknown packet encoding {e}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::events::Event;

    #[test]
    fn columns_round_trip_and_bad_packets_say_why() {
        let events: EventBatch = (0..5).map(|i| Event { t_us: 1000 + i, x: i as u16, y: 7, on: i % 2 == 0 }).collect();
        let sensor = SensorSize::new(64, 48);
        let bytes = encode_columns(sensor, &events);
        assert_eq!(decode(&bytes), Ok(Packet::Columns(sensor, events)));
        assert!(decode(&bytes[..10]).unwrap_err().contains("shorter"));
        assert!(decode(&bytes[..bytes.len() - 1]).unwrap_err().contains("payload bytes"));
        let mut other = bytes.clone();
        other[4] = 9;
        assert!(decode(&other).unwrap_err().contains("version 9"));
    }
}
