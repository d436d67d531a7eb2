"""Decoder of rigstream pose streams (``.rgst`` files and the per-character frames the
service streams), bit-exact with the Rust decoder in ``server/codec``.

The format is specified in ``docs/wire-format.md``. Bit parsing is sequential (Rice codes
in version-1 frames and in the crowd profile's version-3 deltas, a range coder in the other
version-2 and -3 deltas), so it runs in Python; the
dequantisation of every frame and joint at once is vectorised with numpy in float32, with
the same operations in the same order as the Rust decoder, so decoded values agree to the
bit.

Every failure is a :class:`CodecError` with a stable ``code`` shared with the other
decoders: ``truncated``, ``bad_magic``, ``unsupported_version``, ``limit_exceeded``,
``malformed``, ``out_of_sequence``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "CodecError",
    "Decoder",
    "Layout",
    "NodeLayout",
    "Stream",
    "decode_stream",
    "read_stream",
]

LAYOUT_VERSION = 2
FRAME_VERSION = 3
# Version 3's velocity weights in eighths by Rice parameter k (0..=4; from 5 on, 8).
DAMPING = (0, 2, 4, 6, 7)
FILE_VERSION = 1
MAGIC = b"RGST"
MAX_NODES = 1025
MAX_MORPH_WEIGHTS = 1024
MAX_FRAME_BYTES = 1 << 20
MAX_STREAM_FRAMES = 1 << 20
MAX_NAME_BYTES = 256
FINE_BITS = 24
ROT_BITS_RANGE = (4, 24)
MAX_ROT_UNIT = 1 << 20
RICE_ESCAPE = 16
MAX_RICE_K = 24
RICE_SAMPLE_CAP = 1 << 20
RICE_WINDOW = 8
REINDEX = 0xFFFF_FFFF
NO_PARENT = 0xFFFF
PROFILES = {0: "raw", 1: "exact", 2: "preview", 3: "crowd"}
# Version 3's Rice-coded delta kinds, which only crowd streams carry: with a gap varint (5)
# and based on the tick before (6).
RICE_DELTA, RICE_DELTA_NEXT = 5, 6

_F32 = np.float32
HALF_RANGE = _F32(0.70710677)  # 1/sqrt(2) rounded to f32
# sqrt(2) / (2^24 - 1) computed in f32, as the Rust decoder does.
FINE_STEP = _F32(_F32(2.0) * HALF_RANGE) / _F32((1 << FINE_BITS) - 1)


class CodecError(ValueError):
    """A stream or frame the decoder refuses. ``code`` names the kind of failure."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f"{code}: {message}")
        self.code = code


def _wrap(v: int) -> int:
    """Two's-complement wrap to i32, as Rust's ``wrapping_*`` arithmetic."""
    return ((v + 0x8000_0000) & 0xFFFF_FFFF) - 0x8000_0000


def _predict(x: int, v: int, k: int, damped: bool) -> int:
    """A channel's prediction: ``x + v``, in version 3 with ``v`` damped by ``k``."""
    if damped and k < 5:
        return _wrap(x + (_wrap(v * DAMPING[k]) >> 3))
    return _wrap(x + v)


def _zigzag(r: int) -> int:
    return (r << 1) if r >= 0 else ((-r) << 1) - 1


def _unzigzag(u: int) -> int:
    return (u >> 1) ^ -(u & 1)


def _f32(bits: int) -> float:
    return struct.unpack("<f", struct.pack("<I", bits))[0]


class _ByteReader:
    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0

    def remaining(self) -> int:
        return len(self.data) - self.pos

    def take(self, n: int, what: str) -> bytes:
        if n > self.remaining():
            raise CodecError("truncated", f"{what} needs more bytes than are left")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def u8(self, what: str) -> int:
        return self.take(1, what)[0]

    def u16(self, what: str) -> int:
        return int.from_bytes(self.take(2, what), "little")

    def u32(self, what: str) -> int:
        return int.from_bytes(self.take(4, what), "little")

    def f32(self, what: str) -> float:
        return _f32(self.u32(what))

    def varint(self, what: str) -> int:
        v = 0
        for i in range(10):
            b = self.u8(what)
            if i == 9 and b > 1:
                raise CodecError("malformed", f"{what}: varint overflows 64 bits")
            v |= (b & 0x7F) << (7 * i)
            if b & 0x80 == 0:
                return v
        raise CodecError("malformed", f"{what}: varint longer than 10 bytes")


