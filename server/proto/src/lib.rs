//! rigstream's wire contract: the messages and services of `proto/rigstream/v1`, generated
//! at build time (see `build.rs`; no system `protoc`), with serde impls in the canonical
//! proto3 JSON mapping. Documented field by field in
//! `docs/wire-format.md`; `proto/README.md` says how the Python and TypeScript clients
//! generate theirs.

/// Package `rigstream.v1`.
#[allow(missing_docs, clippy::all, clippy::pedantic)]
pub mod v1 {
    include!(concat!(env!("OUT_DIR"), "/rigstream.v1.rs"));
    include!(concat!(env!("OUT_DIR"), "/rigstream.v1.serde.rs"));
}

/// The encoded `FileDescriptorSet` of every rigstream proto file (for gRPC reflection).
pub const FILE_DESCRIPTOR_SET: &[u8] =
    include_bytes!(concat!(env!("OUT_DIR"), "/rigstream_descriptor.bin"));

#[cfg(test)]
mod tests {
    use super::v1::*;
    use prost::Message;

    #[test]
    fn envelopes_roundtrip_and_the_descriptor_names_every_service() {
        let msg = ServerMessage {
            message: Some(server_message::Message::Frame(Frame {
                scene_id: "s1".into(),
                tick: 42,
                server_time_unix_ns: 1_700_000_000_000_000_000,
                characters: vec![CharacterFrame {
                    character_id: 7,
                    payload: vec![0x11, 2, 3].into(),
                }],
                ..Default::default()
            })),
        };
        let bytes = msg.encode_to_vec();
        assert_eq!(ServerMessage::decode(bytes.as_slice()).unwrap(), msg);
        assert!(ServerMessage::decode(&bytes[..bytes.len() - 1]).is_err());
        let fds = prost_types_free_check(super::FILE_DESCRIPTOR_SET);
        for service in ["StreamService", "ControlService", "RenderService"] {
            assert!(
                fds.contains(service),
                "{service} missing from the descriptor set"
            );
        }
    }

    /// The descriptor set is binary protobuf; service names appear in it as plain strings.
    fn prost_types_free_check(bytes: &[u8]) -> String {
        String::from_utf8_lossy(bytes).into_owned()
    }
}
