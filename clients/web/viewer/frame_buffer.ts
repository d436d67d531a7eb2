/**
 * The viewer's buffer of received frames: every character's latest pose at each received
 * tick, in tick order, bounded by memory and by time. Frames are found by simulation time
 * (playback) or by tick (a pinned frame); a frame leaves only from the old end, so a frame
 * held by reference stays what it was whatever arrives after it.
 */
import type { CharacterPose } from "../src/index.js";

/** One received tick: every character's pose as of that tick. */
export interface BufferedFrame {
  readonly tick: number;
  /** Simulation seconds. */
  readonly t: number;
  /** Characters that did not come with this tick carry their previous pose. */
  readonly poses: ReadonlyMap<number, CharacterPose>;
  /** The tick each character's pose arrived with (this tick, or an earlier one for a carried pose). */
  readonly since: ReadonlyMap<number, number>;
  /** Estimated heap bytes this frame added (see `FrameBuffer`). */
  readonly bytes: number;
}

/** What the view draws: a tick and the poses at it (interpolated or as received). */
export interface Shown {
  tick: number;
  poses: ReadonlyMap<number, CharacterPose>;
}

/** The part of a decoded frame the buffer keeps. */
export interface IncomingFrame {
  tick: number;
  simTimeS: number;
  characters: ReadonlyMap<number, CharacterPose>;
  removed: readonly number[];
}

/** Limits of a `FrameBuffer`. */
export interface FrameBufferLimits {
  /** Estimated heap bytes held at most. */
  maxBytes: number;
  /** Simulation seconds between the oldest and the newest frame at most. */
  maxSeconds: number;
}

/**
 * 256 MiB. A Fox pose (24 joints) is about 1.6 KiB with its arrays, so a 200-Fox crowd costs
 * about 330 KiB a frame: about 800 frames, 55 s of its 15 Hz stream (`rateDivisorFor`). The
 * 5-character demo scene, about 8 KiB a frame, reaches the time cap first.
 */
export const DEFAULT_MAX_BYTES = 256 * 1024 * 1024;
/** Ten minutes of simulation. */
export const DEFAULT_MAX_SECONDS = 600;

/** A typed array's header and its ArrayBuffer, beside its elements (an estimate for V8). */
const TYPED_ARRAY_OVERHEAD = 160;
/** The pose object itself. */
const POSE_OBJECT_BYTES = 64;
/** One entry of a frame's `poses` map. */
const MAP_ENTRY_BYTES = 48;
/** The frame object and its map's header. */
const FRAME_OBJECT_BYTES = 160;

/** The heap bytes of one decoded pose: its three float arrays (local, world, morph) and the object. */
export function poseBytes(p: CharacterPose): number {
  return (p.local.length + p.world.length + p.morph.length) * 4 + 3 * TYPED_ARRAY_OVERHEAD + POSE_OBJECT_BYTES;
}

/**
 * Received frames in tick order, bounded by `maxBytes` (estimated: each pose is counted in
 * the frame it arrived with, every frame pays a map entry per character, so the cost grows
 * as characters × joints) and by `maxSeconds`. The oldest frames leave first; the newest
 * always stays. A seek back (time going backwards) starts the buffer afresh.
 */
export class FrameBuffer {
  /** `frames[head..]` are live; the front is compacted away in batches, not shifted per frame. */
  private frames: BufferedFrame[] = [];
  private head = 0;
  private heldBytes = 0;
  readonly limits: FrameBufferLimits;

  constructor(limits: Partial<FrameBufferLimits> = {}) {
    this.limits = { maxBytes: limits.maxBytes ?? DEFAULT_MAX_BYTES, maxSeconds: limits.maxSeconds ?? DEFAULT_MAX_SECONDS };
  }

  /** Frames held. */
  get length(): number {
    return this.frames.length - this.head;
  }

  /** Estimated heap bytes held. */
  get bytes(): number {
    return this.heldBytes;
  }

  /** The oldest frame held. */
  get first(): BufferedFrame | undefined {
    return this.frames[this.head];
  }

  /** The newest frame held. */
  get newest(): BufferedFrame | undefined {
    return this.frames[this.frames.length - 1];
  }

