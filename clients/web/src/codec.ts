/**
 * Decoder of rigstream pose streams (`.rgst` files and the per-character frames the service
 * streams), bit-exact with the Rust decoder in `server/codec` and the Python one in
 * `clients/python`. The format is specified in `docs/wire-format.md`.
 *
 * Every f32 operation of the dequantisation goes through `Math.fround`, in the documented
 * order, so decoded values agree to the bit. No exception escapes the public functions:
 * they return `{ ok: false, error }` with a stable `error.code` (`truncated`, `bad_magic`,
 * `unsupported_version`, `limit_exceeded`, `malformed`, `out_of_sequence`).
 */

const fround = Math.fround;

export const LAYOUT_VERSION = 2;
export const FRAME_VERSION = 3;
/** Version 3's velocity weights in eighths by Rice parameter k (0..=4; from 5 on, 8). */
export const DAMPING: readonly number[] = [0, 2, 4, 6, 7];

/** A channel's prediction: `x + v`, in version 3 with `v` damped by `k` (int32 wrapping). */
export function predict(x: number, v: number, k: number, damped: boolean): number {
  if (damped && k < 5) return (x + (Math.imul(v, DAMPING[k] ?? 8) >> 3)) | 0;
  return (x + v) | 0;
}
export const FILE_VERSION = 1;
export const MAX_NODES = 1025;
export const MAX_MORPH_WEIGHTS = 1024;
export const MAX_FRAME_BYTES = 1 << 20;
export const MAX_STREAM_FRAMES = 1 << 20;
export const MAX_NAME_BYTES = 256;
const FINE_BITS = 24;
const MAX_ROT_UNIT = 1 << 20;
const RICE_ESCAPE = 16;
const MAX_RICE_K = 24;
const RICE_SAMPLE_CAP = 1 << 20;
const RICE_WINDOW = 8;
const REINDEX = 0xffffffff;
const NO_PARENT = 0xffff;
const PROFILES = ["raw", "exact", "preview", "crowd"] as const;
/** Version 3's Rice-coded delta kinds, which only crowd streams carry: with a gap varint (5) and based on the tick before (6). */
const RICE_DELTA = 5;
const RICE_DELTA_NEXT = 6;
/** A coding profile. */
export type Profile = (typeof PROFILES)[number];

const HALF_RANGE = fround(Math.SQRT1_2);
const FINE_STEP = fround(fround(2 * HALF_RANGE) / fround((1 << FINE_BITS) - 1));

/** Why a stream or frame was refused. */
export class CodecError extends Error {
  constructor(
    public readonly code: string,
    message: string,
  ) {
    super(`${code}: ${message}`);
    this.name = "CodecError";
  }
}

/** A value or the error that prevented it. */
export type Result<T> = { ok: true; value: T } | { ok: false; error: CodecError };

function guard<T>(f: () => T): Result<T> {
  try {
    return { ok: true, value: f() };
  } catch (e) {
    if (e instanceof CodecError) return { ok: false, error: e };
    return { ok: false, error: new CodecError("malformed", `unexpected structure: ${String(e)}`) };
  }
}

function unzigzag(u: number): number {
  return (u >>> 1) ^ -(u & 1);
}

class ByteReader {
  pos = 0;
  private readonly view: DataView;
  constructor(readonly bytes: Uint8Array) {
    this.view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  }
  remaining(): number {
    return this.bytes.length - this.pos;
  }
  take(n: number, what: string): Uint8Array {
    if (n > this.remaining()) throw new CodecError("truncated", `${what} needs more bytes than are left`);
    const out = this.bytes.subarray(this.pos, this.pos + n);
    this.pos += n;
    return out;
  }
  u8(what: string): number {
    this.take(1, what);
    return this.view.getUint8(this.pos - 1);
  }
  u16(what: string): number {
    this.take(2, what);
    return this.view.getUint16(this.pos - 2, true);
  }
  u32(what: string): number {
    this.take(4, what);
    return this.view.getUint32(this.pos - 4, true);
  }
  f32(what: string): number {
    this.take(4, what);
    return this.view.getFloat32(this.pos - 4, true);
  }
  varint(what: string): number {
    let v = 0;
    for (let i = 0; i < 10; i++) {
      const b = this.u8(what);
      if (i === 9 && b > 1) throw new CodecError("malformed", `${what}: varint overflows 64 bits`);
      v += (b & 0x7f) * 2 ** (7 * i);
      if ((b & 0x80) === 0) return v;
    }
    throw new CodecError("malformed", `${what}: varint longer than 10 bytes`);
  }
}

