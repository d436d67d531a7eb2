//! The gRPC StreamService, served by hand instead of by the generated `StreamServiceServer`:
//! the generated server encodes every `ServerMessage` it sends, but a subscriber's messages
//! reach the transport already encoded, and a frame's bytes are shared by every subscriber
//! with equal members ([`crate::scene::Batch`]). [`StreamServer`] writes them as they are.
//! The wire is the same `rigstream.v1.StreamService/Subscribe` and `/Watch` (bidirectional:
//! `subscribe` first, then views and resyncs).

use std::convert::Infallible;
use std::pin::Pin;
use std::sync::Arc;
use std::task::{Context, Poll};

use futures_util::Stream;
use prost::bytes::{Buf, BufMut, Bytes};
use prost::encoding::{DecodeContext, WireType, skip_field};
use rigstream_proto::v1 as pb;
use tonic::codegen::{Body, BoxFuture, Service, StdError, http};
use tonic::{Request, Response, Status};

use crate::grpc::Grpc;

/// The service's name, as the generated server names it.
pub const SERVICE_NAME: &str = "rigstream.v1.StreamService";

/// The server-streaming method's path.
const SUBSCRIBE_PATH: &str = "/rigstream.v1.StreamService/Subscribe";

/// The bidirectional method's path.
const WATCH_PATH: &str = "/rigstream.v1.StreamService/Watch";

/// An encoded `ServerMessage`, written to the stream as it is. The server only sends these;
/// decoding one skips every field.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Encoded(pub Bytes);

impl prost::Message for Encoded {
    fn encode_raw(&self, buf: &mut impl BufMut) {
        buf.put_slice(&self.0);
    }

    fn merge_field(
        &mut self,
        tag: u32,
        wire_type: WireType,
        buf: &mut impl Buf,
        ctx: DecodeContext,
    ) -> Result<(), prost::DecodeError> {
        skip_field(wire_type, tag, buf, ctx)
    }

    fn encoded_len(&self) -> usize {
        self.0.len()
    }

    fn clear(&mut self) {
        self.0.clear();
    }
}

impl From<&pb::ServerMessage> for Encoded {
    fn from(m: &pb::ServerMessage) -> Self {
        Encoded(prost::Message::encode_to_vec(m).into())
    }
}

/// A subscription's messages, encoded.
pub type EncodedStream = Pin<Box<dyn Stream<Item = Result<Encoded, Status>> + Send>>;

/// The StreamService over [`Grpc`] (see the module docs).
#[derive(Debug, Clone)]
pub struct StreamServer {
    inner: Arc<Grpc>,
    max_decoding_message_size: usize,
}

impl StreamServer {
    /// Serves `inner`'s subscriptions, refusing requests over `max_decoding_message_size`
    /// bytes.
    pub fn new(inner: Grpc, max_decoding_message_size: usize) -> Self {
        Self {
            inner: Arc::new(inner),
            max_decoding_message_size,
        }
    }
}

impl tonic::server::NamedService for StreamServer {
    const NAME: &'static str = SERVICE_NAME;
}

impl<B> Service<http::Request<B>> for StreamServer
where
    B: Body + Send + 'static,
    B::Error: Into<StdError> + Send + 'static,
{
    type Response = http::Response<tonic::body::Body>;
    type Error = Infallible;
    type Future = BoxFuture<Self::Response, Self::Error>;

    fn poll_ready(&mut self, _cx: &mut Context<'_>) -> Poll<Result<(), Self::Error>> {
        Poll::Ready(Ok(()))
    }

    fn call(&mut self, req: http::Request<B>) -> Self::Future {
        let max = self.max_decoding_message_size;
        if req.uri().path() == WATCH_PATH {
            let method = WatchMethod(self.inner.clone());
            return Box::pin(async move {
                let codec = tonic_prost::ProstCodec::<Encoded, pb::WatchRequest>::default();
                let mut grpc =
                    tonic::server::Grpc::new(codec).apply_max_message_size_config(Some(max), None);
                Ok(grpc.streaming(method, req).await)
            });
        }
        if req.uri().path() != SUBSCRIBE_PATH {
            return Box::pin(async { Ok(Status::unimplemented("no such method").into_http()) });
        }
        let method = SubscribeMethod(self.inner.clone());
        Box::pin(async move {
            let codec = tonic_prost::ProstCodec::<Encoded, pb::SubscribeRequest>::default();
            let mut grpc =
                tonic::server::Grpc::new(codec).apply_max_message_size_config(Some(max), None);
            Ok(grpc.server_streaming(method, req).await)
        })
    }
}

/// `Subscribe`, as tonic's server-streaming machinery calls it.
struct SubscribeMethod(Arc<Grpc>);

impl tonic::server::ServerStreamingService<pb::SubscribeRequest> for SubscribeMethod {
    type Response = Encoded;
    type ResponseStream = EncodedStream;
    type Future = BoxFuture<Response<EncodedStream>, Status>;

    fn call(&mut self, request: Request<pb::SubscribeRequest>) -> Self::Future {
        let grpc = self.0.clone();
        Box::pin(async move { grpc.subscribe(request).await })
    }
}

/// `Watch`, as tonic's bidirectional machinery calls it.
struct WatchMethod(Arc<Grpc>);

impl tonic::server::StreamingService<pb::WatchRequest> for WatchMethod {
    type Response = Encoded;
    type ResponseStream = EncodedStream;
    type Future = BoxFuture<Response<EncodedStream>, Status>;

    fn call(&mut self, request: Request<tonic::Streaming<pb::WatchRequest>>) -> Self::Future {
        let grpc = self.0.clone();
        Box::pin(async move { grpc.watch(request).await })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoded_messages_are_written_as_they_are() {
        let m = pb::ServerMessage {
            message: Some(pb::server_message::Message::Close(pb::Close {
                code: 4000,
                reason: "bye".into(),
            })),
        };
        let e = Encoded::from(&m);
        let written = prost::Message::encode_to_vec(&e);
        assert_eq!(written, prost::Message::encode_to_vec(&m));
        let back: pb::ServerMessage = prost::Message::decode(written.as_slice()).unwrap();
        assert_eq!(back, m);
    }
}