class _BitReader:
    """Least-significant-bit-first reader over a payload (bit i is byte[i//8] >> i%8)."""

    def __init__(self, data: bytes) -> None:
        self.value = int.from_bytes(data, "little")
        self.total = 8 * len(data)
        self.pos = 0

    def read(self, n: int) -> int:
        if n == 0:
            return 0
        if self.pos + n > self.total:
            raise CodecError("truncated", "frame bits end early")
        v = (self.value >> self.pos) & ((1 << n) - 1)
        self.pos += n
        return v

    def rice(self, k: int) -> int:
        avail = self.total - self.pos
        full = (1 << RICE_ESCAPE) - 1
        window = (self.value >> self.pos) & full
        # Trailing ones: the lowest zero bit of the window, isolated.
        ones = RICE_ESCAPE if window == full else (~window & (window + 1)).bit_length() - 1
        ones = min(ones, avail)
        if ones >= RICE_ESCAPE:
            self.pos += RICE_ESCAPE
            return self.read(32)
        if ones == avail:
            raise CodecError("truncated", "frame bits end inside a Rice code")
        self.pos += ones + 1
        low = self.read(k)
        return (ones << k) | low

    def uvar(self) -> int:
        n = self.read(6)
        if n <= 1:
            return n
        if n > 32:
            raise CodecError("malformed", f"integer length {n} is over 32 bits")
        return (1 << (n - 1)) | self.read(n - 1)

    def finish(self) -> None:
        left = self.total - self.pos
        if left >= 8:
            raise CodecError("malformed", f"{left // 8} unused bytes after the frame payload")
        if self.value >> self.pos:
            raise CodecError("malformed", "non-zero padding bits")


def _rice_k(a: int, n: int) -> int:
    k = 0
    while k < MAX_RICE_K and (n << k) < a:
        k += 1
    return k


# Version-2 deltas: LZMA's binary range coder with static 11-bit probabilities (the chance
# of a 0, of 2048) and the residual binarisation of docs/wire-format.md.
PROB_BITS = 11
P_UNCHANGED = 1731
P_NO_ESCAPE = 2032
P_ZERO = [
    [1193, 602, 394, 233, 130, 71, 42, 25, 21, 16, 20, 41, 78, 89, 512, 1024, 1024],
    [765, 567, 381, 239, 140, 67, 31, 16, 16, 16, 46, 44, 410, 1024, 1024, 1024, 1024],
]
SPAN = (-6, 8)
P_STOP = [
    [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1558, 1810, 724, 519, 547, 512, 644, 963],
    [1024, 1024, 1024, 1024, 1024, 1024, 1251, 1879, 1925, 1635, 1024, 731, 1434, 1024, 1024],
    [50, 89, 159, 294, 551, 974, 1544, 1822, 1812, 1604, 1427, 1321, 1365, 819, 1536],
]
P_MANTISSA_ZERO = [
    [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1024, 1800, 1481, 1275, 1142, 1155, 1245, 1229],
    [1024, 1024, 1024, 1024, 1024, 1024, 1024, 1578, 1802, 1761, 1463, 683, 1536, 683, 1365],
    [1053, 1047, 1052, 1051, 1088, 1177, 1369, 1631, 1712, 1552, 1726, 878, 1593, 683, 1536],
]


def _span(d: int) -> int:
    return min(max(d, SPAN[0]), SPAN[1]) - SPAN[0]


# _SPANS[k][c] = _span(c - k) for the bit lengths c = 0..31 (k is at most MAX_RICE_K).
_SPANS = [[_span(c - k) for c in range(32)] for k in range(32)]


