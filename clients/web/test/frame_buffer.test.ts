// The viewer's frame buffer and playhead: memory and time bounds, lookups by time and tick,
// interpolation, a paused frame that stays put while the buffer fills and evicts, loop
// ranges relative to the buffer, and the stream rate chosen for crowds.
import { expect, test } from "vitest";

import type { CharacterPose, Skeleton } from "../src/index.js";
import { FrameBuffer, type IncomingFrame, blendRows, poseBytes } from "../viewer/frame_buffer.js";
import { Playback } from "../viewer/playback.js";
import { rateDivisorFor } from "../viewer/stream_rate.js";

const JOINTS = 24;
const skeleton = { parents: new Int32Array(JOINTS).fill(-1) } as unknown as Skeleton;

/** A pose whose every joint sits at x = `x`. */
function pose(id: number, x: number): CharacterPose {
  const local = new Float32Array(JOINTS * 10);
  for (let j = 0; j < JOINTS; j++) local.set([x, 0, 0, 0, 0, 0, 1, 1, 1, 1], j * 10);
  return { characterId: id, skeleton, world: Float32Array.from([0, 0, 0, 0, 0, 0, 1, 1, 1, 1]), local, morph: new Float32Array(0) };
}

/** Tick `tick` at 60 Hz with `count` characters all at x = tick. */
function frame(tick: number, count = 2): IncomingFrame {
  const characters = new Map<number, CharacterPose>();
  for (let id = 0; id < count; id++) characters.set(id, pose(id, tick));
  return { tick, simTimeS: tick / 60, characters, removed: [] };
}

const STEP = { interpolate: false, delayS: 0, stale: false };

test("the buffer holds at most its byte budget, derived from characters × joints, and keeps the newest", () => {
  const one = frame(1, 10);
  const perFrame = [...one.characters.values()].reduce((s, p) => s + poseBytes(p), 0);
  expect(perFrame).toBeGreaterThan(10 * JOINTS * 10 * 4);
  const b = new FrameBuffer({ maxBytes: perFrame * 50, maxSeconds: 1e9 });
  for (let t = 1; t <= 500; t++) b.push(frame(t, 10));
  expect(b.bytes).toBeLessThanOrEqual(perFrame * 50);
  expect(b.length).toBeGreaterThan(30);
  expect(b.length).toBeLessThan(50);
  expect(b.newest?.tick).toBe(500);
  expect(b.first?.tick).toBe(500 - b.length + 1);
  const tiny = new FrameBuffer({ maxBytes: 1, maxSeconds: 1e9 });
  tiny.push(frame(1));
  tiny.push(frame(2));
  expect(tiny.length, "the newest frame stays whatever the budget").toBe(1);
});

test("the buffer holds at most its time span", () => {
  const b = new FrameBuffer({ maxSeconds: 2 });
  for (let t = 1; t <= 600; t++) b.push(frame(t));
  expect(b.durationS).toBeLessThanOrEqual(2);
  expect(b.length).toBe(121);
});

test("frames are found by time and by tick, and a seek back starts afresh", () => {
  const b = new FrameBuffer();
  for (let t = 1; t <= 100; t++) b.push(frame(t));
  expect(b.frameAt(50.5 / 60)?.tick).toBe(50);
  expect(b.frameAt(-1)?.tick, "before the buffer: its oldest").toBe(1);
  expect(b.frameAt(1e9)?.tick).toBe(100);
  expect(b.byTick(73)?.t).toBeCloseTo(73 / 60);
  expect(b.byTick(101)).toBeUndefined();
  b.push(frame(10));
  expect(b.length).toBe(1);
});

test("a character missing from a frame keeps its pose; a removed one leaves", () => {
  const b = new FrameBuffer();
  b.push(frame(1, 3));
  const only0 = new Map([[0, pose(0, 2)]]);
  const f = b.push({ tick: 2, simTimeS: 2 / 60, characters: only0, removed: [2] });
  expect([...f.poses.keys()].sort()).toEqual([0, 1]);
  expect(f.poses.get(1)?.local[0]).toBe(1);
  expect(f.poses.get(0)?.local[0]).toBe(2);
});

test("sampling between two frames interpolates translations and keeps rotations unit", () => {
  const b = new FrameBuffer();
  b.push(frame(1));
  b.push(frame(3));
  const s = b.sample(2 / 60, true);
  expect(s?.poses.get(0)?.local[0]).toBeCloseTo(2);
  expect(b.sample(2 / 60, false)?.tick).toBe(1);
  const a = Float32Array.from([0, 0, 0, 0, 0, 0, 1, 1, 1, 1]);
  const r = Float32Array.from([0, 0, 0, 0, 0, -Math.SQRT1_2, -Math.SQRT1_2, 1, 1, 1]);
  const m = blendRows(a, r, 0.5);
  expect(Math.hypot(m[3]!, m[4]!, m[5]!, m[6]!)).toBeCloseTo(1, 6);
  expect(m[6], "the shortest path (q and -q are one rotation)").toBeGreaterThan(0.9);
});

