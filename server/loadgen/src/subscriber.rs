//! One subscriber: its WebSocket or gRPC stream, the checks on every frame (ticks in
//! sequence unless the frame says it skipped, no empty payloads), full decoding when it is
//! one of the decoded few, and its counters: latency, frames, bytes, skipped ticks,
//! resyncs, errors.

use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use futures_util::{SinkExt, Stream, StreamExt};
use hdrhistogram::Histogram;
use prost::Message;
use rigstream_proto::v1 as pb;
use tokio_tungstenite::tungstenite::Message as WsMessage;

use crate::BoxError;
use crate::camera::ViewerCamera;
use crate::cli::Transport;
use crate::displayed::ViewerSamples;
use crate::frame_scan::{ScannedFrame, scan_frame};

/// A client WebSocket over plain TCP.
type WsStream =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The largest message a subscriber accepts (a keyframe of a big interest set).
const MAX_MESSAGE: usize = 64 << 20;

/// What all subscribers of one run share: where the server is, how to reach it, and the
/// phase flags the run sets.
pub struct Shared {
    /// The HTTP listener, `host:port` (the WebSocket).
    pub http: String,
    /// The gRPC listener, `host:port`.
    pub grpc: String,
    /// A bearer token allowed to subscribe.
    pub token: String,
    /// WebSocket or gRPC.
    pub transport: Transport,
    /// Set during the measured phase: frames count only then.
    pub measuring: AtomicBool,
    /// Set at the end: every subscriber closes within a second.
    pub stop: AtomicBool,
    /// The run's clock; latency per second is keyed by whole seconds since it.
    pub start: Instant,
    /// Count every subscriber's bytes per second of the run's clock (a camera run).
    pub per_viewer_seconds: bool,
    /// A camera run: displayed ticks each decoding subscriber keeps frames for.
    pub error_ticks: u64,
}

/// One subscriber's counters over the measured phase (or several subscribers', merged).
pub struct SubStats {
    /// Frames received.
    pub frames: u64,
    /// Bytes of those frames as they came off the wire.
    pub bytes: u64,
    /// Ticks the server said it skipped.
    pub skipped: u64,
    /// Frames that skipped ticks (each one a resync).
    pub resyncs: u64,
    /// Subscribers that failed (a check, the connection, the server closing).
    pub errors: u64,
    /// Frames fully decoded.
    pub decoded_frames: u64,
    /// Latency in µs: the frame's `server_time_unix_ns` to its arrival here.
    pub latency_us: Histogram<u64>,
    /// Latency in µs by whole second of the run's clock.
    pub per_second: BTreeMap<u64, Histogram<u64>>,
    /// The first failure's message.
    pub first_error: Option<String>,
    /// A camera run: per subscriber, the bytes of every message it received by whole second
    /// of the run's clock (frames, `CharacterAdded` and the rest).
    pub viewer_seconds: Vec<BTreeMap<u64, u64>>,
    /// A camera run: the frames the decoding subscribers kept, with their cameras.
    pub samples: Vec<ViewerSamples>,
}

impl Default for SubStats {
    /// No frames yet.
    fn default() -> Self {
        Self {
            frames: 0,
            bytes: 0,
            skipped: 0,
            resyncs: 0,
            errors: 0,
            decoded_frames: 0,
            latency_us: latency_histogram(),
            per_second: BTreeMap::new(),
            first_error: None,
            viewer_seconds: Vec::new(),
            samples: Vec::new(),
        }
    }
}

impl SubStats {
    /// Adds another subscriber's counters (the first error seen stays first).
    pub fn merge(&mut self, s: Self) {
        self.frames += s.frames;
        self.bytes += s.bytes;
        self.skipped += s.skipped;
        self.resyncs += s.resyncs;
        self.errors += s.errors;
        self.decoded_frames += s.decoded_frames;
        if self.first_error.is_none() {
            self.first_error = s.first_error;
        }
        self.viewer_seconds.extend(s.viewer_seconds);
        self.samples.extend(s.samples);
        let _ = self.latency_us.add(&s.latency_us);
        for (k, h) in s.per_second {
            let _ = self
                .per_second
                .entry(k)
                .or_insert_with(latency_histogram)
                .add(&h);
        }
    }
}

/// Latencies from 1 µs to a minute at three significant digits.
fn latency_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 60_000_000, 3).expect("valid bounds")
}

