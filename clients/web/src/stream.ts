/**
 * Pose streams in the browser: `FrameDecoder` turns server messages into per-character poses
 * (every joint, uncoded ones at rest), and `PoseStream` keeps a WebSocket subscription
 * alive: ticket auth, reconnect with backoff, and a resync from keyframes after a drop. A
 * stream may carry a view (`view.ts`: a camera and a byte budget) and change it with
 * `setView`, at most 10 a second, the newest winning; refusals come to `onViewRejected`.
 */
import { Decoder, type Layout, parseLayout } from "./codec.js";
import {
  type ServerMessage,
  type SkeletonDescription,
  type SubscribeRequest,
  type WireEvent,
  type WireTransform,
  decodeServerMessage,
  encodeSubscribe,
} from "./proto.js";
import { type View, ViewPacer, type ViewRejected, checkView, encodeView } from "./view.js";

/** A skeleton as the client uses it. */
export interface Skeleton {
  assetHash: string;
  names: string[];
  /** -1 for a root. */
  parents: Int32Array;
  /** 10 per joint: t xyz, r xyzw, s xyz. */
  rest: Float32Array;
  /** glTF node index per joint. */
  sourceIndex: Int32Array;
  skins: Array<{ joints: Int32Array; inverseBind: Float32Array }>;
  /** Per morph set: its node's joint, first flat weight index, target names. */
  morphSets: Array<{ joint: number; offset: number; names: string[] }>;
  morphCount: number;
  /**
   * 10 per joint: the rest pose the stream codes against (its layout's defaults), which is
   * the scene's asset after any scenario `scale` or `up_axis`; `rest` where the stream
   * codes no joint. Joints the stream leaves out are shown at this rest.
   */
  streamRest: Float32Array;
}

/** One character's pose at a tick. */
export interface CharacterPose {
  characterId: number;
  skeleton: Skeleton;
  /** 10 floats. */
  world: Float32Array;
  /** 10 per joint, every joint. */
  local: Float32Array;
  morph: Float32Array;
}

/** A decoded frame. */
export interface PoseFrame {
  tick: number;
  simTimeS: number;
  serverTimeUnixNs: number;
  receivedMs: number;
  characters: Map<number, CharacterPose>;
  events: WireEvent[];
  removed: number[];
  skippedTicks: number;
  /** Whether a character's frame was a keyframe after skipped ticks (a resync). */
  resynced: boolean;
  /** Live characters: id → the pushed sample their pose shows and when it was sent (Unix ns). */
  live: Map<number, { sequence: number; sentUnixNs: number }>;
}

function row(t: WireTransform | null | undefined, out: Float32Array, o: number): void {
  out.set([0, 0, 0, 0, 0, 0, 1, 1, 1, 1], o);
  if (t?.translation) out.set([t.translation.x, t.translation.y, t.translation.z], o);
  if (t?.rotation) out.set([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w], o + 3);
  if (t?.scale) out.set([t.scale.x, t.scale.y, t.scale.z], o + 7);
}

/** Reads a wire skeleton description. */
export function skeletonOf(d: SkeletonDescription): Skeleton {
  const n = d.joints.length;
  const rest = new Float32Array(n * 10);
  d.joints.forEach((j, i) => row(j.rest, rest, i * 10));
  let offset = 0;
  const morphSets = d.morphSets.map((m) => {
    const s = { joint: m.joint, offset, names: m.targetNames };
    offset += m.defaultWeights.length;
    return s;
  });
  return {
    assetHash: d.assetHash,
    names: d.joints.map((j) => j.name),
    parents: Int32Array.from(d.joints.map((j) => j.parent)),
    rest,
    sourceIndex: Int32Array.from(d.joints.map((j) => j.sourceIndex)),
    skins: d.skins.map((s) => ({ joints: Int32Array.from(s.joints), inverseBind: Float32Array.from(s.inverseBindMatrices) })),
    morphSets,
    morphCount: offset,
    streamRest: rest,
  };
}

/** `skeleton` with `streamRest` read from its layout's node defaults (node 0 is the world; node i + 1 is joint `coded[i]`, or joint i). */
function withStreamRest(skeleton: Skeleton, layout: Layout, coded: Int32Array | null): Skeleton {
  const streamRest = skeleton.rest.slice();
  layout.nodes.slice(1).forEach((n, i) => {
    const j = coded ? (coded[i] ?? -1) : i;
    if (j >= 0 && j < skeleton.names.length) streamRest.set(n.default, j * 10);
  });
  return { ...skeleton, streamRest };
}

/** Applies server messages; keeps one decoder per character. */
export class FrameDecoder {
  private chars = new Map<number, { skeleton: Skeleton; decoder: Decoder; coded: Int32Array | null }>();
  /** Skeletons by `skeletonId`: a stream sends each in full once, then only its id. */
  private skeletons = new Map<number, Skeleton>();
  tickRateHz = 0;

  /** Forgets every character (a new connection starts from keyframes). */
  reset(): void {
    this.chars.clear();
    this.skeletons.clear();
  }

