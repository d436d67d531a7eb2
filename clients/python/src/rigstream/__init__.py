"""rigstream: the Python client of the rigstream character-animation service.

- :class:`Client` / :class:`AsyncClient`: control calls over gRPC and pose subscriptions over
  gRPC or WebSocket, decoded into numpy arrays (:class:`Frame`, :class:`CharacterPose`).
- :mod:`rigstream.codec`: the pose-stream decoder (bit-exact with the Rust one).
- :func:`skin_cpu` and :class:`rigstream.gpu.GpuSkinner` (wgpu): linear-blend skinning.
"""

from rigstream.client import (
    AsyncClient,
    Client,
    Event,
    FailedPreconditionError,
    Frame,
    FrameDecoder,
    InvalidArgumentError,
    NotFoundError,
    PermissionDeniedError,
    ResourceExhaustedError,
    RigstreamError,
    StreamClosedError,
    Subscription,
    UnauthenticatedError,
    UnavailableError,
    subscribe_request,
)
from rigstream.codec import CodecError, Decoder, Layout, Stream, decode_stream, read_stream
from rigstream.poses import CharacterPose, Skeleton, model_matrices, skin_cpu, trs_matrices

__all__ = [
    "AsyncClient",
    "CharacterPose",
    "Client",
    "CodecError",
    "Decoder",
    "Event",
    "FailedPreconditionError",
    "Frame",
    "FrameDecoder",
    "InvalidArgumentError",
    "Layout",
    "NotFoundError",
    "PermissionDeniedError",
    "ResourceExhaustedError",
    "RigstreamError",
    "Skeleton",
    "Stream",
    "StreamClosedError",
    "Subscription",
    "UnauthenticatedError",
    "UnavailableError",
    "decode_stream",
    "model_matrices",
    "read_stream",
    "skin_cpu",
    "subscribe_request",
    "trs_matrices",
]