/// Runs one subscriber until `stop`, fully decoding every frame when `decode`; a failure
/// ends it and counts as one error. With a `camera`, a decoding subscriber keeps the frames
/// of its displayed ticks.
pub async fn subscriber(
    shared: Arc<Shared>,
    req: pb::SubscribeRequest,
    decode: bool,
    camera: Option<ViewerCamera>,
) -> SubStats {
    let error_ticks = shared.error_ticks;
    let mut sub = Subscriber {
        ticks: TickSequence::new(u64::from(req.rate_divisor.max(1))),
        decoders: decode.then(BTreeMap::new),
        coded: BTreeMap::new(),
        samples: camera
            .filter(|_| decode)
            .map(|c| ViewerSamples::new(c, error_ticks)),
        seconds: BTreeMap::new(),
        may_be_empty: req.view.is_some(),
        stats: SubStats::default(),
        shared,
    };
    let result = match sub.shared.transport {
        Transport::Grpc => sub.over_grpc(req).await,
        Transport::Ws => sub.over_ws(req).await,
    };
    if let Err(e) = result {
        sub.stats.errors += 1;
        sub.stats.first_error.get_or_insert(e.to_string());
    }
    if sub.shared.per_viewer_seconds {
        sub.stats
            .viewer_seconds
            .push(std::mem::take(&mut sub.seconds));
    }
    sub.stats.samples.extend(sub.samples.take());
    sub.stats
}

/// One subscriber's state while its stream runs.
struct Subscriber {
    shared: Arc<Shared>,
    /// The frame sequence so far.
    ticks: TickSequence,
    /// A decoder per character of the interest set, when this subscriber decodes.
    decoders: Option<BTreeMap<u64, rigstream_codec::Decoder>>,
    /// The skeleton joint of each coded joint, per character (empty: all), when decoding.
    coded: BTreeMap<u64, Arc<[u32]>>,
    /// The frames of the displayed ticks, when decoding with a camera.
    samples: Option<ViewerSamples>,
    /// Bytes received by whole second of the run's clock while measuring (a camera run).
    seconds: BTreeMap<u64, u64>,
    /// A viewer's frame may carry no character: none of its chains was due that tick.
    may_be_empty: bool,
    stats: SubStats,
}

impl Subscriber {
    /// `StreamService.Subscribe`: every message decoded by tonic and handled.
    async fn over_grpc(&mut self, req: pb::SubscribeRequest) -> Result<(), BoxError> {
        let shared = self.shared.clone();
        let mut stream = grpc_subscribe(&shared, req).await?;
        while let Some(m) = next_until_stop(&mut stream, &shared.stop, "the stream ended").await? {
            let m = m?;
            let size = m.encoded_len();
            self.count_bytes(size);
            self.message(m, size)?;
        }
        Ok(())
    }

    /// The WebSocket stream: binary `ServerMessage`s, frames scanned when not decoding.
    async fn over_ws(&mut self, req: pb::SubscribeRequest) -> Result<(), BoxError> {
        let shared = self.shared.clone();
        let mut ws = ws_subscribe(&shared, req).await?;
        while let Some(m) = next_until_stop(&mut ws, &shared.stop, "the WebSocket ended").await? {
            match m? {
                WsMessage::Binary(b) => self.binary(&b)?,
                WsMessage::Close(c) => return Err(format!("closed: {c:?}").into()),
                _ => {}
            }
        }
        let _ = ws.close(None).await;
        Ok(())
    }

    /// A WebSocket message: a frame is only scanned unless this subscriber decodes; anything
    /// else is decoded and handled.
    fn binary(&mut self, b: &[u8]) -> Result<(), BoxError> {
        self.count_bytes(b.len());
        if self.decoders.is_none()
            && let Some(f) = scan_frame(b)
        {
            return self.scanned(f, b.len());
        }
        let m = pb::ServerMessage::decode(b)?;
        self.message(m, b.len())
    }

    /// A decoded message of `size` bytes on the wire.
    fn message(&mut self, m: pb::ServerMessage, size: usize) -> Result<(), BoxError> {
        use pb::server_message::Message as M;
        match m.message {
            Some(M::CharacterAdded(a)) => self.character_added(a),
            Some(M::Frame(f)) => self.frame(&f, size),
            Some(M::Close(c)) => Err(format!("closed {}: {}", c.code, c.reason).into()),
            _ => Ok(()),
        }
    }

    /// A decoding subscriber makes the character's decoder from its skeleton's layout.
    fn character_added(&mut self, a: pb::CharacterAdded) -> Result<(), BoxError> {
        let Some(decoders) = self.decoders.as_mut() else {
            return Ok(());
        };
        let sk = a.skeleton.ok_or("character without skeleton")?;
        let mut r = rigstream_codec::bytes::ByteReader::new(&sk.codec_layout);
        let layout = rigstream_codec::Layout::read(&mut r)?;
        decoders.insert(
            a.character_id,
            rigstream_codec::Decoder::new(Arc::new(layout)),
        );
        self.coded.insert(a.character_id, Arc::from(a.coded_joints));
        Ok(())
    }

