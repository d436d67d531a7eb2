"""Viewer budgets on the client (docs/viewer-budgets.md): a subscriber states how it looks at
the scene (:class:`Camera`) and how many bytes a second it takes (:class:`View`), and the
server spends detail where that camera can see it.

- :class:`Camera` and :meth:`Camera.look_at`: a camera-to-world pose in the wire's
  convention (like glTF and three.js cameras it looks along its local -z with +y up).
- :class:`View`: a camera and a byte budget, as ``rigstream.v1.View``; :meth:`View.check`
  names the first field the server would refuse, with the server's limits.
- :class:`ViewRejection`: a refused view as the server reports it; the stream goes on with
  the last valid view.
- :class:`ViewPacer`: at most :data:`VIEW_UPDATES_PER_S` views a second, the newest of those
  set in between sent when the next slot opens (coalescing), so a client never meets the
  server's view-rate limit.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from rigstream.v1 import stream_pb2

__all__ = [
    "MAX_BUDGET_BYTES_PER_S",
    "MAX_POSITION_M",
    "MAX_VIEWPORT_PX",
    "MIN_BUDGET_BYTES_PER_S",
    "VIEW_UPDATES_PER_S",
    "Camera",
    "View",
    "ViewPacer",
    "ViewRejection",
]

#: The sustained view rate the server allows (a token bucket of 5, refilled at 10 a second).
VIEW_UPDATES_PER_S = 10
#: Each camera position axis lies within ± this many metres.
MAX_POSITION_M = 1_000_000.0
#: The largest viewport side in pixels.
MAX_VIEWPORT_PX = 16_384
#: The smallest byte budget (128 kbit/s).
MIN_BUDGET_BYTES_PER_S = 16_000
#: The largest byte budget (1 Gbit/s).
MAX_BUDGET_BYTES_PER_S = 125_000_000

Vec3 = tuple[float, float, float]


def _sub(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(v: Vec3) -> Vec3:
    n = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    if not n > 0:
        raise ValueError(f"cannot normalise the zero-length vector {v}")
    return (v[0] / n, v[1] / n, v[2] / n)


def _quat_from_basis(x: Vec3, y: Vec3, z: Vec3) -> tuple[float, float, float, float]:
    """The rotation whose matrix has columns ``x``, ``y``, ``z`` as ``(x, y, z, w)``
    (Shepperd's method: the largest of the four candidates for numerical safety)."""
    m00, m11, m22 = x[0], y[1], z[2]
    trace = m00 + m11 + m22
    if trace > 0:
        s = 2 * math.sqrt(trace + 1)
        q = ((y[2] - z[1]) / s, (z[0] - x[2]) / s, (x[1] - y[0]) / s, s / 4)
    elif m00 > m11 and m00 > m22:
        s = 2 * math.sqrt(1 + m00 - m11 - m22)
        q = (s / 4, (y[0] + x[1]) / s, (z[0] + x[2]) / s, (y[2] - z[1]) / s)
    elif m11 > m22:
        s = 2 * math.sqrt(1 + m11 - m00 - m22)
        q = ((y[0] + x[1]) / s, s / 4, (z[1] + y[2]) / s, (z[0] - x[2]) / s)
    else:
        s = 2 * math.sqrt(1 + m22 - m00 - m11)
        q = ((z[0] + x[2]) / s, (z[1] + y[2]) / s, s / 4, (x[1] - y[0]) / s)
    return q


@dataclass(frozen=True)
class Camera:
    """A viewer's camera as ``rigstream.v1.ViewCamera``: what turns a character's size into
    pixels on screen."""

    #: The eye, world metres.
    position: Vec3 = (0.0, 0.0, 0.0)
    #: Camera-to-world rotation ``(x, y, z, w)``; the camera looks along its local -z, +y up.
    orientation: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)
    #: Vertical field of view, radians (0 < fov < pi).
    vfov_rad: float = math.radians(60)
    #: Viewport height in pixels (1 to 16,384).
    viewport_height_px: int = 1080
    #: Viewport width in pixels (1 to 16,384); 0: the server takes a 16:9 aspect.
    viewport_width_px: int = 0

    @classmethod
    def look_at(
        cls,
        eye: Sequence[float],
        target: Sequence[float],
        up: Sequence[float] = (0.0, 1.0, 0.0),
        fov: float = math.radians(60),
        height: int = 1080,
        width: int = 0,
    ) -> Camera:
        """A camera at ``eye`` looking at ``target`` with ``up`` as near its +y as it can be;
        ``fov`` is the vertical field of view in radians, ``height`` and ``width`` the
        viewport in pixels. Raises ``ValueError`` when ``eye`` is ``target`` or ``up`` is
        along the line of sight."""
        back = _unit(_sub(eye, target))
        side = _unit(_cross((float(up[0]), float(up[1]), float(up[2])), back))
        true_up = _cross(back, side)
        position = (float(eye[0]), float(eye[1]), float(eye[2]))
        return cls(position, _quat_from_basis(side, true_up, back), fov, height, width)

    def forward(self) -> Vec3:
        """The unit direction the camera looks along in world space (its local -z)."""
        x, y, z, w = self.orientation
        n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
        x, y, z, w = x / n, y / n, z / n, w / n
        return (-2 * (x * z + y * w), -2 * (y * z - x * w), -(1 - 2 * (x * x + y * y)))

    def to_proto(self) -> stream_pb2.ViewCamera:
        """The wire message (floats as the wire's float32)."""
        c = stream_pb2.ViewCamera(
            vfov_rad=self.vfov_rad,
            viewport_height_px=self.viewport_height_px,
            viewport_width_px=self.viewport_width_px,
        )
        c.position.x, c.position.y, c.position.z = self.position
        o = c.orientation
        o.x, o.y, o.z, o.w = self.orientation
        return c


