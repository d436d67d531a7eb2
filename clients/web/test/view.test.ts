// Views without a server: `lookAt`'s pose, the wire messages (`ClientMessage{view}` and a
// subscribe's first view), the mirror of the server's checks, the pacer's coalescing at ≤ 10 a
// second, and a PoseStream over a fake WebSocket sending views and reporting refusals.
import protobuf from "protobufjs/light.js";
import { afterEach, beforeEach, expect, test, vi } from "vitest";

import { type PacerClock, PoseStream, type View, ViewPacer, type ViewRejected, checkView, encodeView, lookAt } from "../src/index.js";
import { descriptor } from "../src/proto_descriptor.js";

const root = protobuf.Root.fromJSON(descriptor as protobuf.INamespace);
const ClientMessage = root.lookupType("rigstream.v1.ClientMessage");
const ServerMessage = root.lookupType("rigstream.v1.ServerMessage");
const asObject = (bytes: Uint8Array): Record<string, unknown> => ClientMessage.toObject(ClientMessage.decode(bytes), { longs: Number, defaults: true, oneofs: true }) as Record<string, unknown>;

function rotate(q: { x: number; y: number; z: number; w: number }, v: [number, number, number]): [number, number, number] {
  const { x, y, z, w } = q;
  const [a, b, c] = v;
  return [
    (1 - 2 * (y * y + z * z)) * a + 2 * (x * y - z * w) * b + 2 * (x * z + y * w) * c,
    2 * (x * y + z * w) * a + (1 - 2 * (x * x + z * z)) * b + 2 * (y * z - x * w) * c,
    2 * (x * z - y * w) * a + 2 * (y * z + x * w) * b + (1 - 2 * (x * x + y * y)) * c,
  ];
}

/** `v` as it reads back from the wire (its camera's floats are float32 there). */
function f32(v: View): View {
  const round = <T extends object>(o: T): T => Object.fromEntries(Object.entries(o).map(([k, x]) => [k, Math.fround(x as number)])) as T;
  const c = v.camera;
  return { camera: { ...c, position: round(c.position), orientation: round(c.orientation), vfovRad: Math.fround(c.vfovRad) }, budgetBytesPerS: v.budgetBytesPerS };
}

const view = (x = 0, budget = 250_000): View => ({ camera: lookAt([x, 2, 8], [0, 1, 0], [0, 1, 0], 1, 720, 1280), budgetBytesPerS: budget });

test.each([
  [[0, 2, 8], [0, 1, 0]],
  [[5, 1.7, -3], [-2, 0.5, 4]],
  [[0, 0, -10], [0, 0, 0]],
  [[3, 40, 0.1], [0, 0, 0]],
] as Array<[[number, number, number], [number, number, number]]>)("lookAt from %j to %j looks along -z with +y up", (eye, target) => {
  const cam = lookAt(eye, target, [0, 1, 0], 0.9, 720, 1280);
  const q = cam.orientation;
  expect(Math.hypot(q.x, q.y, q.z, q.w)).toBeCloseTo(1, 12);
  const d = [target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]];
  const n = Math.hypot(d[0]!, d[1]!, d[2]!);
  const fwd = rotate(q, [0, 0, -1]);
  fwd.forEach((f, i) => expect(f).toBeCloseTo(d[i]! / n, 9));
  expect(Math.abs(rotate(q, [1, 0, 0])[1])).toBeLessThan(1e-9);
  expect(rotate(q, [0, 1, 0])[1]).toBeGreaterThan(0);
  expect(cam.position).toEqual({ x: eye[0], y: eye[1], z: eye[2] });
  expect([cam.vfovRad, cam.viewportHeightPx, cam.viewportWidthPx]).toEqual([0.9, 720, 1280]);
  expect(() => lookAt(eye, eye)).toThrow(/zero-length/);
});