/** Least-significant-bit-first reader: bit i is `(byte[i >> 3] >> (i & 7)) & 1`. */
class BitReader {
  private pos = 0;
  private readonly total: number;
  constructor(private readonly bytes: Uint8Array) {
    this.total = bytes.length * 8;
  }
  read(n: number): number {
    if (n === 0) return 0;
    if (this.pos + n > this.total) throw new CodecError("truncated", "frame bits end early");
    let v = 0;
    let shift = 0;
    let left = n;
    let pos = this.pos;
    while (left > 0) {
      const off = pos & 7;
      const take = Math.min(8 - off, left);
      const bits = ((this.bytes[pos >>> 3] ?? 0) >>> off) & ((1 << take) - 1);
      v += bits * 2 ** shift;
      shift += take;
      pos += take;
      left -= take;
    }
    this.pos = pos;
    return v;
  }
  rice(k: number): number {
    let q = 0;
    while (q < RICE_ESCAPE && this.read(1) === 1) q++;
    if (q === RICE_ESCAPE) return this.read(32);
    return q * 2 ** k + this.read(k);
  }
  uvar(): number {
    const n = this.read(6);
    if (n <= 1) return n;
    if (n > 32) throw new CodecError("malformed", `integer length ${n} is over 32 bits`);
    return 2 ** (n - 1) + this.read(n - 1);
  }
  finish(): void {
    const left = this.total - this.pos;
    if (left >= 8) throw new CodecError("malformed", `${left >> 3} unused bytes after the frame payload`);
    if (left > 0 && this.read(left) !== 0) throw new CodecError("malformed", "non-zero padding bits");
  }
}

function riceK(a: number, n: number): number {
  let k = 0;
  while (k < MAX_RICE_K && n * 2 ** k < a) k++;
  return k;
}

// Version-2 deltas: LZMA's binary range coder with static 11-bit probabilities (the chance
// of a 0, of 2048) and the residual binarisation of docs/wire-format.md.
const PROB_BITS = 11;
const P_UNCHANGED = 1731;
const P_NO_ESCAPE = 2032;
const P_ZERO: readonly (readonly number[])[] = [[1193,602,394,233,130,71,42,25,21,16,20,41,78,89,512,1024,1024],[765,567,381,239,140,67,31,16,16,16,46,44,410,1024,1024,1024,1024]];
const SPAN_LO = -6;
const SPAN_HI = 8;
const P_STOP: readonly (readonly number[])[] = [[1024,1024,1024,1024,1024,1024,1024,1558,1810,724,519,547,512,644,963],[1024,1024,1024,1024,1024,1024,1251,1879,1925,1635,1024,731,1434,1024,1024],[50,89,159,294,551,974,1544,1822,1812,1604,1427,1321,1365,819,1536]];
const P_MANTISSA_ZERO: readonly (readonly number[])[] = [[1024,1024,1024,1024,1024,1024,1024,1024,1800,1481,1275,1142,1155,1245,1229],[1024,1024,1024,1024,1024,1024,1024,1578,1802,1761,1463,683,1536,683,1365],[1053,1047,1052,1051,1088,1177,1369,1631,1712,1552,1726,878,1593,683,1536]];

function span(d: number): number {
  return Math.min(Math.max(d, SPAN_LO), SPAN_HI) - SPAN_LO;
}

function prob(t: readonly (readonly number[])[], i: number, j: number): number {
  return t[i]?.[j] ?? 1024;
}