class _RangeReader:
    """Range decoder over a payload; bytes past its end read as zeros."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.pos = 0
        self.range = 0xFFFF_FFFF
        self.code = 0
        for _ in range(4):
            self.code = ((self.code << 8) | self._next()) & 0xFFFF_FFFF

    def _next(self) -> int:
        b = self.data[self.pos] if self.pos < len(self.data) else 0
        self.pos += 1
        return b

    def _normalize(self) -> None:
        while self.range < (1 << 24):
            self.range = (self.range << 8) & 0xFFFF_FFFF
            self.code = ((self.code << 8) | self._next()) & 0xFFFF_FFFF

    def bit(self, p0: int) -> int:
        bound = (self.range >> PROB_BITS) * p0
        if self.code >= bound:
            self.code -= bound
            self.range -= bound
            bit = 1
        else:
            self.range = bound
            bit = 0
        self._normalize()
        return bit

    def bypass(self, n: int) -> int:
        v = 0
        for _ in range(n):
            self.range >>= 1
            bit = 1 if self.code >= self.range else 0
            if bit:
                self.code -= self.range
            v = (v << 1) | bit
            self._normalize()
        return v

    def residual(self, k: int, cls: int) -> int:
        """One residual (docs/wire-format.md §5). bit() and bypass() are inlined with the
        coder state in locals: this is the decoder's hot loop."""
        data, n = self.data, len(self.data)
        rng, code, pos = self.range, self.code, self.pos
        bound = (rng >> 11) * P_ZERO[cls][k if k < 16 else 16]
        nonzero = code >= bound
        if nonzero:
            code -= bound
            rng -= bound
        else:
            rng = bound
        while rng < 0x100_0000:
            rng = (rng << 8) & 0xFFFF_FFFF
            code = ((code << 8) | (data[pos] if pos < n else 0)) & 0xFFFF_FFFF
            pos += 1
        if not nonzero:
            self.range, self.code, self.pos = rng, code, pos
            return 0
        rng >>= 1
        negative = code >= rng
        if negative:
            code -= rng
        while rng < 0x100_0000:
            rng = (rng << 8) & 0xFFFF_FFFF
            code = ((code << 8) | (data[pos] if pos < n else 0)) & 0xFFFF_FFFF
            pos += 1
        kc = k if k < 2 else 2
        stops, spans = P_STOP[kc], _SPANS[k]
        c = 1
        while c < 31:
            d = spans[c]
            bound = (rng >> 11) * stops[d]
            more = code >= bound
            if more:
                code -= bound
                rng -= bound
            else:
                rng = bound
            while rng < 0x100_0000:
                rng = (rng << 8) & 0xFFFF_FFFF
                code = ((code << 8) | (data[pos] if pos < n else 0)) & 0xFFFF_FFFF
                pos += 1
            if not more:
                break
            c += 1
        mag = 1
        if c >= 2:
            d = spans[c]
            bound = (rng >> 11) * P_MANTISSA_ZERO[kc][d]
            if code >= bound:
                code -= bound
                rng -= bound
                mag = 3
            else:
                rng = bound
                mag = 2
            while rng < 0x100_0000:
                rng = (rng << 8) & 0xFFFF_FFFF
                code = ((code << 8) | (data[pos] if pos < n else 0)) & 0xFFFF_FFFF
                pos += 1
            for _ in range(c - 2):
                rng >>= 1
                if code >= rng:
                    code -= rng
                    mag = (mag << 1) | 1
                else:
                    mag <<= 1
                while rng < 0x100_0000:
                    rng = (rng << 8) & 0xFFFF_FFFF
                    code = ((code << 8) | (data[pos] if pos < n else 0)) & 0xFFFF_FFFF
                    pos += 1
        self.range, self.code, self.pos = rng, code, pos
        return -mag if negative else mag

    def finish(self) -> None:
        end = len(self.data) + 3
        if self.pos > end:
            raise CodecError("truncated", "range-coded payload ends early")
        if self.pos < end:
            raise CodecError("malformed", f"{end - self.pos} unused bytes after the payload")
        if self.code >= self.range:
            raise CodecError("malformed", "range-coded payload is not a valid code")


class _RiceSource:
    """Version-1 delta symbols (Rice codes); residuals as zigzag values."""

    def __init__(self, r: _BitReader) -> None:
        self.r = r

    def changed(self) -> bool:
        return self.r.read(1) == 1

    def rotation_start(self, k: int) -> int | None:
        u = self.r.rice(k)
        return None if u == REINDEX else u

    def residual(self, k: int, cls: int, c: int) -> int:
        u = self.r.rice(k)
        if cls == 0 and u == REINDEX:
            raise CodecError("malformed", f"escape on channel {c}, not the first of a rotation")
        return u

    def raw(self, n: int) -> int:
        return self.r.read(n)


class _RangeSource:
    """Version-2 delta symbols (range-coded); residuals as zigzag values."""

    def __init__(self, r: _RangeReader) -> None:
        self.r = r

    def changed(self) -> bool:
        return self.r.bit(P_UNCHANGED) == 1

    def rotation_start(self, k: int) -> int | None:
        if self.r.bit(P_NO_ESCAPE):
            return None
        return _zigzag(self.r.residual(k, 0))

    def residual(self, k: int, cls: int, c: int) -> int:
        return _zigzag(self.r.residual(k, cls))

    def raw(self, n: int) -> int:
        return self.r.bypass(n)