test("regression_paused_frame_drifts_once_the_buffer_is_full", () => {
  const b = new FrameBuffer({ maxSeconds: 1 });
  const p = new Playback(b);
  for (let t = 1; t <= 120; t++) b.push(frame(t));
  p.scrub(0.5);
  const held = p.step(0.016, STEP);
  expect(held?.tick).toBe(90);
  for (let t = 121; t <= 400; t++) {
    b.push(frame(t));
    const now = p.step(0.016, STEP);
    expect(now?.tick).toBe(90);
    expect(now?.poses.get(0)?.local[0], "the same pose, not a shifted frame's").toBe(90);
  }
  expect(b.first?.tick, "the held frame left the buffer long ago").toBeGreaterThan(90);
  p.play();
  expect(p.step(0, STEP)?.tick, "play resumes from the oldest frame still held").toBe(b.first?.tick);
});

test("pausing live playback pins the frame on screen by its tick", () => {
  const b = new FrameBuffer();
  const p = new Playback(b);
  for (let t = 1; t <= 30; t++) b.push(frame(t));
  expect(p.step(0.016, STEP)?.tick).toBe(30);
  p.pause();
  for (let t = 31; t <= 90; t++) b.push(frame(t));
  expect(p.step(0.5, STEP)?.tick).toBe(30);
  expect(p.pinnedFrame?.tick).toBe(30);
});

test("the loop is off by default; turned on it spans the whole buffer, as offsets from its start", () => {
  const b = new FrameBuffer();
  const p = new Playback(b);
  expect(p.looping).toBe(false);
  expect(p.loopOffsets()).toBeNull();
  for (let t = 6001; t <= 6120; t++) b.push(frame(t));
  p.setLoop(true);
  expect(p.mode).toBe("playing");
  expect(p.loopOffsets()?.start).toBeCloseTo(0);
  expect(p.loopOffsets()?.end).toBeCloseTo(119 / 60);
  // Far from scene second 0, the playhead moves and wraps within the buffer.
  const ticks = new Set<number>();
  for (let i = 0; i < 300; i++) ticks.add(p.step(1 / 60, STEP)?.tick ?? -1);
  expect(ticks.size, "playing the loop shows every frame, it does not freeze").toBeGreaterThan(100);
  expect(Math.min(...ticks)).toBe(6001);
  expect(Math.max(...ticks), "up to the end (the last tick may fall to rounding of the playhead)").toBeGreaterThanOrEqual(6119);
  p.setLoopOffsets({ start: 0.5, end: 1 });
  const inner = new Set<number>();
  for (let i = 0; i < 200; i++) inner.add(p.step(1 / 60, STEP)?.tick ?? -1);
  expect(Math.min(...inner)).toBe(6031);
  expect(Math.max(...inner)).toBeGreaterThanOrEqual(6060);
  expect(Math.max(...inner)).toBeLessThanOrEqual(6061);
  p.goLive();
  expect(p.looping).toBe(false);
});

test("the stream is thinned to every n-th tick only for crowds", () => {
  expect(rateDivisorFor(5, 60)).toBe(1);
  expect(rateDivisorFor(50, 60)).toBe(1);
  expect(rateDivisorFor(100, 60)).toBe(2);
  expect(rateDivisorFor(200, 60)).toBe(4);
  expect(rateDivisorFor(100_000, 60)).toBe(6);
});

test("a character at a lower rate than the frames is blended between its own poses, and held where the next has not come", () => {
  // Character 0 every tick, character 1 every third tick (a view's per-character rates).
  const b = new FrameBuffer();
  const push = (tick: number): void => {
    const characters = new Map<number, CharacterPose>([[0, pose(0, tick)]]);
    if (tick % 3 === 0) characters.set(1, pose(1, tick));
    b.push({ tick, simTimeS: tick / 60, characters, removed: [] });
  };
  for (let t = 0; t <= 6; t++) push(t);
  for (const tick of [0.5, 1, 2.5, 4, 5.5]) {
    const shown = b.sample(tick / 60, true)!;
    expect(shown.poses.get(0)!.local[0]).toBeCloseTo(tick, 4);
    expect(shown.poses.get(1)!.local[0], `character 1 at tick ${tick}`).toBeCloseTo(tick, 4);
  }
  // Tick 6.5: character 1's next pose (tick 9) has not arrived: held at tick 6.
  push(7);
  expect(b.sample(6.5 / 60, true)!.poses.get(1)!.local[0]).toBeCloseTo(6, 4);
});