/** Range decoder over a payload; bytes past its end read as zeros. */
class RangeReader {
  private pos = 0;
  private range = 0xffffffff;
  private code = 0;
  constructor(private readonly bytes: Uint8Array) {
    for (let i = 0; i < 4; i++) this.code = ((this.code << 8) | this.next()) >>> 0;
  }
  private next(): number {
    const b = this.bytes[this.pos] ?? 0;
    this.pos++;
    return b;
  }
  private normalize(): void {
    while (this.range < 0x1000000) {
      this.range = (this.range << 8) >>> 0;
      this.code = ((this.code << 8) | this.next()) >>> 0;
    }
  }
  bit(p0: number): number {
    // (range >> 11) * p0 < 2^32: exact in a double.
    const bound = (this.range >>> PROB_BITS) * p0;
    let bit: number;
    if (this.code >= bound) {
      this.code -= bound;
      this.range -= bound;
      bit = 1;
    } else {
      this.range = bound;
      bit = 0;
    }
    this.normalize();
    return bit;
  }
  bypass(n: number): number {
    let v = 0;
    for (let i = 0; i < n; i++) {
      this.range = this.range >>> 1;
      const bit = this.code >= this.range ? 1 : 0;
      if (bit) this.code -= this.range;
      v = v * 2 + bit;
      this.normalize();
    }
    return v;
  }
  residual(k: number, cls: number): number {
    if (!this.bit(prob(P_ZERO, cls, Math.min(k, 16)))) return 0;
    const negative = this.bypass(1);
    const kc = Math.min(k, 2);
    let c = 1;
    while (c < 31 && this.bit(prob(P_STOP, kc, span(c - k)))) c++;
    let mag = 1;
    if (c >= 2) {
      mag = mag * 2 + this.bit(prob(P_MANTISSA_ZERO, kc, span(c - k)));
      mag = mag * 2 ** (c - 2) + this.bypass(c - 2);
    }
    return negative ? -mag : mag;
  }
  finish(): void {
    const end = this.bytes.length + 3;
    if (this.pos > end) throw new CodecError("truncated", "range-coded payload ends early");
    if (this.pos < end) throw new CodecError("malformed", `${end - this.pos} unused bytes after the payload`);
    if (this.code >= this.range) throw new CodecError("malformed", "range-coded payload is not a valid code");
  }
}

function zigzag(r: number): number {
  return r >= 0 ? r * 2 : -r * 2 - 1;
}

/** Where a delta's symbols come from: Rice codes (version 1) or the range coder (2, 3). */
interface DeltaSource {
  changed(): boolean;
  /** `null` for an escape, else the first residual's zigzag value. */
  rotationStart(k: number): number | null;
  residual(k: number, cls: number, c: number): number;
  raw(n: number): number;
}

function riceSource(r: BitReader): DeltaSource {
  return {
    changed: () => r.read(1) === 1,
    rotationStart: (k) => {
      const u = r.rice(k);
      return u === REINDEX ? null : u;
    },
    residual: (k, cls, c) => {
      const u = r.rice(k);
      if (cls === 0 && u === REINDEX) throw new CodecError("malformed", `escape on channel ${c}, not the first of a rotation`);
      return u;
    },
    raw: (n) => r.read(n),
  };
}

function rangeSource(r: RangeReader): DeltaSource {
  return {
    changed: () => r.bit(P_UNCHANGED) === 1,
    rotationStart: (k) => (r.bit(P_NO_ESCAPE) ? null : zigzag(r.residual(k, 0))),
    residual: (k, cls) => zigzag(r.residual(k, cls)),
    raw: (n) => r.bypass(n),
  };
}

/** One node of a layout (node 0 is the world transform). */
export interface NodeLayout {
  parent: number;
  rotation: boolean;
  translation: boolean;
  scale: boolean;
  /** t xyz, r xyzw, s xyz as f32 values. */
  default: Float32Array;
  /** Residual unit of the rotation in fine-grid steps (0 when not coded or raw). */
  rotUnit: number;
  transStep: number;
  scaleStep: number;
}

/** What a stream codes and how precisely. */
export interface Layout {
  profile: Profile;
  boundM: number;
  nodes: NodeLayout[];
  morphDefaults: Float32Array;
  morphStep: number;
  physics: boolean;
  physicsStep: number;
}

function scalarCount(n: NodeLayout): number {
  return 3 * (Number(n.rotation) + Number(n.translation) + Number(n.scale));
}