@dataclass(frozen=True)
class View:
    """What a subscriber can see and take, as ``rigstream.v1.View``: its camera and its
    budget in bytes per second (everything sent counts: frames, keyframes, characters added,
    skeletons)."""

    camera: Camera
    #: 16,000 to 125,000,000 bytes per second.
    budget_bytes_per_s: int

    def to_proto(self) -> stream_pb2.View:
        """The wire message."""
        return stream_pb2.View(
            camera=self.camera.to_proto(), budget_bytes_per_s=self.budget_bytes_per_s
        )

    def check(self) -> tuple[str, str] | None:
        """The first field the server would refuse, as ``(field, what to send)`` with the
        field named as ``ViewRejected.field`` names it (``camera.position.x``); ``None``
        when every field is within the documented limits. The server stays the judge: this
        mirrors its checks, in its order, for a client that wants to know before sending."""
        c = self.camera
        for axis, got in zip("xyz", c.position, strict=True):
            if not math.isfinite(got):
                return f"camera.position.{axis}", f"{got}; send finite metres"
            if abs(got) > MAX_POSITION_M:
                return f"camera.position.{axis}", f"{got}; send metres within ±{MAX_POSITION_M}"
        for axis, got in zip("xyzw", c.orientation, strict=True):
            if not math.isfinite(got):
                return f"camera.orientation.{axis}", f"{got}; send finite quaternion components"
        if math.sqrt(sum(q * q for q in c.orientation)) <= 1e-6:
            return "camera.orientation", "zero length; send a unit quaternion (x, y, z, w)"
        if not math.isfinite(c.vfov_rad):
            return "camera.vfov_rad", f"{c.vfov_rad}; send finite radians"
        if not 0 < c.vfov_rad < math.pi:
            return "camera.vfov_rad", f"{c.vfov_rad}; send radians between 0 and pi, both excluded"
        if not 1 <= c.viewport_height_px <= MAX_VIEWPORT_PX:
            got = c.viewport_height_px
            return "camera.viewport_height_px", f"{got}; send pixels from 1 to {MAX_VIEWPORT_PX}"
        if c.viewport_width_px != 0 and not 1 <= c.viewport_width_px <= MAX_VIEWPORT_PX:
            got = c.viewport_width_px
            return "camera.viewport_width_px", f"{got}; send pixels from 1 to {MAX_VIEWPORT_PX}"
        if not MIN_BUDGET_BYTES_PER_S <= self.budget_bytes_per_s <= MAX_BUDGET_BYTES_PER_S:
            return "budget_bytes_per_s", (
                f"{self.budget_bytes_per_s}; send bytes per second from "
                f"{MIN_BUDGET_BYTES_PER_S} to {MAX_BUDGET_BYTES_PER_S}"
            )
        return None


@dataclass(frozen=True)
class ViewRejection:
    """A view the server refused (``rigstream.v1.ViewRejected``): the stream goes on with the
    last valid view."""

    #: The field at fault (``camera.position.x``); ``""`` for the rate limit.
    field: str
    #: What is wrong and what to send instead.
    reason: str
    #: For a too-fast update: milliseconds until the next one is accepted.
    retry_after_ms: int
    #: When this client read the refusal (``time.time_ns()``).
    received_unix_ns: int = 0

    @classmethod
    def from_proto(cls, m: stream_pb2.ViewRejected) -> ViewRejection:
        """The wire message, stamped with the time now."""
        return cls(m.field, m.reason, m.retry_after_ms, time.time_ns())


@dataclass
class ViewPacer:
    """Paces view updates to at most ``per_s`` a second, newest wins.

    :meth:`offer` hands back the view to send now, or keeps it as the pending one when the
    last was sent less than ``1 / per_s`` seconds ago (replacing any pending view: the camera
    only matters where it is now). :meth:`due` hands the pending view back once its slot
    opens. Thread-safe: the caller's thread offers, the connection's sender takes.
    """

    per_s: float = VIEW_UPDATES_PER_S
    clock: Callable[[], float] = time.monotonic
    #: Views offered and not sent because a newer one replaced them while waiting.
    coalesced: int = 0
    #: Views handed out to send.
    sent: int = 0
    _pending: View | None = None
    _last_sent: float | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)

    @property
    def interval_s(self) -> float:
        """The least time between two views sent."""
        return 1.0 / self.per_s

    def offer(self, view: View) -> View | None:
        """``view`` if it may be sent now (the caller sends it), else ``None`` with ``view``
        kept as the pending one."""
        with self._lock:
            now = self.clock()
            if self._pending is None and self._slot_open(now):
                self._mark_sent(now)
                return view
            if self._pending is not None:
                self.coalesced += 1
            self._pending = view
            return None

    def due(self) -> tuple[View | None, float | None]:
        """The pending view if its slot is open (the caller sends it), and the seconds until
        the next pending view's slot opens (``None``: nothing pending)."""
        with self._lock:
            if self._pending is None:
                return None, None
            now = self.clock()
            if self._slot_open(now):
                view, self._pending = self._pending, None
                self._mark_sent(now)
                return view, None
            assert self._last_sent is not None
            return None, self._last_sent + self.interval_s - now

    def pending(self) -> View | None:
        """The view waiting for its slot, if any."""
        with self._lock:
            return self._pending

    def _slot_open(self, now: float) -> bool:
        # A microsecond early is on time: clocks in float seconds do not add up exactly, and
        # the server's burst of 5 absorbs far more.
        return self._last_sent is None or now - self._last_sent >= self.interval_s - 1e-6

    def _mark_sent(self, now: float) -> None:
        self._last_sent = now
        self.sent += 1