    /// A camera run counts every message's bytes by second while measuring.
    fn count_bytes(&mut self, size: usize) {
        if self.shared.per_viewer_seconds && self.shared.measuring.load(Ordering::Relaxed) {
            let sec = self.shared.start.elapsed().as_secs();
            *self.seconds.entry(sec).or_default() += size as u64;
        }
    }

    /// Keeps the decoded pose of character `id` when this tick is a displayed one.
    fn keep(&mut self, id: u64, tick: u64) -> Result<(), BoxError> {
        let (Some(samples), Some(decoders)) = (self.samples.as_mut(), self.decoders.as_ref())
        else {
            return Ok(());
        };
        if !self.shared.measuring.load(Ordering::Relaxed) || !samples.wants(tick) {
            return Ok(());
        }
        let d = decoders.get(&id).ok_or("frame before CharacterAdded")?;
        let mut pose = rigstream_codec::DecodedPose::new(d.layout());
        d.pose(&mut pose)?;
        let all: Arc<[u32]> = Arc::from(Vec::new());
        let coded = self.coded.get(&id).unwrap_or(&all);
        samples.push(id, tick, &pose, coded);
        Ok(())
    }

    /// A decoded frame: in sequence (a tick behind is let through), no empty payload,
    /// every character decoded when this subscriber decodes, then counted.
    fn frame(&mut self, f: &pb::Frame, size: usize) -> Result<(), BoxError> {
        let lat = latency_us(f.server_time_unix_ns);
        if let Some(prev) = self.ticks.advance(f.tick, f.skipped_ticks)
            && f.tick > prev
        {
            return Err(out_of_sequence(f.tick, prev));
        }
        if f.characters.iter().any(|c| c.payload.is_empty()) {
            return Err("an empty payload".into());
        }
        if let Some(decoders) = self.decoders.as_mut() {
            for c in &f.characters {
                let d = decoders
                    .get_mut(&c.character_id)
                    .ok_or("frame before CharacterAdded")?;
                d.decode(f.tick, &c.payload)?;
            }
        }
        for c in &f.characters {
            self.keep(c.character_id, f.tick)?;
        }
        if let Some(samples) = self.samples.as_mut() {
            for &r in &f.removed_characters {
                samples.remove(r, f.tick);
            }
        }
        if let Some(decoders) = self.decoders.as_mut() {
            for r in &f.removed_characters {
                decoders.remove(r);
            }
        }
        self.record(lat, size, f.skipped_ticks);
        Ok(())
    }

    /// A scanned frame: characters unless it skipped (the first may be empty), strictly in
    /// sequence, then counted.
    fn scanned(&mut self, f: ScannedFrame, size: usize) -> Result<(), BoxError> {
        if f.characters == 0 && f.skipped_ticks == 0 && self.ticks.started() && !self.may_be_empty {
            return Err("a frame without characters".into());
        }
        if let Some(prev) = self.ticks.advance(f.tick, f.skipped_ticks) {
            return Err(out_of_sequence(f.tick, prev));
        }
        self.record(latency_us(f.server_time_unix_ns), size, f.skipped_ticks);
        Ok(())
    }

    /// Counts a checked frame during the measured phase.
    fn record(&mut self, lat: u64, size: usize, skipped: u64) {
        if !self.shared.measuring.load(Ordering::Relaxed) {
            return;
        }
        let st = &mut self.stats;
        st.frames += 1;
        st.bytes += size as u64;
        st.skipped += skipped;
        st.resyncs += u64::from(skipped > 0);
        st.decoded_frames += u64::from(self.decoders.is_some());
        let _ = st.latency_us.record(lat);
        let sec = self.shared.start.elapsed().as_secs();
        let _ = st
            .per_second
            .entry(sec)
            .or_insert_with(latency_histogram)
            .record(lat);
    }
}

/// The ticks of one stream: each frame should follow the last by the rate divisor unless it
/// says it skipped ticks.
struct TickSequence {
    last: Option<u64>,
    rate: u64,
}

impl TickSequence {
    /// No frame yet; frames follow each other by `rate` ticks.
    fn new(rate: u64) -> Self {
        Self { last: None, rate }
    }

    /// Whether a frame came yet.
    fn started(&self) -> bool {
        self.last.is_some()
    }

