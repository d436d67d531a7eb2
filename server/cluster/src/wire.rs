//! What sims and edges say to each other over NATS: one [`Envelope`] per message (protobuf),
//! stamped with the wire version and the tenant and scene it is about, on subjects per
//! tenant and scene. A message that does not decode, or names another version, tenant or
//! scene than its subject, is dropped and counted ([`Dropped`]); it is never applied and
//! never reaches a client.

use prost::Message;

/// The version every envelope carries; another is dropped.
pub const WIRE_VERSION: u32 = 1;

/// The subject a scene's owner answers calls on (request/reply).
pub fn calls(tenant: &str, scene: &str) -> String {
    format!("rs1.{tenant}.{scene}.call")
}

/// The subject a scene's owner publishes its live numbers on.
pub fn info(tenant: &str, scene: &str) -> String {
    format!("rs1.{tenant}.{scene}.info")
}

/// The subject one subscription's frames go to (owner to edge).
pub fn frames(sub_id: &str) -> String {
    format!("rs1.sub.{sub_id}.frames")
}

/// The subject one subscription's controls go to (edge to owner).
pub fn controls(sub_id: &str) -> String {
    format!("rs1.sub.{sub_id}.control")
}

/// Every message between the tiers.
#[derive(Clone, PartialEq, Message)]
pub struct Envelope {
    /// [`WIRE_VERSION`].
    #[prost(uint32, tag = "1")]
    pub version: u32,
    /// The tenant the scene belongs to.
    #[prost(string, tag = "2")]
    pub tenant: String,
    /// The scene.
    #[prost(string, tag = "3")]
    pub scene: String,
    /// What it says.
    #[prost(oneof = "Body", tags = "4, 5, 6, 7, 8, 9, 10, 11")]
    pub body: Option<Body>,
}

/// An envelope's content.
#[derive(Clone, PartialEq, prost::Oneof)]
pub enum Body {
    /// Apply an operation (edge to owner; answered once journaled).
    #[prost(message, tag = "4")]
    Op(OpCall),
    /// The scene's state at a tick, 0 for now (edge to owner).
    #[prost(uint64, tag = "5")]
    State(u64),
    /// Open a subscription whose frames go to [`frames`] of its id (edge to owner).
    #[prost(message, tag = "6")]
    Subscribe(SubscribeCall),
    /// A call's answer (owner to edge).
    #[prost(message, tag = "7")]
    Reply(Reply),
    /// The scene's live numbers (owner to every edge), or, as a call, a request for them.
    #[prost(message, tag = "8")]
    Info(Info),
    /// A tick's messages of one subscription, or its end (owner to edge).
    #[prost(message, tag = "9")]
    Frames(Frames),
    /// A subscriber's resync, view, end or liveness ping (edge to owner).
    #[prost(message, tag = "10")]
    Control(Control),
    /// Render a frame on the owner, with the scene's own scaled assets (edge to owner): the
    /// client's `RenderRequest`, encoded.
    #[prost(bytes = "vec", tag = "11")]
    Render(Vec<u8>),
}

/// An operation, as its journal row stores it.
#[derive(Clone, PartialEq, Message)]
pub struct OpCall {
    /// The journal kind (`commands`, `spawn`, …).
    #[prost(string, tag = "1")]
    pub kind: String,
    /// The request, protobuf-encoded.
    #[prost(bytes = "vec", tag = "2")]
    pub body: Vec<u8>,
    /// The most characters the scene may hold after it (the tenant's quota, as the edge
    /// counted it).
    #[prost(uint64, tag = "3")]
    pub max_characters: u64,
}

/// A subscription to open.
#[derive(Clone, PartialEq, Message)]
pub struct SubscribeCall {
    /// The client's `SubscribeRequest`, encoded.
    #[prost(bytes = "vec", tag = "1")]
    pub request: Vec<u8>,
    /// `ws` or `grpc` (labels the owner's metrics).
    #[prost(string, tag = "2")]
    pub transport: String,
    /// The subscription's id on the bus.
    #[prost(string, tag = "3")]
    pub sub_id: String,
}

/// A call's answer.
#[derive(Clone, PartialEq, Message)]
pub struct Reply {
    /// The answer's bytes (an encoded response, state or ack); empty on failure.
    #[prost(bytes = "vec", tag = "1")]
    pub ok: Vec<u8>,
    /// The refusal, if any.
    #[prost(message, optional, tag = "2")]
    pub error: Option<Failure>,
}

