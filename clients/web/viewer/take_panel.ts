/**
 * The take panel, for reviewing and cleaning mocap: curves of the selected joint over the
 * buffered frames (its local rotation's angle from identity and its angular speed, drawn
 * with uPlot), and a bake form: cleanup filters (spikes, a Butterworth low-pass, foot lock)
 * and an optional humanoid to retarget onto, baked by the server (`POST /v1/mocap/bake`,
 * docs/mocap.md) into a new asset, whose before/after figures are listed and whose file
 * (BVH, or the target's GLB with the take as animation `baked`) downloads.
 */
import uPlot from "uplot";

import type { BakeResult, ControlClient, MocapFilter } from "../src/index.js";
import type { FrameBuffer } from "./frame_buffer.js";

/** Curves are redrawn at most this often (ms): a plot of a long buffer is not free. */
const CURVE_EVERY_MS = 500;

/** The joint the curves follow. */
export interface CurveJoint {
  id: number;
  joint: number;
  name: string;
}

/** The angle (degrees) of a unit quaternion at `local[o + 3..o + 7]`. */
function angleDeg(local: ArrayLike<number>, o: number): number {
  const w = Math.min(1, Math.abs(local[o + 6] ?? 1));
  return (2 * Math.acos(w) * 180) / Math.PI;
}

/** The angle (degrees) between the rotations at `a[o + 3..]` and `b[o + 3..]`. */
function betweenDeg(a: ArrayLike<number>, b: ArrayLike<number>, o: number): number {
  let dot = 0;
  for (let k = 3; k < 7; k++) dot += (a[o + k] ?? 0) * (b[o + k] ?? 0);
  return (2 * Math.acos(Math.min(1, Math.abs(dot))) * 180) / Math.PI;
}

/** The panel's controls and what they show. */
export class TakePanel {
  private plot: uPlot | null = null;
  /** The joint the plot was made for (`id:joint`). */
  private plotted = "";
  private lastDrawn = -Infinity;
  /** The last bake's result (for tests and the console). */
  lastBake: BakeResult | null = null;
  /** Points in the curves as last drawn. */
  points = 0;

  constructor(
    private readonly el: {
      curves: HTMLElement;
      spikes: HTMLInputElement;
      butterworth: HTMLInputElement;
      cutoff: HTMLInputElement;
      footLock: HTMLInputElement;
      handLock: HTMLInputElement;
      onto: HTMLSelectElement;
      bake: HTMLButtonElement;
      out: HTMLElement;
      download: HTMLAnchorElement;
    },
    private readonly client: () => ControlClient | null,
    private readonly buffer: FrameBuffer,
    private readonly joint: () => CurveJoint | null,
    private readonly take: () => string | null,
  ) {
    el.bake.onclick = () => void this.bake().catch((e: unknown) => this.say(e instanceof Error ? e.message : String(e)));
  }

  private say(text: string): void {
    this.el.out.textContent = text;
  }

  /** Lists the tenant's glTF assets as targets to retarget onto. */
  async refreshTargets(): Promise<void> {
    const c = this.client();
    if (!c) return;
    const assets = await c.listAssets();
    const keep = this.el.onto.value;
    this.el.onto.innerHTML = "";
    this.el.onto.add(new Option("(the take's own skeleton)", ""));
    for (const a of assets.filter((a) => a.format === "glb")) this.el.onto.add(new Option(a.name, a.hash));
    this.el.onto.value = keep;
  }

  /** The filter stack the form asks for. */
  filters(): MocapFilter[] {
    const out: MocapFilter[] = [];
    if (this.el.spikes.checked) out.push({ kind: "spikes" });
    if (this.el.butterworth.checked) out.push({ kind: "butterworth", cutoff_hz: Number(this.el.cutoff.value) || 8 });
    if (this.el.footLock.checked) out.push({ kind: "foot_lock" });
    if (this.el.handLock.checked) out.push({ kind: "hand_lock" });
    return out;
  }

  /** Bakes the selected character's take with the form's filters (and target). */
  async bake(): Promise<BakeResult> {
    const c = this.client();
    const take = this.take();
    if (!c || !take) throw new Error("pick a character to bake its take");
    const onto = this.el.onto.value || undefined;
    this.say("baking…");
    const r = await c.bakeMocap({ take, onto, stack: { filters: this.filters() }, format: onto ? "glb" : "bvh" });
    this.lastBake = r;
    const lines = [`baked ${r.asset.name}: ${r.frames} frames`];
    if (r.retarget) lines.push(`retarget: ${r.retarget.bones} bones, directions within ${r.retarget.directionMaxDeg.toFixed(2)}°`);
    for (const f of r.filters) for (const g of f.figures) lines.push(`${f.filter}: ${g.name} ${g.before.toPrecision(4)} → ${g.after.toPrecision(4)}`);
    this.say(lines.join("\n"));
    await this.offerDownload(c, r);
    return r;
  }

  private async offerDownload(c: ControlClient, r: BakeResult): Promise<void> {
    const bytes = await c.assetBytes(r.asset.hash);
    if (this.el.download.href.startsWith("blob:")) URL.revokeObjectURL(this.el.download.href);
    this.el.download.href = URL.createObjectURL(new Blob([bytes]));
    this.el.download.download = r.asset.name;
    this.el.download.textContent = `download ${r.asset.name}`;
    this.el.download.style.display = "inline";
  }

  /** Redraws the curves of the selected joint (at most every `CURVE_EVERY_MS`). */
  update(now: number): void {
    if (now - this.lastDrawn < CURVE_EVERY_MS) return;
    this.lastDrawn = now;
    const j = this.joint();
    if (!j) return;
    const xs: number[] = [];
    const angles: number[] = [];
    const speeds: number[] = [];
    let prev: { t: number; local: ArrayLike<number> } | null = null;
    const o = j.joint * 10;
    for (const f of this.buffer.all()) {
      const p = f.poses.get(j.id);
      if (!p) continue;
      xs.push(f.t);
      angles.push(angleDeg(p.local, o));
      speeds.push(prev && f.t > prev.t ? betweenDeg(prev.local, p.local, o) / (f.t - prev.t) : 0);
      prev = { t: f.t, local: p.local };
    }
    this.points = xs.length;
    const data: uPlot.AlignedData = [xs, angles, speeds];
    const key = `${j.id}:${j.joint}`;
    if (this.plot && this.plotted !== key) {
      this.plot.destroy();
      this.plot = null;
    }
    this.plotted = key;
    if (!this.plot) {
      this.plot = new uPlot(
        {
          width: 280,
          height: 170,
          title: j.name,
          scales: { x: { time: false }, speed: {} },
          series: [{ label: "s" }, { label: "angle °", stroke: "#6fc3ff" }, { label: "speed °/s", stroke: "#ffd166", scale: "speed" }],
          axes: [{ stroke: "#99a" }, { stroke: "#99a" }, { scale: "speed", side: 1, stroke: "#99a" }],
        },
        data,
        this.el.curves,
      );
    } else {
      this.plot.setData(data);
    }
  }
}