  /** The skeleton a `characterAdded` names: read from a full description (and kept by its id), or the one this stream sent before with that id. */
  private skeletonOf(d: SkeletonDescription): Skeleton {
    const id = Number(d.skeletonId ?? 0);
    if (d.joints.length > 0 || id === 0) {
      const sk = skeletonOf(d);
      if (id !== 0) this.skeletons.set(id, sk);
      return sk;
    }
    const sk = this.skeletons.get(id);
    if (!sk) throw new Error(`characterAdded names skeleton ${id}, which this stream has not sent`);
    return sk;
  }

  /** Characters known now. */
  characterIds(): number[] {
    return [...this.chars.keys()];
  }

  /** Applies one message; returns a frame for `frame` messages, throws on a bad payload. */
  apply(m: ServerMessage, receivedMs = Date.now()): PoseFrame | null {
    if (m.message === "ack" && m.ack) {
      this.tickRateHz = m.ack.tickRateHz;
      return null;
    }
    if (m.message === "characterAdded" && m.characterAdded) {
      const a = m.characterAdded;
      const layout = parseLayout(a.skeleton.codecLayout);
      if (!layout.ok) throw layout.error;
      const coded = a.codedJoints.length > 0 ? Int32Array.from(a.codedJoints) : null;
      this.chars.set(a.characterId, {
        skeleton: withStreamRest(this.skeletonOf(a.skeleton), layout.value, coded),
        decoder: new Decoder(layout.value),
        coded,
      });
      return null;
    }
    if (m.message !== "frame" || !m.frame) return null;
    const f = m.frame;
    const characters = new Map<number, CharacterPose>();
    let keyframes = 0;
    for (const c of f.characters) {
      const ch = this.chars.get(c.characterId);
      if (!ch) continue;
      const d = ch.decoder.decode(f.tick, c.payload);
      if (!d.ok) throw d.error;
      if (d.value === "keyframe") keyframes++;
      const p = ch.decoder.pose();
      if (!p.ok) throw p.error;
      const local = ch.skeleton.streamRest.slice();
      const coded = ch.coded;
      const count = p.value.local.length / 10;
      for (let i = 0; i < count; i++) {
        const j = coded ? (coded[i] ?? 0) : i;
        local.set(p.value.local.subarray(i * 10, i * 10 + 10), j * 10);
      }
      characters.set(c.characterId, { characterId: c.characterId, skeleton: ch.skeleton, world: p.value.world, local, morph: p.value.morph });
    }
    for (const r of f.removedCharacters) this.chars.delete(r);
    return {
      tick: f.tick,
      simTimeS: f.simTimeS,
      serverTimeUnixNs: f.serverTimeUnixNs,
      receivedMs,
      characters,
      events: f.events,
      removed: f.removedCharacters,
      skippedTicks: f.skippedTicks,
      resynced: keyframes > 0 && f.skippedTicks > 0,
      live: new Map((f.live ?? []).map((m) => [m.characterId, { sequence: m.sequence, sentUnixNs: m.sentUnixNs }])),
    };
  }
}

/** What a `PoseStream` reports. */
export interface StreamStatus {
  state: "connecting" | "open" | "reconnecting" | "closed";
  reconnects: number;
  bytes: number;
  messages: number;
  closeCode?: number;
  closeReason?: string;
  /** Views sent, views a newer one replaced before their slot (`ViewPacer`), views the server refused. */
  views: { sent: number; coalesced: number; rejected: number };
  /** The server's last refusal of a view. */
  lastViewRejected?: ViewRejected;
}

/** Options of a `PoseStream`. */
export interface PoseStreamOptions {
  /**
   * `ws://host/v1/scenes/{id}/stream?ticket=…` for a fresh ticket; `attempt` counts the
   * reconnects so far, so a caller with several edges can move to the next (`edgeUrls`).
   */
  url: (attempt: number) => Promise<string>;
  request: SubscribeRequest;
  /** A first view, sent with `subscribe` (a bad one refuses the subscription: close 4400). */
  view?: View;
  onFrame: (f: PoseFrame) => void;
  onStatus?: (s: StreamStatus) => void;
  onError?: (e: Error) => void;
  /** A view the server refused; the stream goes on with the last valid one. */
  onViewRejected?: (r: ViewRejected) => void;
}

/** `ServerMessage{view_rejected}` as protobufjs reads it (the message type of proto.ts predates it). */
function viewRejectedOf(m: ServerMessage): ViewRejected | null {
  const r = (m as { viewRejected?: ViewRejected | null }).viewRejected;
  return (m.message as string) === "viewRejected" && r ? r : null;
}

/**
 * The `url` of a `PoseStream` over several edges of a cluster (`deploy/README.md`): the
 * first connection goes to the first edge, each reconnect to the next, so the stream goes on
 * through another edge when one dies. A ticket is single-use and issued per edge, so each
 * connection asks the edge it connects to (`ticket(base)`).
 */