test("a view encodes as ClientMessage.view and as a subscribe's first view", () => {
  const v: View = { camera: { position: { x: 1, y: 2, z: 3 }, orientation: { x: 0, y: 0, z: 0, w: 1 }, vfovRad: 1, viewportHeightPx: 1080, viewportWidthPx: 1920 }, budgetBytesPerS: 250_000 };
  const m = asObject(encodeView(v));
  expect(m.message).toBe("view");
  expect(m.view).toEqual(v);
  // Field numbers as the proto says: ClientMessage.view = 3, budget = 2 (varint), camera = 1.
  const bytes = encodeView(v);
  expect(bytes[0]).toBe((3 << 3) | 2);
  const stream = new PoseStream({ url: async () => "", request: { sceneId: "sc_1", profile: "PROFILE_PREVIEW" }, view: v, onFrame: () => {} });
  const sub = asObject(stream.subscribeMessage()) as { subscribe: { sceneId: string; view: View } };
  expect(sub.subscribe.sceneId).toBe("sc_1");
  expect(sub.subscribe.view).toEqual(v);
  const plain = new PoseStream({ url: async () => "", request: { sceneId: "sc_1" }, onFrame: () => {} });
  expect((asObject(plain.subscribeMessage()) as { subscribe: { view?: View | null } }).subscribe.view ?? null).toBeNull();
  // A NaN goes out as it is: the server is the judge and names the field.
  const nan = asObject(encodeView({ ...v, camera: { ...v.camera, position: { x: NaN, y: 0, z: 0 } } })) as { view: View };
  expect(nan.view.camera.position.x).toBeNaN();
});

test("checkView names the field the server would refuse, in its order", () => {
  const good = view();
  expect(checkView(good)).toBeNull();
  const field = (c: Partial<View["camera"]>, budget = good.budgetBytesPerS): string | null => checkView({ camera: { ...good.camera, ...c }, budgetBytesPerS: budget })?.field ?? null;
  expect(field({ position: { x: 0, y: NaN, z: 0 } })).toBe("camera.position.y");
  expect(field({ position: { x: 2e6, y: 0, z: 0 } })).toBe("camera.position.x");
  expect(field({ orientation: { x: 0, y: 0, z: Infinity, w: 1 } })).toBe("camera.orientation.z");
  expect(field({ orientation: { x: 0, y: 0, z: 0, w: 0 } })).toBe("camera.orientation");
  expect(field({ vfovRad: 0 })).toBe("camera.vfov_rad");
  expect(field({ vfovRad: Math.PI })).toBe("camera.vfov_rad");
  expect(field({ viewportHeightPx: 0 })).toBe("camera.viewport_height_px");
  expect(field({ viewportWidthPx: 0 })).toBeNull();
  expect(field({ viewportWidthPx: 20_000 })).toBe("camera.viewport_width_px");
  expect(field({}, 15_999)).toBe("budget_bytes_per_s");
  expect(field({}, 125_000_001)).toBe("budget_bytes_per_s");
  expect(field({ position: { x: NaN, y: 0, z: 0 } }, 0)).toBe("camera.position.x");
});

/** A clock and timers under the test's hand. */
function fakeClock(): PacerClock & { advance(ms: number): void } {
  let t = 1000;
  let timers: Array<{ at: number; f: () => void; id: number }> = [];
  let ids = 0;
  return {
    now: () => t,
    setTimeout: (f, ms) => {
      timers.push({ at: t + ms, f, id: ++ids });
      return ids;
    },
    clearTimeout: (h) => {
      timers = timers.filter((x) => x.id !== h);
    },
    advance(ms: number) {
      const end = t + ms;
      for (;;) {
        timers.sort((a, b) => a.at - b.at);
        const next = timers[0];
        if (!next || next.at > end) break;
        timers.shift();
        t = next.at;
        next.f();
      }
      t = end;
    },
  };
}

test("the pacer sends the first view at once and the newest of a burst at the next slot", () => {
  const clock = fakeClock();
  const sent: Array<[number, View]> = [];
  const pacer = new ViewPacer((v) => sent.push([clock.now(), v]), 10, clock);
  const vs = [0, 1, 2, 3, 4].map((x) => view(x));
  pacer.offer(vs[0]!);
  clock.advance(20);
  pacer.offer(vs[1]!);
  clock.advance(20);
  pacer.offer(vs[2]!);
  expect(pacer.pending).toBe(vs[2]);
  expect(pacer.coalesced).toBe(1);
  clock.advance(59);
  expect(sent.length).toBe(1);
  clock.advance(1);
  expect(sent.map(([t, v]) => [t - 1000, v])).toEqual([
    [0, vs[0]],
    [100, vs[2]],
  ]);
  clock.advance(500);
  pacer.offer(vs[3]!);
  expect(sent.at(-1)?.[1]).toBe(vs[3]);
  pacer.offer(vs[4]!);
  pacer.cancel();
  clock.advance(500);
  expect(sent.length).toBe(3);
  expect(pacer.sent).toBe(3);
});