@dataclass(frozen=True)
class NodeLayout:
    """One node of a layout (node 0 is the world transform)."""

    parent: int
    rotation: bool
    translation: bool
    scale: bool
    default: tuple[float, ...]  # t xyz, r xyzw, s xyz (as f32 values)
    default_bits: tuple[int, ...]  # the same as raw f32 bit patterns
    rot_unit: int  # residual unit in fine-grid steps
    trans_step: float
    scale_step: float

    @property
    def scalar_count(self) -> int:
        return 3 * (int(self.rotation) + int(self.translation) + int(self.scale))


@dataclass(frozen=True)
class Layout:
    """What a stream codes and how precisely (see ``docs/wire-format.md``)."""

    profile: str
    bound_m: float
    nodes: list[NodeLayout]
    morph_defaults: list[int]  # f32 bit patterns
    morph_step: float
    physics: bool
    physics_step: float

    @property
    def joint_count(self) -> int:
        return len(self.nodes) - 1

    @staticmethod
    def read(r: _ByteReader) -> Layout:
        version = r.u8("layout version")
        if version == 0 or version > LAYOUT_VERSION:
            raise CodecError(
                "unsupported_version", f"layout version {version}; this decoder reads 1..=2"
            )
        pbyte = r.u8("layout profile")
        if pbyte not in PROFILES:
            raise CodecError("malformed", f"unknown profile {pbyte}")
        profile = PROFILES[pbyte]
        bound = r.f32("layout bound")
        count = r.u16("node count")
        if count == 0 or count > MAX_NODES:
            raise CodecError("limit_exceeded", f"node count is {count}, over the limit")
        raw = profile == "raw"
        nodes: list[NodeLayout] = []
        for i in range(count):
            parent = r.u16("node parent")
            ok = parent == NO_PARENT if i == 0 else parent < i
            if not ok:
                raise CodecError("malformed", f"node {i} has parent {parent}")
            flags = r.u8("node channels")
            if flags > 7:
                raise CodecError("malformed", f"node {i}: channel flags {flags}")
            bits = tuple(r.u32("node default") for _ in range(10))
            vals = tuple(_f32(b) for b in bits)
            if any(not math.isfinite(v) for v in vals):
                raise CodecError("malformed", f"node {i}: non-finite default")
            q = np.array(vals[3:7], dtype=np.float32)
            length = float(np.sqrt(np.dot(q, q)))
            if abs(length - 1.0) > 1e-3:
                raise CodecError("malformed", f"node {i}: default rotation is not unit length")
            if version == 1:  # a power of two as rot_bits
                b = r.u8("rotation bits")
                ok_bits = ROT_BITS_RANGE[0] <= b <= ROT_BITS_RANGE[1]
                rot_unit = 0 if b == 0 else (1 << (FINE_BITS - b)) if ok_bits else -1
            else:
                rot_unit = r.u32("rotation unit")
            trans_step = r.f32("translation step")
            scale_step = r.f32("scale step")
            rot, trans, scl = bool(flags & 1), bool(flags & 2), bool(flags & 4)
            bits_ok = 1 <= rot_unit <= MAX_ROT_UNIT if rot and not raw else rot_unit == 0

            def step_ok(on: bool, s: float) -> bool:
                if on and not raw:
                    return math.isfinite(s) and s > 0.0
                return s == 0.0

            if not bits_ok or not step_ok(trans, trans_step) or not step_ok(scl, scale_step):
                raise CodecError(
                    "malformed", f"node {i}: precision fields do not match its channels"
                )
            nodes.append(
                NodeLayout(parent, rot, trans, scl, vals, bits, rot_unit, trans_step, scale_step)
            )
        morph_count = r.u16("morph count")
        if morph_count > MAX_MORPH_WEIGHTS:
            raise CodecError("limit_exceeded", f"morph weight count is {morph_count}")
        morph_step = r.f32("morph step")
        morph_defaults: list[int] = []
        for _ in range(morph_count):
            b = r.u32("morph default")
            if not math.isfinite(_f32(b)):
                raise CodecError("malformed", "non-finite morph default")
            morph_defaults.append(b)
        flag = r.u8("physics flag")
        if flag > 1:
            raise CodecError("malformed", f"physics flag {flag}")
        physics_step = r.f32("physics step")
        if raw:
            steps_ok = morph_step == 0.0 and physics_step == 0.0
        else:
            steps_ok = (
                math.isfinite(morph_step)
                and morph_step > 0.0
                and math.isfinite(physics_step)
                and physics_step > 0.0
            )
        if not steps_ok:
            raise CodecError("malformed", "morph or physics step does not fit the profile")
        return Layout(profile, bound, nodes, morph_defaults, morph_step, flag == 1, physics_step)