  /** Simulation seconds from the oldest to the newest frame. */
  get durationS(): number {
    return (this.newest?.t ?? 0) - (this.first?.t ?? 0);
  }

  /** Forgets every frame. */
  clear(): void {
    this.frames = [];
    this.head = 0;
    this.heldBytes = 0;
  }

  /** Appends a received frame (characters it lacks keep their pose; removed ones leave), then evicts to the limits. */
  push(f: IncomingFrame): BufferedFrame {
    const last = this.newest;
    if (last && f.simTimeS < last.t) this.clear();
    const poses = new Map(this.newest?.poses ?? []);
    const since = new Map(this.newest?.since ?? []);
    for (const r of f.removed) {
      poses.delete(r);
      since.delete(r);
    }
    let bytes = FRAME_OBJECT_BYTES + poses.size * 2 * MAP_ENTRY_BYTES;
    for (const [id, p] of f.characters) {
      if (!poses.has(id)) bytes += 2 * MAP_ENTRY_BYTES;
      poses.set(id, p);
      since.set(id, f.tick);
      bytes += poseBytes(p);
    }
    const frame: BufferedFrame = { tick: f.tick, t: f.simTimeS, poses, since, bytes };
    this.frames.push(frame);
    this.heldBytes += bytes;
    this.evict();
    return frame;
  }

  /** The live frames, oldest first (a copy of the list; the frames are shared). */
  all(): BufferedFrame[] {
    return this.frames.slice(this.head);
  }

  /** Drops the oldest frames until the buffer is within its limits (the newest stays). */
  private evict(): void {
    const newestT = this.newest?.t ?? 0;
    while (this.length > 1) {
      const oldest = this.frames[this.head];
      if (!oldest || (this.heldBytes <= this.limits.maxBytes && newestT - oldest.t <= this.limits.maxSeconds)) break;
      this.heldBytes -= oldest.bytes;
      this.frames[this.head] = undefined as unknown as BufferedFrame;
      this.head++;
    }
    if (this.head > 1024 && this.head * 2 > this.frames.length) {
      this.frames = this.frames.slice(this.head);
      this.head = 0;
    }
  }

  /** The index (into `frames`) of the last frame at or before `t`, or the first frame's. */
  private indexAt(t: number): number {
    let lo = this.head;
    let hi = this.frames.length - 1;
    if (hi < lo || (this.frames[lo]?.t ?? 0) > t) return lo;
    while (lo < hi) {
      const mid = (lo + hi + 1) >> 1;
      if ((this.frames[mid]?.t ?? 0) <= t) lo = mid;
      else hi = mid - 1;
    }
    return lo;
  }

  /** The last frame at or before `t` (the oldest when `t` is before it). */
  frameAt(t: number): BufferedFrame | undefined {
    return this.frames[this.indexAt(t)];
  }

  /** The frame of exactly `tick`, if held. */
  byTick(tick: number): BufferedFrame | undefined {
    let lo = this.head;
    let hi = this.frames.length - 1;
    while (lo <= hi) {
      const mid = (lo + hi) >> 1;
      const f = this.frames[mid];
      if (!f) return undefined;
      if (f.tick === tick) return f;
      if (f.tick < tick) lo = mid + 1;
      else hi = mid - 1;
    }
    return undefined;
  }

  /**
   * The poses at `t`: between two received frames blended (`interpolate`), else the last
   * frame at or before `t`. The tick is the nearer frame's. Each character is blended between
   * its own received poses: one that comes at a lower rate than the frames (a view's
   * per-character rates) is blended from the tick its pose in `a` arrived with towards its
   * next received pose, looked for up to `SLOWEST_GAP_TICKS` ticks ahead, and held where that
   * has not arrived yet.
   */
  sample(t: number, interpolate: boolean): Shown | null {
    const i = this.indexAt(t);
    const a = this.frames[i];
    if (!a) return null;
    const b = this.frames[i + 1];
    if (!b || !interpolate || b.t <= a.t) return a;
    // On `a`'s own time characters that came with it show as they came; a held one blends.
    const s = Math.min(Math.max((t - a.t) / (b.t - a.t), 0), 1);
    const tick = a.tick + s * (b.tick - a.tick);
    const poses = new Map<number, CharacterPose>();
    let blended = false;
    for (const [id, pa] of a.poses) {
      const from = a.since.get(id) ?? a.tick;
      const next = this.nextPose(i + 1, id, from);
      const pb = next && blendPartner(next.frame.poses, id, pa);
      const k = next ? Math.min((tick - from) / (next.tick - from), 1) : 0;
      blended ||= Boolean(pb) && k > 0;
      poses.set(id, pb && k > 0 ? blendPose(pa, pb, k) : pa);
    }
    // Nothing to blend (every pose exactly as received): the frame itself, so a held frame is not posed again.
    if (!blended) return a;
    return { tick: s < 0.5 ? a.tick : b.tick, poses };
  }