test("views set at 100 a second leave at most 10 in any second and the server's bucket never runs dry", () => {
  const clock = fakeClock();
  const times: number[] = [];
  let last: View | null = null;
  const pacer = new ViewPacer((v) => {
    times.push(clock.now());
    last = v;
  }, 10, clock);
  const vs = Array.from({ length: 300 }, (_, i) => view(i * 0.01));
  for (const v of vs) {
    pacer.offer(v);
    clock.advance(10);
  }
  clock.advance(200);
  expect(last).toBe(vs.at(-1));
  for (let i = 1; i < times.length; i++) expect(times[i]! - times[i - 1]!).toBeGreaterThanOrEqual(100);
  expect(times.length).toBeGreaterThanOrEqual(29);
  expect(times.length).toBeLessThanOrEqual(31);
  expect(pacer.coalesced + pacer.sent).toBe(vs.length);
  // The server's token bucket (5, refilled at 10 a second) over the same times.
  let tokens = 5;
  let at = times[0]!;
  for (const t of times) {
    tokens = Math.min(5, tokens + ((t - at) / 1000) * 10);
    at = t;
    expect(tokens).toBeGreaterThanOrEqual(1 - 1e-9);
    tokens -= 1;
  }
});

/** A WebSocket that records what the client sends and lets the test play the server. */
class FakeSocket {
  static readonly OPEN = 1;
  static last: FakeSocket | null = null;
  readyState = 0;
  binaryType = "";
  sent: Uint8Array[] = [];
  onopen: (() => void) | null = null;
  onmessage: ((ev: { data: ArrayBuffer }) => void) | null = null;
  onclose: ((ev: { code: number; reason: string }) => void) | null = null;
  constructor(readonly url: string) {
    FakeSocket.last = this;
  }
  send(b: Uint8Array): void {
    this.sent.push(b);
  }
  close(): void {
    this.readyState = 3;
  }
  open(): void {
    this.readyState = FakeSocket.OPEN;
    this.onopen?.();
  }
  receive(m: Record<string, unknown>): void {
    const bytes = ServerMessage.encode(ServerMessage.fromObject(m)).finish();
    this.onmessage?.({ data: bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength) as ArrayBuffer });
  }
}

beforeEach(() => {
  vi.useFakeTimers({ toFake: ["setTimeout", "clearTimeout", "Date", "performance"] });
  vi.stubGlobal("WebSocket", FakeSocket);
});
afterEach(() => {
  vi.unstubAllGlobals();
  vi.useRealTimers();
});

test("a PoseStream sends its views paced on the socket and reports refusals without closing", async () => {
  const rejected: ViewRejected[] = [];
  const frames: number[] = [];
  const stream = new PoseStream({ url: async () => "ws://x/v1/scenes/sc_1/stream", request: { sceneId: "sc_1" }, view: view(0), onFrame: (f) => frames.push(f.tick), onViewRejected: (r) => rejected.push(r) });
  stream.start();
  await vi.advanceTimersByTimeAsync(0);
  const ws = FakeSocket.last!;
  ws.open();
  expect(ws.sent.map((b) => asObject(b).message)).toEqual(["subscribe"]);
  // 30 views at 60 a second (one per animation frame): the first at once, then one per 100 ms.
  for (let i = 1; i <= 30; i++) {
    stream.setView(view(i));
    await vi.advanceTimersByTimeAsync(1000 / 60);
  }
  await vi.advanceTimersByTimeAsync(200);
  const views = ws.sent.slice(1).map((b) => asObject(b) as { message: string; view: View });
  expect(views.every((m) => m.message === "view")).toBe(true);
  expect(views.length).toBeGreaterThanOrEqual(5);
  expect(views.length).toBeLessThanOrEqual(7);
  expect(views.at(-1)?.view).toEqual(f32(view(30)));
  expect(stream.status.views.sent).toBe(views.length);
  expect(stream.status.views.sent + stream.status.views.coalesced).toBe(30);
  // A refusal is reported; a frame after it still arrives.
  ws.receive({ viewRejected: { field: "camera.position.x", reason: "camera.position.x is NaN; send finite metres" } });
  ws.receive({ frame: { sceneId: "sc_1", tick: 7 } });
  expect(rejected).toEqual([{ field: "camera.position.x", reason: "camera.position.x is NaN; send finite metres", retryAfterMs: 0 }]);
  expect(stream.status.views.rejected).toBe(1);
  expect(stream.status.lastViewRejected?.field).toBe("camera.position.x");
  expect(frames).toEqual([7]);
  expect(stream.status.state).toBe("open");
  // A reconnect subscribes with the newest valid view, not a bad one set after it.
  stream.setView({ ...view(31), camera: { ...view(31).camera, vfovRad: 0 } });
  expect(checkView(stream.view!)?.field).toBe("camera.vfov_rad");
  const again = asObject(stream.subscribeMessage()) as { subscribe: { view: View } };
  expect(again.subscribe.view).toEqual(f32(view(30)));
  stream.stop();
});
