/**
 * Review mode (`#review=<take asset hash>`): the take plays in the browser (a GLB with its
 * mesh, animation `baked` or its first; a BVH as bones) on a playhead shared through the
 * take's review room on the server (`/v1/reviews/{hash}/ws`, docs/service.md): the member
 * who drives moves it (scrub, play, speed, loop), everyone else follows, placing a playing
 * playhead by the time its move left the server. Markers with notes sit on the timeline and
 * arrive as reviewers add them. With a ghost (`&ghost=<asset hash>`: the same take before
 * cleanup, baked onto the same character without filters) the raw take plays beside it,
 * translucent, on the same playhead: the before/after overlay.
 */
import * as THREE from "three";
import { BVHLoader } from "three/addons/loaders/BVHLoader.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

import type { ControlClient } from "../src/index.js";
import { isGltf } from "./asset_library.js";

/** The shared playhead: seconds into the take, speed, playing, an optional loop range. */
export interface Playhead {
  tS: number;
  speed: number;
  playing: boolean;
  loop: [number, number] | null;
}

/** One marker of the take. */
export interface ReviewMarker {
  id: number;
  tS: number;
  note: string;
}

/** How often a driver re-sends a playing playhead, so followers stay in step (ms). */
const RESEND_MS = 250;

/** The take, its playhead and its room. */
export class ReviewMode {
  readonly root = new THREE.Group();
  private mixer: THREE.AnimationMixer | null = null;
  /** The ghost's mixer, when there is a ghost. */
  private ghostMixer: THREE.AnimationMixer | null = null;
  private action: THREE.AnimationAction | null = null;
  duration = 0;
  playhead: Playhead = { tS: 0, speed: 1, playing: false, loop: null };
  you = 0;
  driver: number | null = null;
  markers: ReviewMarker[] = [];
  lastRefused = "";
  /** Playhead messages received from the driver. */
  received = 0;
  /** Per received move, ms from the driver's send to its arrival here (the last 200). */
  readonly delivery: number[] = [];
  private ws: WebSocket | null = null;
  private lastSent = 0;

  constructor(
    private readonly client: ControlClient,
    readonly hash: string,
    private readonly onChange: () => void,
    readonly ghost: string | null = null,
  ) {}

  /** Loads the take (and its ghost) and joins its room. */
  async start(): Promise<void> {
    const take = await this.load(this.hash);
    if (take) {
      this.root.add(take.object);
      this.mixer = take.mixer;
      this.action = take.mixer.clipAction(take.clip);
      this.action.play();
      this.duration = take.clip.duration;
    }
    if (this.ghost) {
      const g = await this.load(this.ghost);
      if (g) {
        g.object.traverse((o) => {
          const m = (o as THREE.Mesh).material as THREE.Material | THREE.Material[] | undefined;
          for (const x of m ? (Array.isArray(m) ? m : [m]) : []) {
            x.transparent = true;
            x.opacity = 0.35;
            x.depthWrite = false;
            // Over the take, not behind it: where the two agree the ghost tints the body,
            // where they part it shows beside it.
            x.depthTest = false;
          }
          o.renderOrder = 1;
        });
        g.object.name = "ghost";
        this.root.add(g.object);
        g.mixer.clipAction(g.clip).play();
        this.ghostMixer = g.mixer;
      }
    }
    await this.join();
  }

  /** An asset as something to draw, its mixer and its take's clip (a GLB's `baked`, or its first). */
  private async load(hash: string): Promise<{ object: THREE.Object3D; mixer: THREE.AnimationMixer; clip: THREE.AnimationClip } | null> {
    const bytes = await this.client.assetBytes(hash);
    if (isGltf(bytes)) {
      const gltf = await new GLTFLoader().parseAsync(bytes, "");
      const clip = gltf.animations.find((a) => a.name === "baked") ?? gltf.animations[0];
      return clip ? { object: gltf.scene, mixer: new THREE.AnimationMixer(gltf.scene), clip } : null;
    }
    const bvh = new BVHLoader().parse(new TextDecoder().decode(bytes));
    const bones = bvh.skeleton.bones[0];
    if (!bones) return null;
    const group = new THREE.Group();
    group.add(bones, new THREE.SkeletonHelper(bones));
    return { object: group, mixer: new THREE.AnimationMixer(bones), clip: bvh.clip };
  }