@dataclass
class _State:
    x: list[int]
    v: list[int]
    a: list[int]
    n: list[int]
    idx: list[int]
    active: list[bool]
    raw: list[float]

    def copy(self) -> _State:
        return _State(
            self.x[:], self.v[:], self.a[:], self.n[:], self.idx[:], self.active[:], self.raw[:]
        )


class Decoder:
    """Decodes the frames of one chain. Feed frames with :meth:`decode`; read the held
    state's grid indices with :meth:`snapshot` or decode whole files with
    :func:`decode_stream`."""

    def __init__(self, layout: Layout) -> None:
        self.layout = layout
        self.node_first: list[int] = []
        self.raw_first: list[int] = []
        s = r = 0
        for n in layout.nodes:
            self.node_first.append(s)
            self.raw_first.append(r)
            s += n.scalar_count
            r += n.scalar_count + int(n.rotation)
        self.morph_first = s
        self.raw_morph_first = r
        self.scalars = s + len(layout.morph_defaults) + int(layout.physics)
        self.raw_len = r + len(layout.morph_defaults) + int(layout.physics)
        # Groups: (first scalar, count, node with coded rotation or None).
        self.groups: list[tuple[int, int, int | None]] = []
        for i, n in enumerate(layout.nodes):
            if n.scalar_count:
                self.groups.append((self.node_first[i], n.scalar_count, i if n.rotation else None))
        for c in range(self.morph_first, self.scalars):
            self.groups.append((c, 1, None))
        self.raw = layout.profile == "raw"
        self.tick: int | None = None
        self.state = self._fresh()

    def _fresh(self) -> _State:
        m = 0 if self.raw else self.scalars
        return _State(
            [0] * m,
            [0] * m,
            [1] * m,
            [1] * m,
            [0] * len(self.layout.nodes),
            [False] * (0 if self.raw else len(self.groups)),
            [0.0] * (self.raw_len if self.raw else 0),
        )

    def decode(self, tick: int, frame: bytes) -> str:
        """Applies the frame for ``tick``; returns its kind (``keyframe``, ``delta``,
        ``raw``). On error the held frame is unchanged."""
        if len(frame) > MAX_FRAME_BYTES:
            raise CodecError("limit_exceeded", f"frame of {len(frame)} bytes")
        br = _ByteReader(frame)
        head = br.u8("frame header")
        version, kind = head >> 4, head & 0x0F
        if version == 0 or version > FRAME_VERSION:
            raise CodecError("unsupported_version", f"frame version {version}")
        if kind == 2 and self.raw:
            body = br.take(br.remaining(), "raw frame")
            if len(body) != 4 * self.raw_len:
                need = 4 * self.raw_len
                raise CodecError("malformed", f"raw frame has {len(body)} bytes; needs {need}")
            vals = np.frombuffer(body, dtype="<f4")
            bad = np.flatnonzero(~np.isfinite(vals))
            if bad.size:
                raise CodecError("malformed", f"raw value {int(bad[0])} is not finite")
            nxt = self._fresh()
            nxt.raw = vals.astype(np.float32).tolist()
            self.state, self.tick = nxt, tick
            return "raw"
        v2 = version >= 2
        if (kind == 0 or (v2 and kind == 4)) and not self.raw:
            nxt = self._fresh()
            r = _BitReader(frame[br.pos :])
            self._read_keyframe(nxt, r, fresh=kind == 4)
            r.finish()
            self._check_range(nxt)
            self.state, self.tick = nxt, tick
            return "keyframe"
        crowd = self.layout.profile == "crowd"
        rice = version >= 3 and kind in (RICE_DELTA, RICE_DELTA_NEXT) and crowd
        if ((kind == 1 or (v2 and kind == 3)) and not self.raw and not crowd) or rice:
            gap = br.varint("delta base") if kind in (1, RICE_DELTA) else 1
            base = tick - gap if gap >= 1 and gap <= tick else None
            if base is None or base != self.tick:
                raise CodecError(
                    "out_of_sequence",
                    f"delta for tick {tick} is based on tick {base}, decoder holds {self.tick}",
                )
            nxt = self.state.copy()
            if v2 and not rice:
                rr = _RangeReader(frame[br.pos :])
                self._read_delta(nxt, _RangeSource(rr), damped=version >= 3)
                rr.finish()
            else:
                r = _BitReader(frame[br.pos :])
                self._read_delta(nxt, _RiceSource(r), damped=rice)
                r.finish()
            self._check_range(nxt)
            self.state, self.tick = nxt, tick
            return "delta"
        if kind <= 2 or (v2 and kind <= 4) or (version >= 3 and kind <= RICE_DELTA_NEXT):
            raise CodecError(
                "malformed", f"frame kind {kind} does not belong to a {self.layout.profile} stream"
            )
        raise CodecError("malformed", f"unknown frame kind {kind}")

    def _read_keyframe(self, s: _State, r: _BitReader, fresh: bool) -> None:
        """A keyframe payload; a fresh one (v2 kind 4) sends only ``idx`` and ``x``."""

        def get(c: int, raw_bits: int | None) -> None:
            s.x[c] = r.read(raw_bits) if raw_bits is not None else _unzigzag(r.uvar())
            if fresh:
                return
            s.v[c] = _unzigzag(r.uvar())
            a = r.uvar()
            n = r.read(4)
            if not (1 <= n < RICE_WINDOW and a <= RICE_SAMPLE_CAP * RICE_WINDOW):
                raise CodecError("malformed", f"keyframe channel {c}: coder state a={a} n={n}")
            s.a[c], s.n[c] = a, n

        for i, node in enumerate(self.layout.nodes):
            c = self.node_first[i]
            if node.rotation:
                s.idx[i] = r.read(2)
                for _ in range(3):
                    get(c, FINE_BITS)
                    c += 1
            for _ in range(3 * (int(node.translation) + int(node.scale))):
                get(c, None)
                c += 1
        for c in range(self.morph_first, self.scalars):
            get(c, None)
        for g in range(len(s.active)):
            s.active[g] = not fresh and r.read(1) == 1

    def _update(self, s: _State, c: int, u: int) -> None:
        s.a[c] += min(u, RICE_SAMPLE_CAP)
        s.n[c] += 1
        if s.n[c] >= RICE_WINDOW:
            s.a[c] >>= 1
            s.n[c] >>= 1

    def _read_delta(self, s: _State, src: _RiceSource | _RangeSource, damped: bool) -> None:
        for g, (first, count, rot) in enumerate(self.groups):
            end = first + count
            if not s.active[g] and not src.changed():
                for c in range(first, end):
                    k = _rice_k(s.a[c], s.n[c]) if damped else 0
                    x = _predict(s.x[c], s.v[c], k, damped)
                    s.v[c] = _wrap(x - s.x[c])
                    s.x[c] = x
                continue
            moved = False
            c = first
            if rot is not None:
                k = _rice_k(s.a[c], s.n[c])
                u = src.rotation_start(k)
                if u is None:
                    idx = src.raw(2)
                    same = idx == s.idx[rot]
                    for c in range(first, first + 3):
                        x = src.raw(FINE_BITS)
                        s.v[c] = _wrap(x - s.x[c]) if same else 0
                        s.x[c] = x
                    s.idx[rot] = idx
                    moved = True
                else:
                    m = self.layout.nodes[rot].rot_unit
                    while True:
                        self._update(s, c, u)
                        moved |= u != 0
                        x = _wrap(_predict(s.x[c], s.v[c], k, damped) + _wrap(_unzigzag(u) * m))
                        s.v[c] = _wrap(x - s.x[c])
                        s.x[c] = x
                        c += 1
                        if c == first + 3:
                            break
                        k = _rice_k(s.a[c], s.n[c])
                        u = src.residual(k, 0, c)
                c = first + 3
            while c < end:
                k = _rice_k(s.a[c], s.n[c])
                u = src.residual(k, 1, c)
                self._update(s, c, u)
                moved |= u != 0
                x = _wrap(_predict(s.x[c], s.v[c], k, damped) + _unzigzag(u))
                s.v[c] = _wrap(x - s.x[c])
                s.x[c] = x
                c += 1
            s.active[g] = moved

    def _check_range(self, s: _State) -> None:
        top = (1 << FINE_BITS) - 1
        for i, node in enumerate(self.layout.nodes):
            if node.rotation:
                c = self.node_first[i]
                if any(x < 0 or x > top for x in s.x[c : c + 3]):
                    raise CodecError("malformed", f"rotation of node {i} leaves the 24-bit grid")

    def snapshot(self) -> tuple[list[int], list[int], list[float]]:
        """The held state: grid indices, dropped components, raw values."""
        if self.tick is None:
            raise CodecError("out_of_sequence", "no keyframe decoded yet")
        return self.state.x[:], self.state.idx[:], self.state.raw[:]


