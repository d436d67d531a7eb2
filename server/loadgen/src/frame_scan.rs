//! The cheap frame check of subscribers that are not fully decoded: the few fields of a
//! `Frame` a check needs, read straight from the encoded `ServerMessage`, so that the load
//! tool is not the bottleneck.

/// What a frame check needs of one `Frame`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ScannedFrame {
    /// `Frame.tick`.
    pub tick: u64,
    /// `Frame.server_time_unix_ns`: when the server sent it.
    pub server_time_unix_ns: i64,
    /// `Frame.skipped_ticks`.
    pub skipped_ticks: u64,
    /// How many `Frame.characters` it carries.
    pub characters: usize,
}

/// The frame of an encoded `ServerMessage` without materialising it, or `None` for other
/// messages and for a truncated one. Protobuf wire format: field 3 of `ServerMessage`,
/// fields 2, 4, 5 and 8 of `Frame`.
pub fn scan_frame(b: &[u8]) -> Option<ScannedFrame> {
    let mut i = 0;
    while i < b.len() {
        let key = varint(b, &mut i)?;
        if key == (3 << 3 | 2) {
            let n = varint(b, &mut i)? as usize;
            return frame_fields(b.get(i..i + n)?);
        }
        skip(b, &mut i, key & 7)?;
    }
    None
}

/// The fields of an encoded `Frame`.
fn frame_fields(f: &[u8]) -> Option<ScannedFrame> {
    let mut out = ScannedFrame {
        tick: 0,
        server_time_unix_ns: 0,
        skipped_ticks: 0,
        characters: 0,
    };
    let mut j = 0;
    while j < f.len() {
        let k = varint(f, &mut j)?;
        match k {
            0x10 => out.tick = varint(f, &mut j)?,
            0x20 => out.server_time_unix_ns = varint(f, &mut j)? as i64,
            0x40 => out.skipped_ticks = varint(f, &mut j)?,
            0x2a => {
                out.characters += 1;
                skip(f, &mut j, 2)?;
            }
            _ => skip(f, &mut j, k & 7)?,
        }
    }
    Some(out)
}

/// A base-128 varint at `*i`, moving `*i` past it.
fn varint(b: &[u8], i: &mut usize) -> Option<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let byte = *b.get(*i)?;
        *i += 1;
        v |= u64::from(byte & 0x7f) << shift;
        if byte & 0x80 == 0 {
            return Some(v);
        }
    }
    None
}

/// Moves `*i` past one field value of this wire type.
fn skip(b: &[u8], i: &mut usize, wire: u64) -> Option<()> {
    match wire {
        0 => varint(b, i).map(|_| ()),
        1 => (*i + 8 <= b.len()).then(|| *i += 8),
        2 => {
            let n = varint(b, i)? as usize;
            (*i + n <= b.len()).then(|| *i += n)
        }
        5 => (*i + 4 <= b.len()).then(|| *i += 4),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use prost::Message;
    use rigstream_proto::v1 as pb;

    use super::*;

    #[test]
    fn the_frame_scan_reads_what_prost_encodes() {
        let m = pb::ServerMessage {
            message: Some(pb::server_message::Message::Frame(pb::Frame {
                scene_id: "sc_1".into(),
                tick: 123_456,
                sim_time_s: 2.5,
                server_time_unix_ns: 1_765_000_000_123_456_789,
                characters: (0..7)
                    .map(|i| pb::CharacterFrame {
                        character_id: i,
                        payload: vec![1, 2, 3].into(),
                    })
                    .collect(),
                skipped_ticks: 4,
                ..Default::default()
            })),
        };
        let b = m.encode_to_vec();
        assert_eq!(
            scan_frame(&b),
            Some(ScannedFrame {
                tick: 123_456,
                server_time_unix_ns: 1_765_000_000_123_456_789,
                skipped_ticks: 4,
                characters: 7,
            })
        );
        let ack = pb::ServerMessage {
            message: Some(pb::server_message::Message::Ack(pb::SubscribeAck::default())),
        };
        assert_eq!(scan_frame(&ack.encode_to_vec()), None);
        assert_eq!(scan_frame(&b[..b.len() - 2]), None, "truncated");
    }
}
