//! The messages an outsider sends the server: WebSocket client messages, gRPC request
//! messages and JSON API bodies. Each is decoded as the server decodes it, checked and
//! converted by `rigstream-api` against the Fox as the server does when it accepts the call,
//! and encoded back, which must give a message that decodes to the same bytes.

use prost::Message;
use rigstream_proto::v1 as pb;
use serde::Serialize;
use serde::de::DeserializeOwned;

use crate::fixture::fox_character;
use crate::scenario::scenario;

/// The server's default WebSocket message limit (`limits.max_ws_message_bytes`).
const MAX_WS_MESSAGE_BYTES: usize = 64 << 10;

/// A binary WebSocket frame: `rigstream_api::decode_client_message` within the server's
/// default limit, and the view it carries (a view update, or a subscription's) checked.
pub fn client_message(data: &[u8]) {
    use pb::client_message::Message as M;
    if let Ok(m) = rigstream_api::decode_client_message(data, MAX_WS_MESSAGE_BYTES) {
        match &m.message {
            Some(M::View(v)) => {
                let _ = rigstream_api::check_view(v);
            }
            Some(M::Subscribe(s)) => s.check(),
            Some(M::Resync(_)) | None => {}
        }
        reencodes(&m);
    }
}

/// One gRPC request message: the first byte picks the request type (modulo the number of
/// types, in the order of [`grpc_request`]'s table), the rest is the protobuf message.
pub fn grpc_request(data: &[u8]) {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    // Every request type the gRPC services (control, stream, render, live) take.
    let decoders: [fn(&[u8]); 17] = [
        grpc::<pb::CreateSceneRequest>,
        grpc::<pb::ListScenesRequest>,
        grpc::<pb::SceneRef>,
        grpc::<pb::SceneControlRequest>,
        grpc::<pb::SpawnCharacterRequest>,
        grpc::<pb::DespawnCharacterRequest>,
        grpc::<pb::CommandRequest>,
        grpc::<pb::RunScenarioRequest>,
        grpc::<pb::UploadAssetRequest>,
        grpc::<pb::AssetRef>,
        grpc::<pb::ListAssetsRequest>,
        grpc::<pb::CreateTenantRequest>,
        grpc::<pb::CreateTokenRequest>,
        grpc::<pb::CreateTicketRequest>,
        grpc::<pb::SubscribeRequest>,
        grpc::<pb::RenderRequest>,
        grpc::<pb::PushPosesRequest>,
    ];
    decoders[usize::from(pick) % decoders.len()](bytes);
}

/// One JSON API body: the first line is the body's type (`CommandRequest`, ...), the rest
/// its proto3 JSON through `rigstream_api::parse_json_body`. An unknown type is skipped.
pub fn json_body(data: &[u8]) {
    let (name, body) = match data.iter().position(|&b| b == b'\n') {
        Some(i) => (&data[..i], &data[i + 1..]),
        None => (data, &[][..]),
    };
    // Every body type the HTTP routes take.
    match name {
        b"CreateSceneRequest" => json::<pb::CreateSceneRequest>(body),
        b"SceneControlRequest" => json::<pb::SceneControlRequest>(body),
        b"SpawnCharacterRequest" => json::<pb::SpawnCharacterRequest>(body),
        b"CommandRequest" => json::<pb::CommandRequest>(body),
        b"RunScenarioRequest" => json::<pb::RunScenarioRequest>(body),
        b"CreateTenantRequest" => json::<pb::CreateTenantRequest>(body),
        b"CreateTokenRequest" => json::<pb::CreateTokenRequest>(body),
        _ => {}
    }
}

/// A request message whose acceptance `rigstream-api` checks.
trait Checked: Message + Default + Sized {
    /// What the server checks and converts before it runs the call.
    fn check(&self) {}
}

impl Checked for pb::CommandRequest {
    fn check(&self) {
        let fox = fox_character();
        for c in &self.commands {
            let _ = rigstream_api::check_command_ranges(c);
            let _ = rigstream_api::command(fox, c);
        }
    }
}

impl Checked for pb::SpawnCharacterRequest {
    fn check(&self) {
        if let Some(w) = &self.world {
            let _ = rigstream_api::check_transform_ranges(w);
            let _ = rigstream_api::from_transform(w);
        }
        if !self.clip.is_empty() {
            let _ = rigstream_api::clip(fox_character(), &self.clip);
        }
    }
}