@dataclass
class Stream:
    """A decoded stream. Arrays are float32 with one row per frame."""

    hz: float
    profile: str
    joint_names: list[str]
    morph_names: list[str]
    parents: list[int]  # -1 for a root
    layout: Layout
    ticks: np.ndarray = field(repr=False)
    world: np.ndarray = field(repr=False)  # (frames, 10): t xyz, r xyzw, s xyz
    local: np.ndarray = field(repr=False)  # (frames, joints, 10)
    morph: np.ndarray = field(repr=False)  # (frames, morph weights)
    physics: np.ndarray = field(repr=False)  # (frames,)


def read_stream(data: bytes) -> tuple[float, list[str], list[str], Layout, list[tuple[int, bytes]]]:
    """Parses a stream file's structure: ``(hz, joint names, morph names, layout, frames)``."""
    r = _ByteReader(bytes(data))
    if r.remaining() < 4 or r.take(4, "magic") != MAGIC:
        raise CodecError("bad_magic", 'not a rigstream stream: it must start with "RGST"')
    version = r.u8("file version")
    if version == 0 or version > FILE_VERSION:
        raise CodecError("unsupported_version", f"stream file version {version}")
    hz = r.f32("hz")
    if not (math.isfinite(hz) and 0.0 < hz <= 10_000.0):
        raise CodecError("malformed", f"sample rate {hz} Hz is not in (0, 10000]")
    lists: list[list[str]] = [[], []]
    for li in range(2):
        what = "joint names" if li == 0 else "morph names"
        for _ in range(r.u16(what)):
            n = r.u16("name length")
            if n > MAX_NAME_BYTES:
                raise CodecError("limit_exceeded", f"name length is {n}, over {MAX_NAME_BYTES}")
            raw = r.take(n, "name")
            try:
                lists[li].append(raw.decode("utf-8"))
            except UnicodeDecodeError:
                raise CodecError("malformed", f"{what}: name is not UTF-8") from None
    layout_len = r.u32("layout length")
    lr = _ByteReader(r.take(layout_len, "layout"))
    layout = Layout.read(lr)
    if lr.remaining():
        raise CodecError("malformed", f"{lr.remaining()} bytes after the layout")
    if len(lists[0]) != layout.joint_count or len(lists[1]) != len(layout.morph_defaults):
        raise CodecError("malformed", "name counts do not match the layout")
    count = r.u32("frame count")
    if count > MAX_STREAM_FRAMES:
        raise CodecError("limit_exceeded", f"frame count is {count}, over {MAX_STREAM_FRAMES}")
    frames: list[tuple[int, bytes]] = []
    last: int | None = None
    for _ in range(count):
        tick = r.varint("frame tick")
        if last is not None and tick <= last:
            raise CodecError("malformed", f"frame ticks must increase: {tick} after {last}")
        last = tick
        n = r.u32("frame length")
        if n > MAX_FRAME_BYTES:
            raise CodecError("limit_exceeded", f"frame size {n} bytes")
        frames.append((tick, r.take(n, "frame")))
    if r.remaining():
        raise CodecError("malformed", f"{r.remaining()} bytes after the last frame")
    return hz, lists[0], lists[1], layout, frames