  /** The first frame from index `j` on whose pose of `id` arrived after tick `from`, within `SLOWEST_GAP_TICKS` of it. */
  private nextPose(j: number, id: number, from: number): { frame: BufferedFrame; tick: number } | null {
    for (; j < this.frames.length; j++) {
      const f = this.frames[j];
      if (!f || f.tick - from > SLOWEST_GAP_TICKS) return null;
      const at = f.since.get(id);
      if (at === undefined) return null;
      if (at > from) return { frame: f, tick: at };
    }
    return null;
  }
}

/**
 * The longest gap between two received poses of one character that is blended across: the
 * slowest tier's rate divisor (docs/viewer-budgets.md: 10 Hz at a 60 Hz tick). A longer one
 * is held (a character that left the view and came back).
 */
export const SLOWEST_GAP_TICKS = 6;

const lerp = (a: Float32Array, b: Float32Array, s: number): Float32Array => {
  const out = new Float32Array(a.length);
  for (let i = 0; i < a.length; i++) out[i] = (a[i] ?? 0) + ((b[i] ?? 0) - (a[i] ?? 0)) * s;
  return out;
};

/** Transform rows (t xyz, r xyzw, s xyz) blended: lerp t and s, nlerp r on the shortest path. */
export function blendRows(a: Float32Array, b: Float32Array, s: number): Float32Array {
  const out = lerp(a, b, s);
  for (let o = 0; o + 10 <= a.length; o += 10) {
    const dot = (a[o + 3] ?? 0) * (b[o + 3] ?? 0) + (a[o + 4] ?? 0) * (b[o + 4] ?? 0) + (a[o + 5] ?? 0) * (b[o + 5] ?? 0) + (a[o + 6] ?? 0) * (b[o + 6] ?? 0);
    const sign = dot < 0 ? -1 : 1;
    let n = 0;
    for (let k = 3; k < 7; k++) {
      out[o + k] = (a[o + k] ?? 0) * (1 - s) + sign * (b[o + k] ?? 0) * s;
      n += (out[o + k] ?? 0) ** 2;
    }
    n = Math.sqrt(n) || 1;
    for (let k = 3; k < 7; k++) out[o + k] = (out[o + k] ?? 0) / n;
  }
  return out;
}

/** `pa` blended towards `pb` by `s`. */
function blendPose(pa: CharacterPose, pb: CharacterPose, s: number): CharacterPose {
  return { ...pa, world: blendRows(pa.world, pb.world, s), local: blendRows(pa.local, pb.local, s), morph: lerp(pa.morph, pb.morph, s) };
}

/** Every character of `a` blended towards its pose in `b` by `s` (as in `a` where `b` lacks it). */
export function blendPoses(a: ReadonlyMap<number, CharacterPose>, b: ReadonlyMap<number, CharacterPose>, s: number): Map<number, CharacterPose> {
  const poses = new Map<number, CharacterPose>();
  for (const [id, pa] of a) {
    const pb = blendPartner(b, id, pa);
    poses.set(id, pb ? blendPose(pa, pb, s) : pa);
  }
  return poses;
}

/** `b`'s pose of `id` when it can blend with `pa` (the same skeleton's sizes), else none. */
function blendPartner(b: ReadonlyMap<number, CharacterPose>, id: number, pa: CharacterPose): CharacterPose | undefined {
  const pb = b.get(id);
  if (!pb || pb === pa || pb.local.length !== pa.local.length || pb.morph.length !== pa.morph.length) return undefined;
  return pb;
}
