/**
 * Viewer budgets on the client (docs/viewer-budgets.md): a subscriber states its camera and a
 * byte budget (`View`, the wire's `rigstream.v1.View`), and the server spends detail where that
 * camera can see it. `lookAt` builds a camera, `encodeView` the `ClientMessage{view}`,
 * `checkView` names the first field the server would refuse, and `ViewPacer` lets at most 10
 * views a second out, the newest of those set in between sent when the next slot opens, so a
 * client never meets the server's view-rate limit.
 */
import protobuf from "protobufjs/light.js";

import { descriptor } from "./proto_descriptor.js";

const ClientMessageType = protobuf.Root.fromJSON(descriptor as protobuf.INamespace).lookupType("rigstream.v1.ClientMessage");

/** The sustained view rate the server allows (a token bucket of 5, refilled at 10 a second). */
export const VIEW_UPDATES_PER_S = 10;
/** Each camera position axis lies within ± this many metres. */
export const MAX_POSITION_M = 1_000_000;
/** The largest viewport side in pixels. */
export const MAX_VIEWPORT_PX = 16_384;
/** The smallest byte budget (128 kbit/s). */
export const MIN_BUDGET_BYTES_PER_S = 16_000;
/** The largest byte budget (1 Gbit/s). */
export const MAX_BUDGET_BYTES_PER_S = 125_000_000;

/** A point or direction, metres. */
export interface Vec3 {
  x: number;
  y: number;
  z: number;
}

/** A viewer's camera, as `rigstream.v1.ViewCamera`. */
export interface ViewCamera {
  /** The eye, world metres. */
  position: Vec3;
  /** Camera to world; like glTF and three.js cameras it looks along its local -z, +y up. */
  orientation: { x: number; y: number; z: number; w: number };
  /** Vertical field of view, radians (0 < fov < π). */
  vfovRad: number;
  /** 1 to 16,384 pixels: what turns metres into pixels. */
  viewportHeightPx: number;
  /** 1 to 16,384 pixels; 0 or absent: the server takes a 16:9 aspect. */
  viewportWidthPx?: number;
}

/** What a subscriber can see and take, as `rigstream.v1.View`. */
export interface View {
  camera: ViewCamera;
  /** Everything sent counts (frames, keyframes, characters added, skeletons): 16,000 to 125,000,000. */
  budgetBytesPerS: number;
}

/** A refused view (`rigstream.v1.ViewRejected`): the stream goes on with the last valid view. */
export interface ViewRejected {
  /** The field at fault (`camera.position.x`); "" for the rate limit. */
  field: string;
  /** What is wrong and what to send instead. */
  reason: string;
  /** For a too-fast update: milliseconds until the next one is accepted. */
  retryAfterMs: number;
}

type V3 = [number, number, number];
const sub = (a: V3, b: V3): V3 => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const cross = (a: V3, b: V3): V3 => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
function unit(v: V3): V3 {
  const n = Math.hypot(v[0], v[1], v[2]);
  if (!(n > 0)) throw new RangeError(`cannot normalise the zero-length vector ${v.join(",")}`);
  return [v[0] / n, v[1] / n, v[2] / n];
}

/** The rotation whose matrix has columns `x`, `y`, `z` (Shepperd's method: the largest of four candidates). */
function quatFromBasis(x: V3, y: V3, z: V3): ViewCamera["orientation"] {
  const trace = x[0] + y[1] + z[2];
  if (trace > 0) {
    const s = 2 * Math.sqrt(trace + 1);
    return { x: (y[2] - z[1]) / s, y: (z[0] - x[2]) / s, z: (x[1] - y[0]) / s, w: s / 4 };
  }
  if (x[0] > y[1] && x[0] > z[2]) {
    const s = 2 * Math.sqrt(1 + x[0] - y[1] - z[2]);
    return { x: s / 4, y: (y[0] + x[1]) / s, z: (z[0] + x[2]) / s, w: (y[2] - z[1]) / s };
  }
  if (y[1] > z[2]) {
    const s = 2 * Math.sqrt(1 + y[1] - x[0] - z[2]);
    return { x: (y[0] + x[1]) / s, y: s / 4, z: (z[1] + y[2]) / s, w: (z[0] - x[2]) / s };
  }
  const s = 2 * Math.sqrt(1 + z[2] - x[0] - y[1]);
  return { x: (z[0] + x[2]) / s, y: (z[1] + y[2]) / s, z: s / 4, w: (x[1] - y[0]) / s };
}

/**
 * A camera at `eye` looking at `target`, `up` as near its +y as it can be; `vfovRad` the
 * vertical field of view, `heightPx` and `widthPx` the viewport. Throws a RangeError when
 * `eye` is `target` or `up` lies along the line of sight.
 */
export function lookAt(eye: V3, target: V3, up: V3 = [0, 1, 0], vfovRad = Math.PI / 3, heightPx = 1080, widthPx = 0): ViewCamera {
  const back = unit(sub(eye, target));
  const side = unit(cross(up, back));
  const trueUp = cross(back, side);
  return {
    position: { x: eye[0], y: eye[1], z: eye[2] },
    orientation: quatFromBasis(side, trueUp, back),
    vfovRad,
    viewportHeightPx: heightPx,
    viewportWidthPx: widthPx,
  };
}