impl Checked for pb::PushPosesRequest {
    fn check(&self) {
        let fox = fox_character();
        if let Some(s) = &self.start {
            let _ = rigstream_api::live_start(fox, s);
        }
        for (i, s) in self.samples.iter().enumerate() {
            let _ = rigstream_api::live_sample(i, s, fox.skeleton.joint_count());
        }
    }
}

impl Checked for pb::SubscribeRequest {
    fn check(&self) {
        if let Some(v) = &self.view {
            let _ = rigstream_api::check_view(v);
        }
    }
}

impl Checked for pb::CreateSceneRequest {
    fn check(&self) {
        if !self.scenario.is_empty() {
            scenario(self.scenario.as_bytes());
        }
    }
}

impl Checked for pb::RunScenarioRequest {
    fn check(&self) {
        scenario(self.scenario.as_bytes());
    }
}

/// Types whose checks live beyond `rigstream-api` (in the scene or the store): decoded and
/// re-encoded only.
macro_rules! decoded_only {
    ($($ty:ident),* $(,)?) => { $(impl Checked for pb::$ty {})* };
}

decoded_only!(
    ListScenesRequest,
    SceneRef,
    SceneControlRequest,
    DespawnCharacterRequest,
    UploadAssetRequest,
    AssetRef,
    ListAssetsRequest,
    CreateTenantRequest,
    CreateTokenRequest,
    CreateTicketRequest,
    RenderRequest,
);

/// `bytes` as a gRPC request of type `M`, checked and re-encoded.
fn grpc<M: Checked>(bytes: &[u8]) {
    if let Ok(m) = M::decode(bytes) {
        m.check();
        reencodes(&m);
    }
}

/// `body` as a JSON body of type `M`, checked, and written back as proto3 JSON that must
/// parse to the same message.
fn json<M: Checked + Serialize + DeserializeOwned>(body: &[u8]) {
    let Ok(m) = rigstream_api::parse_json_body::<M>(body) else {
        return;
    };
    m.check();
    let text = serde_json::to_vec(&m).expect("a parsed body serialises");
    if writes_non_finite(&text) {
        return;
    }
    let again: M = rigstream_api::parse_json_body(&text)
        .unwrap_or_else(|e| panic!("the body written back does not parse: {e}"));
    assert_eq!(
        again.encode_to_vec(),
        m.encode_to_vec(),
        "the body written back parses to another message"
    );
}

/// Whether written proto3 JSON holds a `null`: rigstream-proto's serde (pbjson) writes a
/// NaN or infinite float as `null` instead of `"NaN"`/`"Infinity"`, which no proto3 JSON
/// reader takes back, so such a body is not round-tripped (the server refuses non-finite
/// values where a field needs a finite one). Without this skip,
/// `corpus/json_body/seed_CommandRequest_1` and `seed_SpawnCharacterRequest_1` fail. No
/// other field of these messages writes `null` (a string holding the word skips the check
/// too, which only loses a case).
fn writes_non_finite(json: &[u8]) -> bool {
    json.windows(4).any(|w| w == b"null")
}

/// `m` encoded decodes to a message that encodes to the same bytes (no map fields, so the
/// encoding is deterministic; bytes, not values, so NaNs compare).
fn reencodes<M: Message + Default>(m: &M) {
    let bytes = m.encode_to_vec();
    let again = M::decode(bytes.as_slice()).expect("an encoded message decodes");
    assert_eq!(
        again.encode_to_vec(),
        bytes,
        "re-encoding a decoded message changed it"
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The fixture has what the seeds name, so the targets reach past the name lookups.
    #[test]
    fn commands_naming_the_fixture_resolve() {
        use pb::command::Op;
        let fox = fox_character();
        let ops = [
            Op::Play(pb::Play {
                clip: "Walk".into(),
                ..Default::default()
            }),
            Op::PlaySpace(pb::PlaySpace {
                space: "gait".into(),
                ..Default::default()
            }),
            Op::IkTarget(pb::IkTarget {
                stage: "look".into(),
                target: Some(pb::Vec3::default()),
                weight: 1.0,
            }),
            Op::Queue(pb::Queue {
                clip: "Run".into(),
                at_marker: "step".into(),
                ..Default::default()
            }),
            Op::Ragdoll(pb::Ragdoll {
                action: pb::ragdoll::Action::Partial as i32,
                joint: "b_Head_05".into(),
                ..Default::default()
            }),
        ];
        for op in ops {
            let c = pb::Command {
                layer: 1,
                op: Some(op),
                ..Default::default()
            };
            rigstream_api::command(fox, &c).unwrap_or_else(|e| panic!("{c:?}: {e}"));
        }
    }
}
