"""rigstream: the Python client of the rigstream character-animation service.

- :class:`Client` / :class:`AsyncClient` (``client.py``): control calls over gRPC and pose
  subscriptions over gRPC or WebSocket, decoded into numpy arrays (:class:`Frame`,
  :class:`CharacterPose`).
- ``calls.py``: each control call's request and how its answer is read, shared by both clients.
- ``results.py``: what control calls return (:class:`Scene`, :class:`Ack`,
  :class:`SceneState` ...), each keeping its protobuf message as ``.proto``.
- ``commands.py``: controller commands from dicts in the JSON API's shape (:func:`command`).
- ``frame_arrays.py``: :func:`collect` / :func:`collect_async`, a subscription's frames as
  frames-by-joints arrays (:class:`FrameArrays`).
- ``view.py``: viewer budgets, a :class:`View` (a :class:`Camera` and a byte budget) a
  subscription states and changes (``sub.set_view``), paced to 10 a second by
  :class:`ViewPacer` (``outbox.py`` sends it), refusals as :class:`ViewRejection`.
- ``interpolate.py``: :func:`at_display_rate`, 60 Hz poses from a stream below it (received
  frames blended as the browser viewer blends them).
- ``errors.py``: :class:`RigstreamError` and a subclass per kind of server status.
- :mod:`rigstream.codec`: the pose-stream decoder (bit-exact with the Rust one).
- ``poses.py``: transform rows, forward kinematics, palettes and :func:`skin_cpu`;
  :class:`rigstream.gpu.GpuSkinner` (wgpu, the ``[gpu]`` extra): skinning on the GPU.
- ``gltf.py``: the skinned primitives of a GLB, for skinning.
- ``live.py``: live takes, poses pushed into a character (:class:`LivePush`,
  :meth:`Client.push_poses`), a BVH file's frames as samples (:func:`bvh_poses`).
"""

from rigstream.client import (
    AsyncClient,
    AsyncSubscription,
    Client,
    Event,
    Frame,
    FrameDecoder,
    Subscription,
    subscribe_request,
)
from rigstream.codec import CodecError, Decoder, Layout, Stream, decode_stream, read_stream
from rigstream.commands import command
from rigstream.errors import (
    FailedPreconditionError,
    InvalidArgumentError,
    NotFoundError,
    PermissionDeniedError,
    ResourceExhaustedError,
    RigstreamError,
    StreamClosedError,
    UnauthenticatedError,
    UnavailableError,
)
from rigstream.frame_arrays import FrameArrays, collect, collect_async
from rigstream.interpolate import DisplayFrame, at_display_rate, blend_pose, blend_rows
from rigstream.live import LivePose, LivePush, PushResult, bvh_poses, live_filter
from rigstream.poses import CharacterPose, Skeleton, model_matrices, skin_cpu, trs_matrices
from rigstream.results import (
    Ack,
    AssetInfo,
    CharacterState,
    Scene,
    SceneState,
    Tenant,
    Ticket,
    Token,
)
from rigstream.view import Camera, View, ViewPacer, ViewRejection

__all__ = [
    "Ack",
    "AssetInfo",
    "AsyncClient",
    "AsyncSubscription",
    "Camera",
    "CharacterPose",
    "CharacterState",
    "Client",
    "CodecError",
    "Decoder",
    "DisplayFrame",
    "Event",
    "FailedPreconditionError",
    "Frame",
    "FrameArrays",
    "FrameDecoder",
    "InvalidArgumentError",
    "Layout",
    "LivePose",
    "LivePush",
    "NotFoundError",
    "PermissionDeniedError",
    "PushResult",
    "ResourceExhaustedError",
    "RigstreamError",
    "Scene",
    "SceneState",
    "Skeleton",
    "Stream",
    "StreamClosedError",
    "Subscription",
    "Tenant",
    "Ticket",
    "Token",
    "UnauthenticatedError",
    "UnavailableError",
    "View",
    "ViewPacer",
    "ViewRejection",
    "at_display_rate",
    "blend_pose",
    "blend_rows",
    "bvh_poses",
    "collect",
    "collect_async",
    "command",
    "decode_stream",
    "live_filter",
    "model_matrices",
    "read_stream",
    "skin_cpu",
    "subscribe_request",
    "trs_matrices",
]