function readLayout(r: ByteReader): Layout {
  const version = r.u8("layout version");
  if (version === 0 || version > LAYOUT_VERSION) {
    throw new CodecError("unsupported_version", `layout version ${version}; this decoder reads 1..=2`);
  }
  const pbyte = r.u8("layout profile");
  const profile = PROFILES[pbyte];
  if (profile === undefined) throw new CodecError("malformed", `unknown profile ${pbyte}`);
  const boundM = r.f32("layout bound");
  const count = r.u16("node count");
  if (count === 0 || count > MAX_NODES) throw new CodecError("limit_exceeded", `node count is ${count}`);
  const raw = profile === "raw";
  const nodes: NodeLayout[] = [];
  for (let i = 0; i < count; i++) {
    const parent = r.u16("node parent");
    const ok = i === 0 ? parent === NO_PARENT : parent < i;
    if (!ok) throw new CodecError("malformed", `node ${i} has parent ${parent}`);
    const flags = r.u8("node channels");
    if (flags > 7) throw new CodecError("malformed", `node ${i}: channel flags ${flags}`);
    const def = new Float32Array(10);
    for (let j = 0; j < 10; j++) def[j] = r.f32("node default");
    if (def.some((v) => !Number.isFinite(v))) throw new CodecError("malformed", `node ${i}: non-finite default`);
    const [, , , qx = 0, qy = 0, qz = 0, qw = 0] = def;
    const len = Math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw);
    if (Math.abs(len - 1) > 1e-3) throw new CodecError("malformed", `node ${i}: default rotation is not unit length`);
    let rotUnit: number;
    if (version === 1) {
      // A power of two as rot_bits.
      const b = r.u8("rotation bits");
      rotUnit = b === 0 ? 0 : b >= 4 && b <= 24 ? 2 ** (FINE_BITS - b) : -1;
    } else {
      rotUnit = r.u32("rotation unit");
    }
    const transStep = r.f32("translation step");
    const scaleStep = r.f32("scale step");
    const rotation = (flags & 1) !== 0;
    const translation = (flags & 2) !== 0;
    const scale = (flags & 4) !== 0;
    const bitsOk = rotation && !raw ? rotUnit >= 1 && rotUnit <= MAX_ROT_UNIT : rotUnit === 0;
    const stepOk = (on: boolean, s: number) => (on && !raw ? Number.isFinite(s) && s > 0 : s === 0);
    if (!bitsOk || !stepOk(translation, transStep) || !stepOk(scale, scaleStep)) {
      throw new CodecError("malformed", `node ${i}: precision fields do not match its channels`);
    }
    nodes.push({ parent, rotation, translation, scale, default: def, rotUnit, transStep, scaleStep });
  }
  const morphCount = r.u16("morph count");
  if (morphCount > MAX_MORPH_WEIGHTS) throw new CodecError("limit_exceeded", `morph weight count is ${morphCount}`);
  const morphStep = r.f32("morph step");
  const morphDefaults = new Float32Array(morphCount);
  for (let j = 0; j < morphCount; j++) {
    const w = r.f32("morph default");
    if (!Number.isFinite(w)) throw new CodecError("malformed", "non-finite morph default");
    morphDefaults[j] = w;
  }
  const flag = r.u8("physics flag");
  if (flag > 1) throw new CodecError("malformed", `physics flag ${flag}`);
  const physicsStep = r.f32("physics step");
  const stepsOk = raw
    ? morphStep === 0 && physicsStep === 0
    : Number.isFinite(morphStep) && morphStep > 0 && Number.isFinite(physicsStep) && physicsStep > 0;
  if (!stepsOk) throw new CodecError("malformed", "morph or physics step does not fit the profile");
  return { profile, boundM, nodes, morphDefaults, morphStep, physics: flag === 1, physicsStep };
}

interface State {
  x: Int32Array;
  v: Int32Array;
  a: Float64Array;
  n: Float64Array;
  idx: Uint8Array;
  active: Uint8Array;
  raw: Float32Array;
}

function cloneState(s: State): State {
  return {
    x: s.x.slice(),
    v: s.v.slice(),
    a: s.a.slice(),
    n: s.n.slice(),
    idx: s.idx.slice(),
    active: s.active.slice(),
    raw: s.raw.slice(),
  };
}