/** Encodes `ClientMessage{view}`. */
export function encodeView(view: View): Uint8Array {
  return ClientMessageType.encode(ClientMessageType.fromObject({ view })).finish();
}

/**
 * The first field the server would refuse, named as `ViewRejected.field` names it, with what
 * to send; null when every field is within the documented limits. The server stays the judge:
 * this mirrors its checks, in its order, for a client that wants to know before sending.
 */
export function checkView(view: View): { field: string; reason: string } | null {
  const c = view.camera;
  for (const axis of ["x", "y", "z"] as const) {
    const got = c.position[axis];
    if (!Number.isFinite(got)) return { field: `camera.position.${axis}`, reason: `${got}; send finite metres` };
    if (Math.abs(got) > MAX_POSITION_M) return { field: `camera.position.${axis}`, reason: `${got}; send metres within ±${MAX_POSITION_M}` };
  }
  const q = c.orientation;
  for (const axis of ["x", "y", "z", "w"] as const) {
    if (!Number.isFinite(q[axis])) return { field: `camera.orientation.${axis}`, reason: `${q[axis]}; send finite quaternion components` };
  }
  if (Math.hypot(q.x, q.y, q.z, q.w) <= 1e-6) return { field: "camera.orientation", reason: "zero length; send a unit quaternion (x, y, z, w)" };
  if (!Number.isFinite(c.vfovRad)) return { field: "camera.vfov_rad", reason: `${c.vfovRad}; send finite radians` };
  if (!(c.vfovRad > 0 && c.vfovRad < Math.PI)) return { field: "camera.vfov_rad", reason: `${c.vfovRad}; send radians between 0 and π, both excluded` };
  const px = (v: number): boolean => Number.isInteger(v) && v >= 1 && v <= MAX_VIEWPORT_PX;
  if (!px(c.viewportHeightPx)) return { field: "camera.viewport_height_px", reason: `${c.viewportHeightPx}; send pixels from 1 to ${MAX_VIEWPORT_PX}` };
  const w = c.viewportWidthPx ?? 0;
  if (w !== 0 && !px(w)) return { field: "camera.viewport_width_px", reason: `${w}; send pixels from 1 to ${MAX_VIEWPORT_PX}` };
  const b = view.budgetBytesPerS;
  if (!(Number.isInteger(b) && b >= MIN_BUDGET_BYTES_PER_S && b <= MAX_BUDGET_BYTES_PER_S)) {
    return { field: "budget_bytes_per_s", reason: `${b}; send bytes per second from ${MIN_BUDGET_BYTES_PER_S} to ${MAX_BUDGET_BYTES_PER_S}` };
  }
  return null;
}

/** How a `ViewPacer` tells time and waits (injected by tests). */
export interface PacerClock {
  now(): number;
  setTimeout(f: () => void, ms: number): unknown;
  clearTimeout(handle: unknown): void;
}

const realClock: PacerClock = {
  now: () => performance.now(),
  setTimeout: (f, ms) => setTimeout(f, ms),
  clearTimeout: (h) => clearTimeout(h as ReturnType<typeof setTimeout>),
};

/**
 * Paces views to at most `perS` a second, newest wins: `offer` sends a view at once when the
 * last went out at least `1000 / perS` ms ago, else keeps it as the pending one (replacing any
 * pending view: the camera only matters where it is now) and sends it when the slot opens.
 */
export class ViewPacer {
  /** Views sent. */
  sent = 0;
  /** Views offered and never sent because a newer one replaced them while waiting. */
  coalesced = 0;
  private pendingView: View | null = null;
  private lastSentMs = -Infinity;
  private timer: unknown = null;

  constructor(
    private readonly send: (v: View) => void,
    private readonly perS = VIEW_UPDATES_PER_S,
    private readonly clock: PacerClock = realClock,
  ) {}

  /** The least time between two views sent, ms. */
  get intervalMs(): number {
    return 1000 / this.perS;
  }

  /** The view waiting for its slot, if any. */
  get pending(): View | null {
    return this.pendingView;
  }

  /** Sends `view` now if its slot is open, else when it opens (unless a newer view replaces it). */
  offer(view: View): void {
    const wait = this.lastSentMs + this.intervalMs - this.clock.now();
    if (this.pendingView === null && wait <= 0) {
      this.emit(view);
      return;
    }
    if (this.pendingView !== null) this.coalesced++;
    this.pendingView = view;
    if (this.timer === null) this.timer = this.clock.setTimeout(() => this.flush(), Math.max(0, wait));
  }

  /** Drops the pending view and its timer (the stream stopped). */
  cancel(): void {
    if (this.timer !== null) this.clock.clearTimeout(this.timer);
    this.timer = null;
    this.pendingView = null;
  }

  private flush(): void {
    this.timer = null;
    const v = this.pendingView;
    if (v === null) return;
    const wait = this.lastSentMs + this.intervalMs - this.clock.now();
    if (wait > 0) {
      this.timer = this.clock.setTimeout(() => this.flush(), wait);
      return;
    }
    this.pendingView = null;
    this.emit(v);
  }

  private emit(v: View): void {
    this.lastSentMs = this.clock.now();
    this.sent++;
    this.send(v);
  }
}