def _dequantise(dec: Decoder, xs: np.ndarray, idxs: np.ndarray, raws: np.ndarray) -> tuple:
    """Vectorised dequantisation of every frame: the formulas of docs/wire-format.md in
    float32, operation by operation."""
    layout = dec.layout
    frames = len(idxs)
    nodes = len(layout.nodes)
    out = np.zeros((frames, nodes, 10), dtype=np.float32)
    for k, node in enumerate(layout.nodes):
        out[:, k, :] = np.array(node.default_bits, dtype=np.uint32).view(np.float32)
    if dec.raw:
        for k, node in enumerate(layout.nodes):
            o = dec.raw_first[k]
            if node.rotation:
                out[:, k, 3:7] = raws[:, o : o + 4]
                o += 4
            if node.translation:
                out[:, k, 0:3] = raws[:, o : o + 3]
                o += 3
            if node.scale:
                out[:, k, 7:10] = raws[:, o : o + 3]
        m0 = dec.raw_morph_first
        m = len(layout.morph_defaults)
        morph = raws[:, m0 : m0 + m].astype(np.float32)
        physics = raws[:, m0 + m] if layout.physics else np.zeros(frames, np.float32)
        return out, morph, physics.astype(np.float32)
    xf = xs.astype(np.int32).astype(np.float32)
    for k, node in enumerate(layout.nodes):
        c = dec.node_first[k]
        if node.rotation:
            comp = xf[:, c : c + 3] * FINE_STEP - HALF_RANGE
            a, b, d = comp[:, 0], comp[:, 1], comp[:, 2]
            w = np.sqrt(np.maximum(_F32(0.0), _F32(1.0) - ((a * a + b * b) + d * d)))
            q = np.empty((frames, 4), dtype=np.float32)
            idx = idxs[:, k]
            for drop in range(4):
                sel = idx == drop
                if not sel.any():
                    continue
                kept = [i for i in range(4) if i != drop]
                q[sel, drop] = w[sel]
                for j, col in enumerate(kept):
                    q[sel, col] = comp[sel, j]
            out[:, k, 3:7] = q
            c += 3
        if node.translation:
            d0 = out[0, k, 0:3].copy()
            out[:, k, 0:3] = d0 + xf[:, c : c + 3] * _F32(node.trans_step)
            c += 3
        if node.scale:
            d0 = out[0, k, 7:10].copy()
            out[:, k, 7:10] = d0 + xf[:, c : c + 3] * _F32(node.scale_step)
    m0 = dec.morph_first
    m = len(layout.morph_defaults)
    defaults = np.array(layout.morph_defaults, dtype=np.uint32).view(np.float32)
    morph = defaults + xf[:, m0 : m0 + m] * _F32(layout.morph_step)
    if layout.physics:
        physics = _F32(0.0) + xf[:, m0 + m] * _F32(layout.physics_step)
    else:
        physics = np.zeros(frames, np.float32)
    return out, morph.astype(np.float32), physics.astype(np.float32)