  private async join(): Promise<void> {
    const { ticket } = await this.client.reviewTicket(this.hash);
    const ws = new WebSocket(`${this.client.base.replace(/^http/, "ws")}/v1/reviews/${this.hash}/ws?ticket=${ticket}`);
    ws.onmessage = (ev) => this.message(JSON.parse(String(ev.data)) as Record<string, unknown>);
    this.ws = ws;
    await new Promise<void>((resolve, reject) => {
      ws.onopen = () => resolve();
      ws.onerror = () => reject(new Error("the review room did not open"));
    });
  }

  private message(m: Record<string, unknown>): void {
    if (m.joined) {
      const j = m.joined as { you: number; driver: number | null; playhead: (Playhead & { serverUnixMs?: number }) | null; markers: ReviewMarker[] };
      this.you = j.you;
      this.driver = j.driver;
      this.markers = j.markers ?? [];
      if (j.playhead) this.follow(j.playhead);
    } else if ("driver" in m) {
      this.driver = (m.driver as number | null) ?? null;
    } else if (m.playhead) {
      this.received++;
      const sent = (m.playhead as { sentUnixMs?: number }).sentUnixMs;
      if (typeof sent === "number") {
        this.delivery.push(Date.now() - sent);
        if (this.delivery.length > 200) this.delivery.shift();
      }
      this.follow(m.playhead as Playhead & { serverUnixMs?: number });
    } else if (m.marker) {
      this.markers = [...this.markers, m.marker as ReviewMarker].sort((a, b) => a.tS - b.tS);
    } else if ("markerDeleted" in m) {
      this.markers = this.markers.filter((x) => x.id !== m.markerDeleted);
    } else if (m.refused) {
      this.lastRefused = String(m.refused);
    }
    this.onChange();
  }

  /** Takes the driver's playhead, moved on by the time since it left the server when playing. */
  private follow(p: Playhead & { serverUnixMs?: number }): void {
    const late = p.playing && p.serverUnixMs ? Math.max(0, (Date.now() - p.serverUnixMs) / 1000) * p.speed : 0;
    this.playhead = { tS: this.wrap(p.tS + late, p.loop), speed: p.speed, playing: p.playing, loop: p.loop };
  }

  /** Whether this member drives. */
  get driving(): boolean {
    return this.driver !== null && this.driver === this.you;
  }

  /** Asks to drive (granted when no one does; else the driver is asked to hand over). */
  drive(on = true): void {
    this.send({ drive: on });
  }

  /** Hands the wheel to another member. */
  handOver(member: number): void {
    this.send({ handOver: member });
  }

  /** A driver's change of the playhead (ignored with a note when not driving). */
  set(p: Partial<Playhead>): void {
    if (!this.driving) {
      this.lastRefused = "only the driver moves the playhead";
      return;
    }
    this.playhead = { ...this.playhead, ...p };
    this.playhead.tS = this.wrap(this.playhead.tS, this.playhead.loop);
    this.sendPlayhead();
  }

  private sendPlayhead(): void {
    this.lastSent = performance.now();
    this.send({ playhead: { ...this.playhead, sentUnixMs: Date.now() } });
  }

  private send(v: unknown): void {
    if (this.ws?.readyState === WebSocket.OPEN) this.ws.send(JSON.stringify(v));
  }

  private wrap(t: number, loop: [number, number] | null): number {
    const [a, b] = loop ?? [0, this.duration];
    if (b <= a) return Math.max(0, t);
    if (loop) return a + ((((t - a) % (b - a)) + (b - a)) % (b - a));
    return Math.min(Math.max(t, 0), this.duration);
  }

  /** Advances a playing playhead by `dt` seconds and poses the take at it. */
  update(dt: number, now: number): void {
    const p = this.playhead;
    if (p.playing) p.tS = this.wrap(p.tS + dt * p.speed, p.loop);
    if (this.mixer) this.mixer.setTime(p.tS);
    if (this.ghostMixer) this.ghostMixer.setTime(p.tS);
    if (this.driving && p.playing && now - this.lastSent >= RESEND_MS) this.sendPlayhead();
  }

  /** Adds a marker at `tS` with `note` (stored with the take; the room hears of it). */
  async addMarker(tS: number, note: string): Promise<void> {
    await this.client.addMarker(this.hash, tS, note);
  }

  stop(): void {
    this.ws?.close(1000);
    this.root.removeFromParent();
  }
}
