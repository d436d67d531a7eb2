/**
 * Playback over the frame buffer: live (just behind the newest frame), playing (a playhead
 * in simulation seconds at a speed, optionally looping a range) or paused (one frame pinned
 * by reference, so the view stays on that tick whatever arrives or leaves the buffer).
 */
import type { BufferedFrame, FrameBuffer, Shown } from "./frame_buffer.js";

/** How the playhead moves. */
export type PlaybackMode = "live" | "playing" | "paused";

/** A loop range as seconds after the buffer's oldest frame. */
export interface LoopOffsets {
  start: number;
  end: number;
}

/** What a `Playback.step` needs from the view. */
export interface StepOptions {
  /** Blend between received frames. */
  interpolate: boolean;
  /** How far behind the newest frame live playback stays (one tick when interpolating). */
  delayS: number;
  /** No frame arrived for a while (a paused scene): live shows the newest as it is. */
  stale: boolean;
}

/** The playhead over a `FrameBuffer`. */
export class Playback {
  /** Live until paused, scrubbed or looped. */
  mode: PlaybackMode = "live";
  /** The playhead in simulation seconds (live and playing). */
  time = 0;
  /** Playing speed, simulation seconds per wall second. */
  speed = 1;
  /** The frame a paused view shows; held by reference so eviction cannot move it. */
  private pinned: BufferedFrame | null = null;
  /** The loop range in simulation seconds (null: loop off); clamped to the buffer as it moves. */
  private range: { start: number; end: number } | null = null;

  constructor(private readonly buffer: FrameBuffer) {}

  /** The paused frame, if paused on one. */
  get pinnedFrame(): BufferedFrame | null {
    return this.mode === "paused" ? this.pinned : null;
  }

  /** Whether a loop range is set. */
  get looping(): boolean {
    return this.range !== null;
  }

  /** Holds the frame at the playhead (the last received at or before it). */
  pause(): void {
    this.pinAt(this.time);
  }

  /** Plays on from the paused frame (or from the playhead when live). */
  play(): void {
    if (this.mode === "paused" && this.pinned) this.time = this.pinned.t;
    this.mode = "playing";
    this.pinned = null;
  }

  /** Follows the newest frame again; the loop turns off. */
  goLive(): void {
    this.mode = "live";
    this.pinned = null;
    this.range = null;
  }

  /** Pauses on the frame at `fraction` (0: oldest, 1: newest) of the buffer. */
  scrub(fraction: number): void {
    const first = this.buffer.first?.t ?? 0;
    this.pinAt(first + this.buffer.durationS * Math.min(Math.max(fraction, 0), 1));
  }

  /** Where the playhead is in the buffer, 0 (oldest) to 1 (newest). */
  fraction(): number {
    const d = this.buffer.durationS;
    if (d <= 0) return 1;
    const t = this.mode === "paused" && this.pinned ? this.pinned.t : this.time;
    return Math.min(Math.max((t - (this.buffer.first?.t ?? 0)) / d, 0), 1);
  }

  /**
   * Loop on: the range is the whole buffer as it is now, and live playback starts playing
   * it from its start (paused stays paused). Off: the range is dropped.
   */
  setLoop(on: boolean): void {
    const first = this.buffer.first;
    const newest = this.buffer.newest;
    if (!on || !first || !newest) {
      this.range = null;
      return;
    }
    this.range = { start: first.t, end: newest.t };
    if (this.mode === "live") {
      this.mode = "playing";
      this.time = first.t;
    }
  }

  /** The loop range as seconds after the buffer's oldest frame (clamped to the buffer), or null when off. */
  loopOffsets(): LoopOffsets | null {
    if (!this.range) return null;
    const first = this.buffer.first?.t ?? 0;
    const d = this.buffer.durationS;
    const at = (t: number) => Math.min(Math.max(t - first, 0), d);
    return { start: at(this.range.start), end: at(this.range.end) };
  }

  /** Sets the loop range as seconds after the buffer's oldest frame (an end before the start is the start). */
  setLoopOffsets(o: LoopOffsets): void {
    const first = this.buffer.first?.t ?? 0;
    const start = first + Math.max(o.start, 0);
    this.range = { start, end: Math.max(first + o.end, start) };
  }

  /** Advances the playhead by `dtS` wall seconds; what to show (null: nothing received yet). */
  step(dtS: number, o: StepOptions): Shown | null {
    const first = this.buffer.first;
    const newest = this.buffer.newest;
    if (!first || !newest) return this.pinnedFrame;
    switch (this.mode) {
      case "paused":
        this.pinned ??= newest;
        return this.pinned;
      case "live":
        this.time = o.stale ? newest.t : Math.max(first.t, newest.t - o.delayS);
        break;
      case "playing":
        this.time = this.advance(this.time + dtS * this.speed, first.t, newest.t);
        break;
    }
    return this.buffer.sample(this.time, o.interpolate);
  }

  /** A playing playhead kept in the buffer: wrapped to the loop's start past either end of the range, else clamped. */
  private advance(t: number, first: number, newest: number): number {
    if (this.range) {
      const lo = Math.min(Math.max(this.range.start, first), newest);
      const hi = Math.min(Math.max(this.range.end, lo), newest);
      if (hi > lo && (t > hi || t < lo)) return lo;
      if (hi <= lo) return lo;
      return t;
    }
    return Math.min(Math.max(t, first), newest);
  }

  private pinAt(t: number): void {
    this.mode = "paused";
    this.pinned = this.buffer.frameAt(t) ?? null;
    if (this.pinned) this.time = this.pinned.t;
  }
}