def decode_stream(data: bytes) -> Stream:
    """Parses and decodes a whole stream file; raises :class:`CodecError` on bad input."""
    try:
        hz, joints, morphs, layout, frames = read_stream(data)
        dec = Decoder(layout)
        xs, idxs, raws, ticks = [], [], [], []
        for tick, frame in frames:
            dec.decode(tick, frame)
            x, idx, raw = dec.snapshot()
            xs.append(x)
            idxs.append(idx)
            raws.append(raw)
            ticks.append(tick)
    except CodecError:
        raise
    except (IndexError, ValueError, OverflowError, struct.error) as e:  # pragma: no cover
        raise CodecError("malformed", f"unexpected structure: {e}") from e
    n = len(frames)
    xa = np.array(xs, dtype=np.int64).reshape(n, 0 if dec.raw else dec.scalars)
    ia = np.array(idxs, dtype=np.int64).reshape(n, len(layout.nodes))
    ra = np.array(raws, dtype=np.float32).reshape(n, dec.raw_len if dec.raw else 0)
    nodes, morph, physics = _dequantise(dec, xa, ia, ra)
    parents = [(-1 if node.parent == 0 else node.parent - 1) for node in layout.nodes[1:]]
    return Stream(
        hz=hz,
        profile=layout.profile,
        joint_names=joints,
        morph_names=morphs,
        parents=parents,
        layout=layout,
        ticks=np.array(ticks, dtype=np.uint64),
        world=nodes[:, 0, :],
        local=nodes[:, 1:, :],
        morph=morph,
        physics=physics,
    )


def current_pose(dec: Decoder) -> tuple[np.ndarray, np.ndarray, float]:
    """The decoder's current pose: ``(nodes, morph, physics)`` with ``nodes`` of shape
    ``(1 + joints, 10)`` (node 0 the world transform; t xyz, r xyzw, s xyz), float32."""
    x, idx, raw = dec.snapshot()
    xa = np.array([x], dtype=np.int64).reshape(1, 0 if dec.raw else dec.scalars)
    ia = np.array([idx], dtype=np.int64).reshape(1, len(dec.layout.nodes))
    ra = np.array([raw], dtype=np.float32).reshape(1, dec.raw_len if dec.raw else 0)
    nodes, morph, physics = _dequantise(dec, xa, ia, ra)
    return nodes[0], morph[0], float(physics[0])


def read_layout(data: bytes) -> Layout:
    """Parses a serialised layout (``SkeletonDescription.codec_layout``)."""
    r = _ByteReader(bytes(data))
    layout = Layout.read(r)
    if r.remaining():
        raise CodecError("malformed", f"{r.remaining()} bytes after the layout")
    return layout