/** A decoded pose. */
export interface Pose {
  /** t xyz, r xyzw, s xyz. */
  world: Float32Array;
  /** 10 values per joint, as `world`. */
  local: Float32Array;
  morph: Float32Array;
  physics: number;
}

/** Decodes the frames of one chain. */
export class Decoder {
  tick: number | null = null;
  private state: State;
  private readonly nodeFirst: number[] = [];
  private readonly rawFirst: number[] = [];
  private readonly morphFirst: number;
  private readonly rawMorphFirst: number;
  private readonly scalars: number;
  private readonly rawLen: number;
  private readonly groups: Array<[number, number, number | null]> = [];
  private readonly raw: boolean;

  constructor(readonly layout: Layout) {
    let s = 0;
    let r = 0;
    for (const n of layout.nodes) {
      this.nodeFirst.push(s);
      this.rawFirst.push(r);
      s += scalarCount(n);
      r += scalarCount(n) + Number(n.rotation);
    }
    this.morphFirst = s;
    this.rawMorphFirst = r;
    const extra = layout.morphDefaults.length + Number(layout.physics);
    this.scalars = s + extra;
    this.rawLen = r + extra;
    layout.nodes.forEach((n, i) => {
      const count = scalarCount(n);
      if (count > 0) this.groups.push([this.nodeFirst[i] ?? 0, count, n.rotation ? i : null]);
    });
    for (let c = this.morphFirst; c < this.scalars; c++) this.groups.push([c, 1, null]);
    this.raw = layout.profile === "raw";
    this.state = this.fresh();
  }

  private fresh(): State {
    const m = this.raw ? 0 : this.scalars;
    return {
      x: new Int32Array(m),
      v: new Int32Array(m),
      a: new Float64Array(m).fill(1),
      n: new Float64Array(m).fill(1),
      idx: new Uint8Array(this.layout.nodes.length),
      active: new Uint8Array(this.raw ? 0 : this.groups.length),
      raw: new Float32Array(this.raw ? this.rawLen : 0),
    };
  }

  /** Applies the frame for `tick`. On error the held frame is unchanged. */
  decode(tick: number, frame: Uint8Array): Result<"keyframe" | "delta" | "raw"> {
    return guard(() => this.decodeOrThrow(tick, frame));
  }

  private decodeOrThrow(tick: number, frame: Uint8Array): "keyframe" | "delta" | "raw" {
    if (frame.length > MAX_FRAME_BYTES) throw new CodecError("limit_exceeded", `frame of ${frame.length} bytes`);
    const br = new ByteReader(frame);
    const head = br.u8("frame header");
    const version = head >> 4;
    const kind = head & 0x0f;
    if (version === 0 || version > FRAME_VERSION) throw new CodecError("unsupported_version", `frame version ${version}`);
    if (kind === 2 && this.raw) {
      const body = br.take(br.remaining(), "raw frame");
      if (body.length !== 4 * this.rawLen) {
        throw new CodecError("malformed", `raw frame has ${body.length} bytes; needs ${4 * this.rawLen}`);
      }
      const next = this.fresh();
      const view = new DataView(body.buffer, body.byteOffset, body.byteLength);
      for (let i = 0; i < this.rawLen; i++) {
        const v = view.getFloat32(4 * i, true);
        if (!Number.isFinite(v)) throw new CodecError("malformed", `raw value ${i} is not finite`);
        next.raw[i] = v;
      }
      this.state = next;
      this.tick = tick;
      return "raw";
    }
    const v2 = version >= 2;
    if ((kind === 0 || (v2 && kind === 4)) && !this.raw) {
      const next = this.fresh();
      const r = new BitReader(frame.subarray(br.pos));
      this.readKeyframe(next, r, kind === 4);
      r.finish();
      this.checkRange(next);
      this.state = next;
      this.tick = tick;
      return "keyframe";
    }
    const crowd = this.layout.profile === "crowd";
    const rice = version >= 3 && (kind === RICE_DELTA || kind === RICE_DELTA_NEXT) && crowd;
    if (((kind === 1 || (v2 && kind === 3)) && !this.raw && !crowd) || rice) {
      const gap = kind === 1 || kind === RICE_DELTA ? br.varint("delta base") : 1;
      const base = gap >= 1 && gap <= tick ? tick - gap : null;
      if (base === null || base !== this.tick) {
        throw new CodecError("out_of_sequence", `delta for tick ${tick} is based on tick ${base}, decoder holds ${this.tick}`);
      }
      const next = cloneState(this.state);
      if (v2 && !rice) {
        const r = new RangeReader(frame.subarray(br.pos));
        this.readDelta(next, rangeSource(r), version >= 3);
        r.finish();
      } else {
        const r = new BitReader(frame.subarray(br.pos));
        this.readDelta(next, riceSource(r), rice);
        r.finish();
      }
      this.checkRange(next);
      this.state = next;
      this.tick = tick;
      return "delta";
    }
    if (kind <= 2 || (v2 && kind <= 4) || (version >= 3 && kind <= RICE_DELTA_NEXT)) throw new CodecError("malformed", `frame kind ${kind} does not belong to a ${this.layout.profile} stream`);
    throw new CodecError("malformed", `unknown frame kind ${kind}`);
  }