/// A refusal as the service's error kind and message.
#[derive(Clone, PartialEq, Message)]
pub struct Failure {
    /// The `ServiceError` variant's name.
    #[prost(string, tag = "1")]
    pub kind: String,
    /// Its message.
    #[prost(string, tag = "2")]
    pub message: String,
}

/// A scene's live numbers.
#[derive(Clone, PartialEq, Message)]
pub struct Info {
    /// Current tick.
    #[prost(uint64, tag = "1")]
    pub tick: u64,
    /// Paused.
    #[prost(bool, tag = "2")]
    pub paused: bool,
    /// Tick rate.
    #[prost(uint32, tag = "3")]
    pub tick_rate_hz: u32,
    /// Characters.
    #[prost(uint32, tag = "4")]
    pub characters: u32,
}

/// One tick's messages for one subscription, or its end.
#[derive(Clone, PartialEq, Message)]
pub struct Frames {
    /// Encoded `ServerMessage`s, in order.
    #[prost(bytes = "vec", repeated, tag = "1")]
    pub messages: Vec<Vec<u8>>,
    /// Set on the last: the subscription ended with this close.
    #[prost(message, optional, tag = "2")]
    pub end: Option<rigstream_proto::v1::Close>,
    /// 1 for the subscription's first message, one more for each after it: an edge that
    /// sees a gap (the bus lost a message, as NATS may when a node dies) opens the
    /// subscription again instead of passing a delta whose base the client never got.
    #[prost(uint64, tag = "3")]
    pub seq: u64,
}

/// From a subscriber's edge to the owner.
#[derive(Clone, PartialEq, Message)]
pub struct Control {
    /// The client asked for keyframes.
    #[prost(bool, tag = "1")]
    pub resync: bool,
    /// A view update the edge admitted.
    #[prost(message, optional, tag = "2")]
    pub view: Option<rigstream_proto::v1::View>,
    /// The client went away.
    #[prost(bool, tag = "3")]
    pub unsubscribe: bool,
}

/// Why a message was dropped (the `reason` label of `rigstream_cluster_dropped_total`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dropped {
    /// It does not decode as an envelope.
    Malformed,
    /// Another wire version.
    Version,
    /// Another tenant or scene than its subject's.
    WrongScene,
    /// A body this subject does not carry.
    WrongBody,
}

impl Dropped {
    /// The metric label.
    pub fn label(self) -> &'static str {
        match self {
            Dropped::Malformed => "malformed",
            Dropped::Version => "version",
            Dropped::WrongScene => "wrong_scene",
            Dropped::WrongBody => "wrong_body",
        }
    }
}

/// An envelope about `tenant`'s `scene`.
pub fn envelope(tenant: &str, scene: &str, body: Body) -> Vec<u8> {
    Envelope {
        version: WIRE_VERSION,
        tenant: tenant.to_owned(),
        scene: scene.to_owned(),
        body: Some(body),
    }
    .encode_to_vec()
}

/// Decodes an envelope that must be about `tenant`'s `scene`, and returns its body.
///
/// # Errors
/// Why it is dropped.
pub fn open(bytes: &[u8], tenant: &str, scene: &str) -> Result<Body, Dropped> {
    let e = Envelope::decode(bytes).map_err(|_| Dropped::Malformed)?;
    if e.version != WIRE_VERSION {
        return Err(Dropped::Version);
    }
    if e.tenant != tenant || e.scene != scene {
        return Err(Dropped::WrongScene);
    }
    e.body.ok_or(Dropped::Malformed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_envelope_is_opened_only_for_its_own_version_tenant_and_scene() {
        let bytes = envelope("t", "s", Body::State(7));
        assert_eq!(open(&bytes, "t", "s"), Ok(Body::State(7)));
        assert_eq!(open(&bytes, "u", "s"), Err(Dropped::WrongScene));
        assert_eq!(open(&bytes, "t", "x"), Err(Dropped::WrongScene));
        assert_eq!(
            open(&bytes[..bytes.len() - 1], "t", "s"),
            Err(Dropped::Malformed)
        );
        let mut old = Envelope::decode(bytes.as_slice()).unwrap();
        old.version = 2;
        assert_eq!(open(&old.encode_to_vec(), "t", "s"), Err(Dropped::Version));
        assert_eq!(open(b"\xff\xff\xff", "t", "s"), Err(Dropped::Malformed));
    }
}
