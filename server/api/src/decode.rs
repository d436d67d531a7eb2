//! Outsiders' bytes into wire messages: WebSocket client messages within their size limit,
//! and request bodies in the proto3 JSON mapping.

use prost::Message as _;
use rigstream_proto::v1 as pb;
use serde::de::DeserializeOwned;

use crate::{ApiError, Result};

/// A binary WebSocket frame decoded as a `ClientMessage`, refused past `max_bytes` before
/// protobuf decoding reads it (the server's `max_ws_message_bytes`, which its WebSocket
/// layer applies first).
///
/// # Errors
/// [`ApiError::TooLarge`] over the limit, [`ApiError::NotAClientMessage`] when protobuf
/// decoding fails.
pub fn decode_client_message(bytes: &[u8], max_bytes: usize) -> Result<pb::ClientMessage> {
    if bytes.len() > max_bytes {
        return Err(ApiError::TooLarge {
            len: bytes.len(),
            limit: max_bytes,
        });
    }
    pb::ClientMessage::decode(bytes).map_err(|e| ApiError::NotAClientMessage(e.to_string()))
}

/// A JSON API body as `T` in the proto3 JSON mapping (the types' serde); an empty body is
/// `T`'s default, as proto3 reads an empty message.
///
/// # Errors
/// [`ApiError::JsonBody`] naming the type and the parser's line and column.
pub fn parse_json_body<T: DeserializeOwned + Default>(bytes: &[u8]) -> Result<T> {
    if bytes.is_empty() {
        return Ok(T::default());
    }
    serde_json::from_slice(bytes).map_err(|e| ApiError::JsonBody {
        ty: short_type_name::<T>(),
        detail: e.to_string(),
    })
}

/// `T`'s name without its module path: `CreateSceneRequest`.
fn short_type_name<T>() -> &'static str {
    let full = std::any::type_name::<T>();
    full.rsplit("::").next().unwrap_or(full)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn client_messages_over_the_limit_are_refused_before_decoding() {
        let m = pb::ClientMessage {
            message: Some(pb::client_message::Message::Resync(pb::Resync::default())),
        };
        let bytes = m.encode_to_vec();
        assert_eq!(decode_client_message(&bytes, bytes.len()).unwrap(), m);
        assert_eq!(
            decode_client_message(&bytes, bytes.len() - 1),
            Err(ApiError::TooLarge {
                len: bytes.len(),
                limit: bytes.len() - 1
            })
        );
        let e = decode_client_message(&[0xff, 0xff], 64).unwrap_err();
        assert!(e.to_string().starts_with("not a ClientMessage: "), "{e}");
    }

    #[test]
    fn view_messages_decode_for_the_stream_to_check() {
        let m = pb::ClientMessage {
            message: Some(pb::client_message::Message::View(pb::View {
                camera: Some(pb::ViewCamera {
                    vfov_rad: 1.0,
                    viewport_height_px: 720,
                    ..Default::default()
                }),
                budget_bytes_per_s: 100_000,
            })),
        };
        let bytes = m.encode_to_vec();
        assert_eq!(decode_client_message(&bytes, bytes.len()).unwrap(), m);
    }

    #[test]
    fn json_bodies_name_their_type_and_empty_is_the_default() {
        let r: pb::CreateSceneRequest = parse_json_body(b"").unwrap();
        assert_eq!(r, pb::CreateSceneRequest::default());
        let r: pb::CreateSceneRequest = parse_json_body(br#"{"name": "a"}"#).unwrap();
        assert_eq!(r.name, "a");
        let e = parse_json_body::<pb::CreateSceneRequest>(b"{").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("the body is not a valid CreateSceneRequest (proto3 JSON): "),
            "{e}"
        );
    }
}