  /** A keyframe payload; a fresh one (version 2, kind 4) sends only `idx` and `x`. */
  private readKeyframe(s: State, r: BitReader, fresh: boolean): void {
    const get = (c: number, rawBits: number | null) => {
      s.x[c] = rawBits !== null ? r.read(rawBits) : unzigzag(r.uvar());
      if (fresh) return;
      s.v[c] = unzigzag(r.uvar());
      const a = r.uvar();
      const n = r.read(4);
      if (!(n >= 1 && n < RICE_WINDOW && a <= RICE_SAMPLE_CAP * RICE_WINDOW)) {
        throw new CodecError("malformed", `keyframe channel ${c}: coder state a=${a} n=${n}`);
      }
      s.a[c] = a;
      s.n[c] = n;
    };
    this.layout.nodes.forEach((node, i) => {
      let c = this.nodeFirst[i] ?? 0;
      if (node.rotation) {
        s.idx[i] = r.read(2);
        for (let j = 0; j < 3; j++) get(c++, FINE_BITS);
      }
      for (let j = 0; j < 3 * (Number(node.translation) + Number(node.scale)); j++) get(c++, null);
    });
    for (let c = this.morphFirst; c < this.scalars; c++) get(c, null);
    if (!fresh) for (let g = 0; g < s.active.length; g++) s.active[g] = r.read(1);
  }

  private update(s: State, c: number, u: number): void {
    let a = (s.a[c] ?? 0) + Math.min(u, RICE_SAMPLE_CAP);
    let n = (s.n[c] ?? 0) + 1;
    if (n >= RICE_WINDOW) {
      a = Math.floor(a / 2);
      n = Math.floor(n / 2);
    }
    s.a[c] = a;
    s.n[c] = n;
  }

  private readDelta(s: State, r: DeltaSource, damped: boolean): void {
    const k = (c: number) => riceK(s.a[c] ?? 0, s.n[c] ?? 0);
    const x = (c: number) => s.x[c] ?? 0;
    const v = (c: number) => s.v[c] ?? 0;
    this.groups.forEach(([first, count, rot], g) => {
      const end = first + count;
      if (!s.active[g] && !r.changed()) {
        for (let c = first; c < end; c++) {
          const nx = predict(x(c), v(c), k(c), damped);
          s.v[c] = (nx - x(c)) | 0;
          s.x[c] = nx;
        }
        return;
      }
      let moved = false;
      let c = first;
      if (rot !== null) {
        let u = r.rotationStart(k(c));
        if (u === null) {
          const idx = r.raw(2);
          const same = idx === s.idx[rot];
          for (let j = first; j < first + 3; j++) {
            const nx = r.raw(FINE_BITS);
            s.v[j] = same ? (nx - x(j)) | 0 : 0;
            s.x[j] = nx;
          }
          s.idx[rot] = idx;
          moved = true;
        } else {
          const m = this.layout.nodes[rot]?.rotUnit ?? 0;
          for (;;) {
            const kc = k(c);
            this.update(s, c, u);
            moved ||= u !== 0;
            const nx = (predict(x(c), v(c), kc, damped) + Math.imul(unzigzag(u), m)) | 0;
            s.v[c] = (nx - x(c)) | 0;
            s.x[c] = nx;
            c++;
            if (c === first + 3) break;
            u = r.residual(k(c), 0, c);
          }
        }
        c = first + 3;
      }
      for (; c < end; c++) {
        const kc = k(c);
        const u = r.residual(kc, 1, c);
        this.update(s, c, u);
        moved ||= u !== 0;
        const nx = (predict(x(c), v(c), kc, damped) + unzigzag(u)) | 0;
        s.v[c] = (nx - x(c)) | 0;
        s.x[c] = nx;
      }
      s.active[g] = moved ? 1 : 0;
    });
  }