export function edgeUrls(
  bases: readonly string[],
  sceneId: string,
  ticket: (base: string) => Promise<string>,
): (attempt: number) => Promise<string> {
  if (bases.length === 0) throw new Error("edgeUrls: give at least one edge (http://host:port)");
  return async (attempt: number) => {
    const base = (bases[attempt % bases.length] ?? bases[0] ?? "").replace(/\/$/, "");
    const t = await ticket(base);
    return `${base.replace(/^http/, "ws")}/v1/scenes/${encodeURIComponent(sceneId)}/stream?ticket=${encodeURIComponent(t)}`;
  };
}

/** Close codes after which reconnecting cannot help. */
const FINAL = new Set([1000, 4003, 4004, 4400, 4429]);

/** A pose subscription over WebSocket that reconnects (with a fresh ticket) when dropped. */
export class PoseStream {
  readonly decoder = new FrameDecoder();
  readonly status: StreamStatus = { state: "connecting", reconnects: 0, bytes: 0, messages: 0, views: { sent: 0, coalesced: 0, rejected: 0 } };
  private ws: WebSocket | null = null;
  private stopped = false;
  private backoffMs = 250;
  private readonly pacer = new ViewPacer((v) => this.sendView(v));
  /** The newest view set, and the newest within the documented limits (a reconnect subscribes with it). */
  private latestView: View | null;
  private validView: View | null;

  constructor(private readonly opts: PoseStreamOptions) {
    this.latestView = opts.view ?? null;
    this.validView = opts.view && checkView(opts.view) === null ? opts.view : null;
  }

  /** The newest view set (sent, or waiting for its slot). */
  get view(): View | null {
    return this.latestView;
  }

  /**
   * Sends a new view: at once when the last went out at least 100 ms ago, else when that slot
   * opens, replaced by any newer view set meanwhile. A refusal comes to `onViewRejected`.
   */
  setView(view: View): void {
    this.latestView = view;
    if (checkView(view) === null) this.validView = view;
    this.pacer.offer(view);
    this.status.views.coalesced = this.pacer.coalesced;
  }

  /** The subscribe message of a new connection: with the newest valid view, if any. */
  subscribeMessage(): Uint8Array {
    const req: SubscribeRequest & { view?: View } = this.validView ? { ...this.opts.request, view: this.validView } : this.opts.request;
    return encodeSubscribe(req);
  }

  private sendView(v: View): void {
    this.status.views.sent = this.pacer.sent;
    // Between connections the view is not lost: the next subscribe carries the newest valid one.
    if (this.ws?.readyState === WebSocket.OPEN) this.ws.send(new Uint8Array(encodeView(v)));
  }

  /** Connects. */
  start(): void {
    void this.connect();
  }

  /** Closes for good. */
  stop(): void {
    this.stopped = true;
    this.pacer.cancel();
    this.ws?.close(1000, "client stopped");
    this.setState("closed");
  }

  /** Drops the connection as a network failure would (it reconnects and resyncs). */
  dropConnection(): void {
    this.ws?.close(4000, "dropped by the client");
  }

  private setState(state: StreamStatus["state"]): void {
    this.status.state = state;
    this.opts.onStatus?.(this.status);
  }

  private async connect(): Promise<void> {
    if (this.stopped) return;
    let url: string;
    try {
      url = await this.opts.url(this.status.reconnects);
    } catch (e) {
      this.opts.onError?.(e as Error);
      this.retry();
      return;
    }
    const ws = new WebSocket(url);
    ws.binaryType = "arraybuffer";
    this.ws = ws;
    ws.onopen = () => {
      this.backoffMs = 250;
      this.decoder.reset();
      ws.send(new Uint8Array(this.subscribeMessage()));
      this.setState("open");
    };
    ws.onmessage = (ev: MessageEvent) => {
      if (!(ev.data instanceof ArrayBuffer)) return;
      const bytes = new Uint8Array(ev.data);
      this.status.bytes += bytes.length;
      this.status.messages++;
      try {
        const m = decodeServerMessage(bytes);
        if (m.message === "close" && m.close) {
          this.status.closeCode = m.close.code;
          this.status.closeReason = m.close.reason;
          return;
        }
        const rejected = viewRejectedOf(m);
        if (rejected) {
          this.status.views.rejected++;
          this.status.lastViewRejected = rejected;
          this.opts.onViewRejected?.(rejected);
          return;
        }
        const f = this.decoder.apply(m);
        if (f) this.opts.onFrame(f);
      } catch (e) {
        this.opts.onError?.(e as Error);
        ws.close(4000, "undecodable message");
      }
    };
    ws.onclose = (ev: CloseEvent) => {
      if (this.ws !== ws) return;
      this.status.closeCode = ev.code;
      this.status.closeReason = ev.reason;
      if (this.stopped || FINAL.has(ev.code)) {
        this.setState("closed");
        return;
      }
      this.retry();
    };
  }

  private retry(): void {
    if (this.stopped) return;
    this.status.reconnects++;
    this.setState("reconnecting");
    const wait = this.backoffMs;
    this.backoffMs = Math.min(this.backoffMs * 2, 4000);
    setTimeout(() => void this.connect(), wait);
  }
}
