"""rigstream: the Python client of the rigstream character-animation service.

This release holds the pose-stream decoder (:mod:`rigstream.codec`); the gRPC/WebSocket
client and the load generator build on it.
"""

from rigstream.codec import CodecError, Decoder, Layout, Stream, decode_stream, read_stream

__all__ = ["CodecError", "Decoder", "Layout", "Stream", "decode_stream", "read_stream"]