  private checkRange(s: State): void {
    const top = (1 << FINE_BITS) - 1;
    this.layout.nodes.forEach((node, i) => {
      if (!node.rotation) return;
      const c = this.nodeFirst[i] ?? 0;
      for (let j = c; j < c + 3; j++) {
        const xv = s.x[j] ?? 0;
        if (xv < 0 || xv > top) throw new CodecError("malformed", `rotation of node ${i} leaves the 24-bit grid`);
      }
    });
  }

  /** The held pose, dequantised with the documented f32 operations. */
  pose(): Result<Pose> {
    return guard(() => {
      if (this.tick === null) throw new CodecError("out_of_sequence", "no keyframe decoded yet");
      return this.dequantise();
    });
  }

  private dequantise(): Pose {
    const { layout, state: s } = this;
    const nodes = layout.nodes;
    const all = new Float32Array(10 * nodes.length);
    nodes.forEach((node, k) => {
      const o = 10 * k;
      all.set(node.default, o);
      if (this.raw) {
        let p = this.rawFirst[k] ?? 0;
        if (node.rotation) {
          all.set(s.raw.subarray(p, p + 4), o + 3);
          p += 4;
        }
        if (node.translation) {
          all.set(s.raw.subarray(p, p + 3), o);
          p += 3;
        }
        if (node.scale) all.set(s.raw.subarray(p, p + 3), o + 7);
        return;
      }
      let c = this.nodeFirst[k] ?? 0;
      if (node.rotation) {
        const comp = [0, 1, 2].map((j) => fround(fround(fround(s.x[c + j] ?? 0) * FINE_STEP) - HALF_RANGE));
        const [a = 0, b = 0, d = 0] = comp;
        const sum = fround(fround(fround(a * a) + fround(b * b)) + fround(d * d));
        const w = fround(Math.sqrt(Math.max(0, fround(1 - sum))));
        const drop = s.idx[k] ?? 0;
        let j = 0;
        for (let i = 0; i < 4; i++) all[o + 3 + i] = i === drop ? w : (comp[j++] ?? 0);
        c += 3;
      }
      const lin = (at: number, step: number) => {
        for (let i = 0; i < 3; i++) {
          all[o + at + i] = fround((all[o + at + i] ?? 0) + fround(fround(s.x[c + i] ?? 0) * step));
        }
        c += 3;
      };
      if (node.translation) lin(0, fround(node.transStep));
      if (node.scale) lin(7, fround(node.scaleStep));
    });
    const m = layout.morphDefaults.length;
    const morph = new Float32Array(m);
    let physics = 0;
    if (this.raw) {
      morph.set(s.raw.subarray(this.rawMorphFirst, this.rawMorphFirst + m));
      physics = layout.physics ? (s.raw[this.rawMorphFirst + m] ?? 0) : 0;
    } else {
      const step = fround(layout.morphStep);
      for (let i = 0; i < m; i++) {
        morph[i] = fround((layout.morphDefaults[i] ?? 0) + fround(fround(s.x[this.morphFirst + i] ?? 0) * step));
      }
      if (layout.physics) {
        physics = fround(0 + fround(fround(s.x[this.morphFirst + m] ?? 0) * fround(layout.physicsStep)));
      }
    }
    return { world: all.slice(0, 10), local: all.slice(10), morph, physics };
  }
}