    /// Takes the frame's tick; the previous tick when this one, without skipped ticks,
    /// does not follow it by the rate.
    fn advance(&mut self, tick: u64, skipped: u64) -> Option<u64> {
        let gap = self
            .last
            .filter(|&prev| skipped == 0 && tick != prev + self.rate);
        self.last = Some(tick);
        gap
    }
}

/// The error of a frame that does not follow `prev` and says no tick was skipped.
fn out_of_sequence(tick: u64, prev: u64) -> BoxError {
    format!("tick {tick} after {prev} without skipped ticks").into()
}

/// Microseconds from the server's send time to now (at least one).
fn latency_us(server_time_unix_ns: i64) -> u64 {
    let now = SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as i64);
    (now - server_time_unix_ns).max(1) as u64 / 1000
}

/// The stream's next item, waiting in steps of a second so that `stop` is seen; `None`
/// once it is set, and `ended` as the error when the stream ends before.
async fn next_until_stop<S: Stream + Unpin>(
    stream: &mut S,
    stop: &AtomicBool,
    ended: &'static str,
) -> Result<Option<S::Item>, BoxError> {
    while !stop.load(Ordering::Relaxed) {
        match tokio::time::timeout(Duration::from_secs(1), stream.next()).await {
            Err(_) => {}
            Ok(None) => return Err(ended.into()),
            Ok(Some(m)) => return Ok(Some(m)),
        }
    }
    Ok(None)
}

/// `StreamService.Subscribe` with the bearer token: the server's message stream.
async fn grpc_subscribe(
    shared: &Shared,
    req: pb::SubscribeRequest,
) -> Result<tonic::Streaming<pb::ServerMessage>, BoxError> {
    let ch = tonic::transport::Endpoint::from_shared(format!("http://{}", shared.grpc))?
        .connect()
        .await?;
    let mut r = tonic::Request::new(req);
    r.metadata_mut()
        .insert("authorization", format!("Bearer {}", shared.token).parse()?);
    Ok(pb::stream_service_client::StreamServiceClient::new(ch)
        .max_decoding_message_size(MAX_MESSAGE)
        .subscribe(r)
        .await?
        .into_inner())
}

/// The scene's WebSocket with the bearer token, the `Subscribe` message sent.
async fn ws_subscribe(shared: &Shared, req: pb::SubscribeRequest) -> Result<WsStream, BoxError> {
    let mut rq = tokio_tungstenite::tungstenite::client::IntoClientRequest::into_client_request(
        format!("ws://{}/v1/scenes/{}/stream", shared.http, req.scene_id),
    )?;
    rq.headers_mut()
        .insert("authorization", format!("Bearer {}", shared.token).parse()?);
    let config = tokio_tungstenite::tungstenite::protocol::WebSocketConfig::default()
        .max_message_size(Some(MAX_MESSAGE));
    let (mut ws, _) = tokio_tungstenite::connect_async_with_config(rq, Some(config), true).await?;
    let sub = pb::ClientMessage {
        message: Some(pb::client_message::Message::Subscribe(req)),
    };
    ws.send(WsMessage::Binary(sub.encode_to_vec().into()))
        .await?;
    Ok(ws)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_follow_by_the_rate_unless_the_frame_says_it_skipped() {
        let mut ticks = TickSequence::new(2);
        assert!(!ticks.started());
        assert_eq!(
            ticks.advance(10, 0),
            None,
            "the first frame starts the sequence"
        );
        assert!(ticks.started());
        assert_eq!(ticks.advance(12, 0), None);
        assert_eq!(ticks.advance(20, 3), None, "a resync says it skipped");
        assert_eq!(
            ticks.advance(26, 0),
            Some(20),
            "a gap without skipped ticks"
        );
        assert_eq!(ticks.advance(26, 0), Some(26), "a repeated tick");
    }

    #[test]
    fn merged_counters_add_up_and_keep_the_first_error() {
        let mut a = SubStats {
            frames: 3,
            ..Default::default()
        };
        let _ = a.latency_us.record(1000);
        let mut b = SubStats {
            frames: 4,
            errors: 1,
            first_error: Some("closed".into()),
            ..Default::default()
        };
        let _ = b.latency_us.record(3000);
        let _ = b
            .per_second
            .entry(5)
            .or_insert_with(latency_histogram)
            .record(3000);
        let c = SubStats {
            first_error: Some("later".into()),
            ..Default::default()
        };
        let mut all = SubStats::default();
        for s in [a, b, c] {
            all.merge(s);
        }
        assert_eq!((all.frames, all.errors), (7, 1));
        assert_eq!(all.first_error.as_deref(), Some("closed"));
        assert_eq!(all.latency_us.len(), 2);
        assert_eq!(all.per_second[&5].len(), 1);
    }
}
