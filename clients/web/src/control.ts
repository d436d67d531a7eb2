/** The JSON control API (`/v1/…`, proto3 JSON) as the viewer uses it. */

/** A scene as listed. */
export interface SceneInfo {
  id: string;
  name: string;
  tickRateHz: number;
  tick: string;
  paused: boolean;
  characterCount: number;
}

/** An error the server answered with. */
export class ApiError extends Error {
  constructor(
    readonly status: number,
    readonly code: string,
    message: string,
  ) {
    super(message);
  }
}

/** Calls the control API with a bearer token. */
/** One asset as `GET /v1/assets` lists it. */
export interface AssetSummary {
  hash: string;
  name: string;
  format: string;
  clips?: string[];
}

/** One cleanup filter (docs/mocap.md): `{kind: "butterworth", cutoff_hz: 8}` and the like. */
export type MocapFilter = { kind: string } & Record<string, unknown>;

/** The body of `POST /v1/mocap/bake`. */
export interface BakeRequest {
  take: string;
  clip?: string;
  rateHz?: number;
  onto?: string;
  boneMap?: Record<string, string>;
  sourceBoneMap?: Record<string, string>;
  stack?: { filters: MocapFilter[]; report_cutoff_hz?: number };
  /** `bvh` (the default) or `glb` (the target's GLB with the take as animation `baked`). */
  format?: "bvh" | "glb";
}

/** What a bake stored and measured. */
export interface BakeResult {
  asset: AssetSummary;
  retarget: { onto: string; bones: number; directionMaxDeg: number; legScale: number } | null;
  frames: number;
  filters: Array<{ filter: string; figures: Array<{ name: string; before: number; after: number }> }>;
}

export class ControlClient {
  constructor(
    readonly base: string,
    private readonly token: string,
  ) {}

  private async call<T>(method: string, path: string, body?: unknown): Promise<T> {
    const init: RequestInit = { method, headers: { authorization: `Bearer ${this.token}` } };
    if (body !== undefined) {
      init.body = JSON.stringify(body);
      (init.headers as Record<string, string>)["content-type"] = "application/json";
    }
    const r = await fetch(`${this.base}${path}`, init);
    const text = await r.text();
    const v = text ? (JSON.parse(text) as unknown) : {};
    if (!r.ok) {
      const e = (v as { error?: { status?: string; message?: string } }).error;
      throw new ApiError(r.status, e?.status ?? "UNKNOWN", e?.message ?? text);
    }
    return v as T;
  }

  /** Scenes of the token's tenant. */
  async listScenes(): Promise<SceneInfo[]> {
    return (await this.call<{ scenes?: SceneInfo[] }>("GET", "/v1/scenes")).scenes ?? [];
  }

  /** One scene. */
  getScene(id: string): Promise<SceneInfo> {
    return this.call("GET", `/v1/scenes/${id}`);
  }

  /** The scene's state now (characters' poses, digest, the scenario camera if any). */
  state(id: string): Promise<{
    tick: string;
    /** Every character: its id (a decimal string, as proto3 JSON writes 64-bit ints) and its scenario name ("" when spawned through the API). */
    characters?: Array<{ characterId?: string; name?: string }>;
    scenarioCamera?: { position?: { x?: number; y?: number; z?: number }; target?: { x?: number; y?: number; z?: number }; fovYDeg?: number };
  }> {
    return this.call("GET", `/v1/scenes/${id}/state`);
  }

  /** Pause (true) or resume (false). */
  pause(id: string, paused: boolean): Promise<unknown> {
    return this.call("POST", `/v1/scenes/${id}/control`, { pause: paused });
  }

  /** Advance a paused scene. */
  step(id: string, ticks: number): Promise<unknown> {
    return this.call("POST", `/v1/scenes/${id}/control`, { step: ticks });
  }

  /** Seek to a tick (back: rebuilt and replayed by the server). */
  seek(id: string, tick: number): Promise<unknown> {
    return this.call("POST", `/v1/scenes/${id}/control`, { seekTick: String(tick) });
  }

  /** Controller commands (proto3 JSON `Command`s). */
  commands(id: string, commands: unknown[]): Promise<unknown> {
    return this.call("POST", `/v1/scenes/${id}/commands`, { commands });
  }

  /** The tenant's assets (name, content hash, format, clips). */
  async listAssets(): Promise<AssetSummary[]> {
    return (await this.call<{ assets?: AssetSummary[] }>("GET", "/v1/assets")).assets ?? [];
  }

  /**
   * Bakes a take (docs/mocap.md): an asset's clip, optionally retargeted onto a humanoid
   * asset, through a filter stack, stored as a new asset (`POST /v1/mocap/bake`).
   */
  bakeMocap(req: BakeRequest): Promise<BakeResult> {
    return this.call("POST", "/v1/mocap/bake", req);
  }

  /** A single-use ticket for a take's review room (`/v1/reviews/{hash}/ws`). */
  reviewTicket(hash: string): Promise<{ ticket: string }> {
    return this.call("POST", `/v1/reviews/${hash}/tickets`, {});
  }

  /** Adds a marker with a note to a take's timeline. */
  addMarker(hash: string, tS: number, note: string): Promise<{ id: number; tS: number; note: string }> {
    return this.call("POST", `/v1/assets/${hash}/markers`, { tS, note });
  }

  /** A single-use WebSocket ticket for the scene. */
  async ticket(id: string): Promise<string> {
    return (await this.call<{ ticket: string }>("POST", `/v1/scenes/${id}/tickets`, {})).ticket;
  }

  /** An asset's bytes by content hash. */
  async assetBytes(hash: string): Promise<ArrayBuffer> {
    const r = await fetch(`${this.base}/v1/assets/${hash}`, { headers: { authorization: `Bearer ${this.token}` } });
    if (!r.ok) throw new ApiError(r.status, "ASSET", `asset ${hash}: HTTP ${r.status}`);
    return r.arrayBuffer();
  }

  /** A server-rendered frame as a blob (PNG or JPEG). */
  async frame(id: string, query: Record<string, string | number>, format: "png" | "jpg" = "png"): Promise<Blob> {
    const q = new URLSearchParams(Object.entries(query).map(([k, v]) => [k, String(v)]));
    const r = await fetch(`${this.base}/v1/scenes/${id}/frame.${format}?${q}`, { headers: { authorization: `Bearer ${this.token}` } });
    if (!r.ok) throw new ApiError(r.status, "RENDER", await r.text());
    return r.blob();
  }
}