/** A decoded stream file. */
export interface Stream {
  hz: number;
  profile: Profile;
  jointNames: string[];
  morphNames: string[];
  /** Parent joint index, -1 for a root. */
  parents: number[];
  layout: Layout;
  ticks: number[];
  poses: Pose[];
}

function readStreamOrThrow(bytes: Uint8Array): Stream {
  const r = new ByteReader(bytes);
  const magic = r.remaining() >= 4 ? r.take(4, "magic") : null;
  if (magic === null || String.fromCharCode(...magic) !== "RGST") {
    throw new CodecError("bad_magic", 'not a rigstream stream: it must start with "RGST"');
  }
  const version = r.u8("file version");
  if (version === 0 || version > FILE_VERSION) throw new CodecError("unsupported_version", `stream file version ${version}`);
  const hz = r.f32("hz");
  if (!(Number.isFinite(hz) && hz > 0 && hz <= 10_000)) throw new CodecError("malformed", `sample rate ${hz} Hz is not in (0, 10000]`);
  const lists: string[][] = [[], []];
  const utf8 = new TextDecoder("utf-8", { fatal: true });
  for (let li = 0; li < 2; li++) {
    const what = li === 0 ? "joint names" : "morph names";
    const count = r.u16(what);
    for (let i = 0; i < count; i++) {
      const n = r.u16("name length");
      if (n > MAX_NAME_BYTES) throw new CodecError("limit_exceeded", `name length is ${n}, over ${MAX_NAME_BYTES}`);
      const raw = r.take(n, "name");
      try {
        lists[li]?.push(utf8.decode(raw));
      } catch {
        throw new CodecError("malformed", `${what}: name is not UTF-8`);
      }
    }
  }
  const [jointNames = [], morphNames = []] = lists;
  const layoutLen = r.u32("layout length");
  const lr = new ByteReader(r.take(layoutLen, "layout"));
  const layout = readLayout(lr);
  if (lr.remaining() !== 0) throw new CodecError("malformed", `${lr.remaining()} bytes after the layout`);
  if (jointNames.length !== layout.nodes.length - 1 || morphNames.length !== layout.morphDefaults.length) {
    throw new CodecError("malformed", "name counts do not match the layout");
  }
  const count = r.u32("frame count");
  if (count > MAX_STREAM_FRAMES) throw new CodecError("limit_exceeded", `frame count is ${count}, over ${MAX_STREAM_FRAMES}`);
  const frames: Array<[number, Uint8Array]> = [];
  let last: number | null = null;
  for (let i = 0; i < count; i++) {
    const tick = r.varint("frame tick");
    if (last !== null && tick <= last) throw new CodecError("malformed", `frame ticks must increase: ${tick} after ${last}`);
    last = tick;
    const n = r.u32("frame length");
    if (n > MAX_FRAME_BYTES) throw new CodecError("limit_exceeded", `frame size ${n} bytes`);
    frames.push([tick, r.take(n, "frame")]);
  }
  if (r.remaining() !== 0) throw new CodecError("malformed", `${r.remaining()} bytes after the last frame`);
  const dec = new Decoder(layout);
  const poses: Pose[] = [];
  for (const [tick, frame] of frames) {
    const d = dec.decode(tick, frame);
    if (!d.ok) throw d.error;
    const p = dec.pose();
    if (!p.ok) throw p.error;
    poses.push(p.value);
  }
  const parents = layout.nodes.slice(1).map((n) => (n.parent === 0 ? -1 : n.parent - 1));
  return { hz, profile: layout.profile, jointNames, morphNames, parents, layout, ticks: frames.map((f) => f[0]), poses };
}

/** Parses a serialised layout (`SkeletonDescription.codecLayout` on the wire). */
export function parseLayout(bytes: Uint8Array): Result<Layout> {
  return guard(() => {
    const r = new ByteReader(bytes);
    const layout = readLayout(r);
    if (r.remaining() !== 0) throw new CodecError("malformed", `${r.remaining()} bytes after the layout`);
    return layout;
  });
}

/** Parses and decodes a whole stream file. */
export function decodeStream(bytes: Uint8Array): Result<Stream> {
  return guard(() => readStreamOrThrow(bytes));
}
