// End to end: the real `rigstream serve` with its demo scene, the built viewer it serves at
// /viewer/, and Debian's chromium (headless, WebGL2 in SwiftShader) driven by playwright-core.
// Checks the characters move, a morph changes the mesh, a dropped connection resyncs, picking
// a character focuses the camera on it, the server-rendered stream shows in the page (lit and
// toon), for a paused scene at one tick, one camera, flat unlit shading the browser's
// silhouette matches the server-rendered one (IoU ≥ 0.97), a viewer with a view budget streams
// what its camera sees (nothing once it turns away from every character), and a crowd of 200
// Foxes of one asset loads with one glTF parse and draws (its load and frame times are printed),
// and a BVH take, which has no mesh, is drawn as bones whose joints can be hovered and picked.
// Screenshots and figures go to target/e2e-artifacts/.
import { type ChildProcess, spawn } from "node:child_process";
import { mkdirSync, mkdtempSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join } from "node:path";
import { createInterface } from "node:readline";
import { fileURLToPath } from "node:url";

import { type BrowserContext, type Page, chromium } from "playwright-core";
import { afterAll, beforeAll, expect, test } from "vitest";

const here = dirname(fileURLToPath(import.meta.url));
const repo = join(here, "..", "..", "..", "..");
const artifacts = join(repo, "target", "e2e-artifacts");
const bin = process.env.RIGSTREAM_BIN ?? join(repo, "target", "debug", "rigstream");
const chromiumPath = process.env.CHROMIUM ?? "/usr/bin/chromium";

let server: ChildProcess;
let http = "";
let token = "";
let sceneId = "";
let browser: BrowserContext;

async function api(method: string, path: string, body?: unknown): Promise<unknown> {
  const r = await fetch(`${http}${path}`, {
    method,
    headers: { authorization: `Bearer ${token}`, "content-type": "application/json" },
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await r.text();
  if (!r.ok) throw new Error(`${method} ${path}: ${r.status} ${text}`);
  return text ? JSON.parse(text) : {};
}

beforeAll(async () => {
  mkdirSync(artifacts, { recursive: true });
  const data = mkdtempSync(join(tmpdir(), "rigstream-e2e-"));
  server = spawn(bin, ["serve", "--http", "127.0.0.1:0", "--grpc", "127.0.0.1:0", "--data-dir", data, "--assets-dir", join(repo, "assets"), "--viewer-dir", join(repo, "clients", "web", "dist", "www")], {
    stdio: ["ignore", "pipe", "inherit"],
    env: { ...process.env, RIGSTREAM_LOG: "warn" },
  });
  const line: string = await new Promise((resolve, reject) => {
    const rl = createInterface({ input: server.stdout! });
    rl.once("line", resolve);
    server.once("exit", (c) => reject(new Error(`rigstream serve exited with ${c}`)));
  });
  const listening = JSON.parse(line) as { http: string; admin_token: string };
  http = `http://${listening.http}`;
  token = listening.admin_token;
  server.stdout!.resume();
  const scenes = (await api("GET", "/v1/scenes")) as { scenes: Array<{ id: string; name: string }> };
  sceneId = scenes.scenes.find((s) => s.name === "demo")!.id;
  browser = await chromium.launchPersistentContext(mkdtempSync(join(tmpdir(), "rigstream-chromium-")), {
    executablePath: chromiumPath,
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"],
    viewport: { width: 1100, height: 700 },
  });
});

afterAll(async () => {
  await browser?.close();
  server?.kill("SIGTERM");
});

type Viewer = {
  characters(): number[];
  labels(): string[];
  ground(): { visible: boolean; size: number };
  scales(): Record<string, number>;
  stats(): {
    named: number;
    inScene: number;
    parses: number;
    loadMs: number | null;
    frameMs: number | null;
    workMs: number | null;
    drawn: number;
    buffer: { frames: number; seconds: number; bytes: number };
    skinning: "cpu" | "gpu";
  };
  camera(): { position: number[]; target: number[] };
  setCamera(position: [number, number, number], target: [number, number, number]): void;
  view(): { budget: number | null; sent: number; coalesced: number; rejected: number; lastRejected: { field: string; reason: string } | null };
  lastFrame(): { tick: number; characters: number };
  frameTimes(): number[];
  ticks(): { displayed: number; received: number; buffered: number };
  morphInfluences(id: number): number[];
  morphNames(id: number): string[];
  bonesOnly(): number[];
  jointsOnScreen(id: number): Array<{ id: number; joint: number; name: string; x: number; y: number }>;
  joints(): { hovered: string | null; selected: { id: number; joint: number; name: string } | null; tip: string | null };
  review(): { tS: number; speed: number; playing: boolean; loop: [number, number] | null; ghost: boolean; duration: number; you: number; driver: number | null; driving: boolean; markers: Array<{ note: string }>; received: number; delivery: number[]; lastRefused: string } | null;
  reviewDrive(on: boolean): void;
  reviewSet(p: { tS?: number; playing?: boolean; speed?: number; loop?: [number, number] | null }): void;
  reviewAddMarker(tS: number, note: string): Promise<void>;
  take(): {
    points: number;
    filters: Array<{ kind: string }>;
    lastBake: { asset: { name: string; hash: string }; retarget: { directionMaxDeg: number } | null; filters: Array<{ filter: string }> } | null;
  };
  stream(): { state: string; reconnects: number } | undefined;
  dropConnection(): void;
  error(): string;
  selectCharacter(id: number): void;
  driveAcks(): Array<{ key: string; id: number; ack: { tick?: string } }>;
};
declare const window: { rigstreamViewer: Viewer };

/** Opens the viewer (on the demo scene unless `hash` names one) and waits until `count` characters are in its three.js scene. */
async function open(hash: Record<string, string>, count = 5, timeout = 60_000): Promise<Page> {
  const page = await browser.newPage();
  page.on("pageerror", (e) => console.error("page error:", e.message));
  await page.goto(`${http}/viewer/#${new URLSearchParams({ token, scene: sceneId, ...hash })}`);
  await page.waitForFunction((n) => window.rigstreamViewer?.stats().inScene === n, count, { timeout, polling: 100 });
  return page;
}

/** The canvas as RGBA pixels (decoded in the page). */
async function pixels(page: Page, png: Buffer): Promise<{ w: number; h: number; data: number[] }> {
  return page.evaluate(async (b64) => {
    const blob = await (await fetch(`data:image/png;base64,${b64}`)).blob();
    const bmp = await createImageBitmap(blob);
    const c = new OffscreenCanvas(bmp.width, bmp.height);
    const g = c.getContext("2d")!;
    g.drawImage(bmp, 0, 0);
    return { w: bmp.width, h: bmp.height, data: Array.from(g.getImageData(0, 0, bmp.width, bmp.height).data) };
  }, png.toString("base64"));
}

async function canvasShot(page: Page, name: string): Promise<Buffer> {
  const png = await page.locator("#view canvas").screenshot();
  writeFileSync(join(artifacts, `${name}.png`), png);
  return png;
}

function meanDiff(a: { data: number[] }, b: { data: number[] }): number {
  let s = 0;
  for (let i = 0; i < a.data.length; i += 4) s += Math.abs((a.data[i] ?? 0) - (b.data[i] ?? 0)) + Math.abs((a.data[i + 1] ?? 0) - (b.data[i + 1] ?? 0));
  return s / (a.data.length / 4);
}

const CAMERA = "1.5,2.2,7.5:0,1.0,-1:50";

test("the characters move, a dropped connection resyncs, and the server-rendered stream shows", async () => {
  const page = await open({ size: "480x320", camera: CAMERA });
  const t0 = await page.evaluate(() => window.rigstreamViewer.ticks().displayed);
  // The list names the scenario's characters, the ground grid shows, and the Fox's asset
  // came in at its scenario scale (0.01).
  const labels = await page.evaluate(() => window.rigstreamViewer.labels());
  expect(labels).toEqual(["fox", "fox_player", "cesium_man", "figure", "cube"]);
  expect((await page.evaluate(() => window.rigstreamViewer.ground())).visible).toBe(true);
  const scales = Object.values(await page.evaluate(() => window.rigstreamViewer.scales()));
  expect(scales.filter((x) => Math.abs(x - 0.01) < 1e-5).length, "both Foxes at scale 0.01").toBe(2);
  const a = await pixels(page, await canvasShot(page, "viewer_moving_a"));
  await page.waitForFunction((t) => window.rigstreamViewer.ticks().displayed > t + 40, t0, { timeout: 30_000 });
  const b = await pixels(page, await canvasShot(page, "viewer_moving_b"));
  expect(meanDiff(a, b), "pixels must change while the scene plays").toBeGreaterThan(0.5);
  // The client-side buffer: scrub back to its start (playback pauses there), then go live.
  await page.evaluate(() => {
    const scrub = document.getElementById("scrub") as HTMLInputElement;
    scrub.value = "0";
    scrub.dispatchEvent(new Event("input"));
  });
  await page.waitForTimeout(300);
  const scrubbed = await page.evaluate(() => window.rigstreamViewer.ticks());
  expect(scrubbed.displayed, "scrubbed to the start of the buffer").toBeLessThan(scrubbed.received - 30);
  await page.waitForTimeout(500);
  expect(await page.evaluate(() => window.rigstreamViewer.ticks().displayed), "paused on the scrubbed frame").toBe(scrubbed.displayed);
  await page.click("#live");
  await page.waitForFunction(() => {
    const t = window.rigstreamViewer.ticks();
    return t.received - t.displayed <= 3;
  }, null, { timeout: 10_000 });
  // Drop the socket: it reconnects with a fresh ticket and new frames arrive.
  const before = await page.evaluate(() => window.rigstreamViewer.ticks().received);
  await page.evaluate(() => window.rigstreamViewer.dropConnection());
  await page.waitForFunction((t) => {
    const s = window.rigstreamViewer.stream();
    return s !== undefined && s.reconnects >= 1 && s.state === "open" && window.rigstreamViewer.ticks().received > t + 10;
  }, before, { timeout: 30_000 });
  // Keyboard drive: W speeds the second Fox up through its `gait` blend space, A turns it;
  // the server acknowledges each command.
  type State = { characters: Array<{ characterId: string; world: { translation: { x?: number; z?: number }; rotation: { y?: number } } }> };
  const state = (await api("GET", `/v1/scenes/${sceneId}/state`)) as State;
  // Picking a character focuses it: the orbit target moves onto it and the camera backs off
  // until its bounding box fits, CesiumMan (about 1.5 high) from close by, the Fox (about 155
  // long in its own units) from far.
  const focus = async (k: number) => {
    const id = Number(state.characters[k]!.characterId);
    await page.evaluate((i) => window.rigstreamViewer.selectCharacter(i), id);
    const at = state.characters[k]!.world.translation;
    const view = await page.evaluate(() => window.rigstreamViewer.camera());
    const [tx = 0, , tz = 0] = view.target;
    const off = Math.hypot(tx - (at.x ?? 0), tz - (at.z ?? 0));
    const distance = Math.hypot(...view.position.map((p, i) => p - (view.target[i] ?? 0)));
    console.log(`focused on character ${id} at (${at.x}, ${at.z}): target ${view.target.map((x) => x.toFixed(2))}, distance ${distance.toFixed(2)}`);
    return { off, distance };
  };
  const man = await focus(2);
  expect(man.off, "the orbit target is on CesiumMan").toBeLessThan(0.5);
  expect(man.distance, "the camera frames CesiumMan").toBeGreaterThan(1);
  expect(man.distance).toBeLessThan(8);
  const fox = await focus(1);
  expect(fox.off, "the orbit target is on the Fox's body").toBeLessThan(0.8);
  expect(fox.distance, "the fox-sized Fox (scale 0.01) framed from close by").toBeGreaterThan(0.5);
  expect(fox.distance).toBeLessThan(man.distance * 1.5);
  const player = Number(state.characters[1]!.characterId);
  await page.keyboard.press("w");
  await page.keyboard.press("w");
  await page.keyboard.press("a");
  await page.waitForFunction(() => window.rigstreamViewer.driveAcks().length === 3, null, { timeout: 20_000 });
  expect(await page.evaluate(() => window.rigstreamViewer.error())).toBe("");
  await page.waitForTimeout(500);
  const turned = (await api("GET", `/v1/scenes/${sceneId}/state`)) as typeof state;
  expect(turned.characters[1]!.world.rotation.y ?? 0, "A turns the driven character").not.toBeCloseTo(state.characters[1]!.world.rotation.y ?? 0, 3);
  // Server-rendered mode: the page shows the frame stream's images.
  await page.selectOption("#mode", "server");
  await page.waitForFunction(() => {
    const img = document.getElementById("server-frame") as HTMLImageElement | null;
    return img !== null && img.naturalWidth === 480 && img.complete;
  }, null, { timeout: 60_000 });
  writeFileSync(join(artifacts, "viewer_server_mode.png"), await page.screenshot());
  expect(await page.evaluate(() => window.rigstreamViewer.error())).toBe("");
  // Toon shading: the frame stream reopens with `shading=toon` and its frames keep coming.
  const litSrc = await page.evaluate(() => (document.getElementById("server-frame") as HTMLImageElement).src);
  await page.selectOption("#shading", "toon");
  await page.waitForFunction((before) => {
    const img = document.getElementById("server-frame") as HTMLImageElement;
    return img.src !== before && img.complete && img.naturalWidth === 480;
  }, litSrc, { timeout: 60_000 });
  writeFileSync(join(artifacts, "viewer_server_toon.png"), await page.screenshot());
  expect(await page.evaluate(() => window.rigstreamViewer.error())).toBe("");
  await page.close();
});

test("a morph weight changes the morph cube's mesh", async () => {
  // The cube sits at (0, 1, -2); look at it from close by.
  const page = await open({ size: "320x240", camera: "0.6,1.4,0.2:0,1,-2:35" });
  const cube = (await page.evaluate(() => window.rigstreamViewer.characters().filter((id) => window.rigstreamViewer.morphInfluences(id).length > 0)))[0];
  expect(cube, "a character with morph targets").toBeDefined();
  const names = await page.evaluate((id) => window.rigstreamViewer.morphNames(id), cube!);
  expect(names.length).toBeGreaterThan(0);
  await api("POST", `/v1/scenes/${sceneId}/control`, { pause: true });
  const set = async (w: number) => {
    await api("POST", `/v1/scenes/${sceneId}/commands`, { commands: names.map((target) => ({ characterId: String(cube), morphWeight: { target, weight: w } })) });
    await api("POST", `/v1/scenes/${sceneId}/control`, { step: 2 });
    await page.waitForFunction(([id, w]) => window.rigstreamViewer.morphInfluences(id).every((x) => Math.abs(x - w) < 1e-3), [cube!, w] as const, { timeout: 30_000 });
    await page.waitForTimeout(300);
  };
  await set(0);
  const rest = await pixels(page, await canvasShot(page, "viewer_morph_0"));
  await set(1);
  const full = await pixels(page, await canvasShot(page, "viewer_morph_1"));
  expect(meanDiff(rest, full), "full morph weights must change the cube on screen").toBeGreaterThan(1);
  await api("POST", `/v1/scenes/${sceneId}/control`, { pause: false });
  await page.close();
});

test("with budget= the viewer sends its camera as a view, and turned away from every character it receives none", async () => {
  // The four skinned characters at least (the morph cube, one joint, may count as too small to
  // see: its size on screen comes from its skeleton's extent).
  const page = await browser.newPage();
  page.on("pageerror", (e) => console.error("page error:", e.message));
  await page.goto(`${http}/viewer/#${new URLSearchParams({ token, scene: sceneId, size: "480x320", camera: CAMERA, budget: "250000" })}`);
  await page.waitForFunction(() => (window.rigstreamViewer?.stats().inScene ?? 0) >= 4, undefined, { timeout: 60_000, polling: 100 });
  const v = (): Promise<ReturnType<Viewer["view"]>> => page.evaluate(() => window.rigstreamViewer.view());
  expect((await v()).budget).toBe(250_000);
  const facing = await page.evaluate(() => window.rigstreamViewer.lastFrame());
  expect(facing.characters).toBeGreaterThanOrEqual(4);
  // Orbit a little: the moved camera goes out as views, at most 10 a second.
  const start = Date.now();
  for (let i = 0; i < 20; i++) {
    await page.evaluate((x) => window.rigstreamViewer.setCamera([x, 2.2, 7.5], [0, 1, -1]), 1.5 + 0.05 * i);
    await page.waitForTimeout(25);
  }
  const orbited = await v();
  expect(orbited.sent).toBeGreaterThanOrEqual(2);
  expect(orbited.sent).toBeLessThanOrEqual(2 + Math.ceil(((Date.now() - start) / 1000) * 10));
  // Every character is more than 10 m behind this camera: after the grace (docs/viewer-budgets.md) the
  // server sends them no more, and the frames go on without characters.
  await page.evaluate(() => window.rigstreamViewer.setCamera([0, 1.5, 12], [0, 1.5, 30]));
  await page.waitForFunction(() => window.rigstreamViewer.lastFrame().characters === 0 && window.rigstreamViewer.characters().length === 0, undefined, { timeout: 10_000, polling: 50 });
  const away = await page.evaluate(() => window.rigstreamViewer.lastFrame());
  await page.waitForTimeout(500);
  const later = await page.evaluate(() => window.rigstreamViewer.lastFrame());
  expect(later.tick, "frames keep coming").toBeGreaterThan(away.tick);
  expect(later.characters).toBe(0);
  // Turned back, the characters stream again.
  await page.evaluate((c) => window.rigstreamViewer.setCamera(c.p, c.t), { p: [1.5, 2.2, 7.5] as [number, number, number], t: [0, 1, -1] as [number, number, number] });
  await page.waitForFunction((n) => window.rigstreamViewer.stats().inScene >= n, facing.characters, { timeout: 20_000, polling: 100 });
  const end = await v();
  expect(end.rejected, JSON.stringify(end.lastRejected)).toBe(0);
  await canvasShot(page, "viewer_view_budget");
  expect(await page.evaluate(() => window.rigstreamViewer.error())).toBe("");
  await page.close();
});

// Both skinning paths: JavaScript (the default in this software GL) and three.js's shader.
test.each(["cpu", "gpu"] as const)("a paused tick's silhouette in the browser (%s skinning) matches the server's render (IoU ≥ 0.97)", async (skinning) => {
  const [w, h] = [800, 600];
  // Paused first: the subscription gets the paused tick's keyframes at once.
  await api("POST", `/v1/scenes/${sceneId}/control`, { pause: true });
  const camera = "0,0.9,3.6:0,0.85,0:50";
  const page = await open({ size: `${w}x${h}`, camera, shading: "flat", skinning });
  expect((await page.evaluate(() => window.rigstreamViewer.stats())).skinning).toBe(skinning);
  const scene = (await api("GET", `/v1/scenes/${sceneId}`)) as { tick: string };
  const tick = Number(scene.tick);
  await page.waitForFunction((t) => window.rigstreamViewer.ticks().displayed === t, tick, { timeout: 30_000 });
  await page.waitForTimeout(500);
  const browserPng = await canvasShot(page, `silhouette_browser_${skinning}`);
  const r = await fetch(`${http}/v1/scenes/${sceneId}/frame.png?${new URLSearchParams({ shading: "flat", width: String(w), height: String(h), camera, tick: String(tick) })}`, {
    headers: { authorization: `Bearer ${token}` },
  });
  expect(r.status).toBe(200);
  expect(r.headers.get("x-rigstream-tick")).toBe(String(tick));
  const serverPng = Buffer.from(await r.arrayBuffer());
  writeFileSync(join(artifacts, "silhouette_server.png"), serverPng);
  const a = await pixels(page, browserPng);
  const b = await pixels(page, serverPng);
  expect([a.w, a.h]).toEqual([b.w, b.h]);
  // The whole frame, and the side strips where only the two skinned walkers are (the large
  // Fox far behind and the cube would otherwise dominate the count).
  const iouOf = (inside: (x: number) => boolean) => {
    let inter = 0;
    let union = 0;
    for (let p = 0; p < w * h; p++) {
      if (!inside(p % w)) continue;
      const x = (a.data[p * 4] ?? 0) > 127;
      const y = (b.data[p * 4] ?? 0) > 127;
      if (x && y) inter++;
      if (x || y) union++;
    }
    return { iou: inter / Math.max(union, 1), union };
  };
  const all = iouOf(() => true);
  const walkers = iouOf((x) => x < w * 0.2 || x > w * 0.76);
  console.log(`${skinning} skinning: silhouette IoU ${all.iou.toFixed(4)} over ${all.union} pixels; walkers only ${walkers.iou.toFixed(4)} over ${walkers.union}`);
  writeFileSync(join(artifacts, `silhouette_iou_${skinning}.json`), JSON.stringify({ tick, skinning, all, walkers }, null, 1));
  expect(walkers.union, "the walkers must cover part of their strips").toBeGreaterThan(3000);
  expect(all.iou).toBeGreaterThanOrEqual(0.97);
  expect(walkers.iou).toBeGreaterThanOrEqual(0.97);
  await api("POST", `/v1/scenes/${sceneId}/control`, { pause: false });
  await page.close();
});

test("a BVH take without a mesh is drawn as bones: its joints' pixels are lit, hovering names a joint, a click marks it", async () => {
  const scenario = [
    "seed = 3",
    "tick_rate = 60",
    "[[asset]]",
    'name = "walk"',
    'file = "cmu_02_01_walk.bvh"',
    "unit_scale = 0.056444",
    "[[character]]",
    'name = "walker"',
    'asset = "walk"',
    'clip = "cmu_02_01_walk"',
  ].join("\n");
  const take = (await api("POST", "/v1/scenes", { name: "bvh-bones-e2e", scenario })) as { id: string };
  await api("POST", `/v1/scenes/${take.id}/control`, { pause: true });
  // No camera: the viewer frames the skeleton itself. Flat: white bones on black.
  const [w, h] = [640, 480];
  const page = await open({ scene: take.id, size: `${w}x${h}`, shading: "flat" }, 1);
  const id = (await page.evaluate(() => window.rigstreamViewer.bonesOnly()))[0];
  expect(id, "the take's character is drawn as bones").toBeDefined();
  await page.waitForTimeout(700);
  const joints = await page.evaluate((i) => window.rigstreamViewer.jointsOnScreen(i), id!);
  expect(joints.length, "every joint of the CMU rig (End Sites included)").toBeGreaterThanOrEqual(31);
  const shot = await pixels(page, await canvasShot(page, "viewer_bvh_bones"));
  const at = (x: number, y: number) => {
    const i = (Math.min(h - 1, Math.max(0, Math.round(y))) * w + Math.min(w - 1, Math.max(0, Math.round(x)))) * 4;
    return [shot.data[i] ?? 0, shot.data[i + 1] ?? 0, shot.data[i + 2] ?? 0];
  };
  // Each joint's projected position, or a pixel next to it, is drawn (its diamond).
  const near = (x: number, y: number, lit: (p: number[]) => boolean) => [-1, 0, 1].some((dx) => [-1, 0, 1].some((dy) => lit(at(x + dx, y + dy))));
  const white = (p: number[]) => (p[0] ?? 0) > 127 && (p[1] ?? 0) > 127;
  const drawnJoints = joints.filter((j) => near(j.x, j.y, white));
  expect(drawnJoints.length, `joints drawn: ${joints.length - drawnJoints.length} missing`).toBe(joints.length);
  // And nothing is drawn away from the skeleton: no lit pixel outside its joints' box grown by 10 %.
  const xs = joints.map((j) => j.x);
  const ys = joints.map((j) => j.y);
  const box = { x0: Math.min(...xs), x1: Math.max(...xs), y0: Math.min(...ys), y1: Math.max(...ys) };
  const pad = 0.1 * Math.max(box.x1 - box.x0, box.y1 - box.y0);
  let outside = 0;
  let inside = 0;
  for (let y = 0; y < h; y++) {
    for (let x = 0; x < w; x++) {
      const lit = (shot.data[(y * w + x) * 4] ?? 0) > 127;
      if (!lit) continue;
      if (x < box.x0 - pad || x > box.x1 + pad || y < box.y0 - pad || y > box.y1 + pad) outside++;
      else inside++;
    }
  }
  expect(outside, "pixels drawn away from the skeleton").toBe(0);
  expect(inside, "bones, not a blob").toBeLessThan(0.5 * (box.x1 - box.x0) * (box.y1 - box.y0));
  // Hover the joint farthest from its neighbours on screen: the tooltip names it. A click marks it.
  const apart = joints
    .map((j) => ({ j, d: Math.min(...joints.filter((k) => k !== j).map((k) => Math.hypot(k.x - j.x, k.y - j.y))) }))
    .sort((a, b) => b.d - a.d)[0]!.j;
  const canvas = (await page.locator("#view canvas").boundingBox())!;
  await page.mouse.move(canvas.x + apart.x, canvas.y + apart.y);
  await page.waitForFunction((n) => window.rigstreamViewer.joints().hovered === n, apart.name, { timeout: 5_000 });
  expect((await page.evaluate(() => window.rigstreamViewer.joints())).tip).toBe(apart.name);
  await page.mouse.click(canvas.x + apart.x, canvas.y + apart.y);
  await page.waitForFunction((n) => window.rigstreamViewer.joints().selected?.name === n, apart.name, { timeout: 5_000 });
  await page.mouse.move(0, 0);
  await page.waitForTimeout(300);
  const marked = await pixels(page, await canvasShot(page, "viewer_bvh_bones_selected"));
  const i = (Math.round(apart.y) * w + Math.round(apart.x)) * 4;
  const [r = 0, g = 0, b = 0] = [marked.data[i], marked.data[i + 1], marked.data[i + 2]];
  console.log(`BVH bones: ${joints.length} joints drawn, ${inside} lit pixels; hovered and selected ${apart.name}, marker pixel ${r},${g},${b}`);
  expect(r, "the selected joint's marker").toBeGreaterThan(200);
  expect(g, "the marker is pink, not a white bone").toBeLessThan(120);
  // The take panel: with the scene playing, the selected joint's curves fill with the
  // buffered frames and the plot draws.
  await api("POST", `/v1/scenes/${take.id}/control`, { pause: false });
  await page.waitForFunction(() => window.rigstreamViewer.take().points > 30, undefined, { timeout: 30_000 });
  const plotted = await page.evaluate(() => {
    const c = document.querySelector("#curves canvas") as HTMLCanvasElement | null;
    if (!c) return 0;
    const d = c.getContext("2d")!.getImageData(0, 0, c.width, c.height).data;
    let lit = 0;
    for (let i = 3; i < d.length; i += 4) if ((d[i] ?? 0) > 0) lit++;
    return lit;
  });
  expect(plotted, "the curves' canvas has strokes").toBeGreaterThan(200);
  // Bake the take onto CesiumMan with a foot lock: the server stores a GLB whose figures the
  // panel lists, and offers it for download.
  await page.check("#f-lock");
  await page.waitForFunction(() => [...(document.getElementById("onto") as HTMLSelectElement).options].some((o) => o.text === "CesiumMan.glb"), undefined, { timeout: 10_000 });
  await page.selectOption("#onto", { label: "CesiumMan.glb" });
  await page.click("#bake");
  await page.waitForFunction(() => window.rigstreamViewer.take().lastBake !== null, undefined, { timeout: 60_000 });
  const baked = (await page.evaluate(() => window.rigstreamViewer.take())).lastBake!;
  expect(baked.asset.name).toMatch(/-on-CesiumMan-baked\.glb$/);
  expect(baked.retarget!.directionMaxDeg).toBeLessThanOrEqual(5);
  expect(baked.filters.map((f) => f.filter)).toEqual(["butterworth", "foot_lock"]);
  expect(await page.textContent("#bake-out")).toContain("foot_lock: ankle sliding");
  expect(await page.getAttribute("#download", "download")).toBe(baked.asset.name);
  expect(await page.getAttribute("#download", "href")).toMatch(/^blob:/);
  await canvasShot(page, "viewer_bvh_take_panel");
  writeFileSync(join(artifacts, "viewer_take_panel.png"), await page.screenshot());
  expect(await page.evaluate(() => window.rigstreamViewer.error())).toBe("");
  await page.close();
  await api("DELETE", `/v1/scenes/${take.id}`);
});

test("two reviewers in two browsers share a take's playhead: one drives, the other follows, markers reach both", async () => {
  // The take: the CMU walk baked onto CesiumMan as a GLB (its mesh and the take as `baked`).
  const assets = (await api("GET", "/v1/assets")) as { assets: Array<{ name: string; hash: string }> };
  const hashOf = (n: string) => assets.assets.find((a) => a.name === n)!.hash;
  const baked = (await api("POST", "/v1/mocap/bake", { take: hashOf("cmu_02_01_walk.bvh"), onto: hashOf("CesiumMan.glb"), format: "glb", stack: { filters: [{ kind: "foot_lock" }] } })) as { asset: { hash: string } };
  const hash = baked.asset.hash;
  const second = await chromium.launchPersistentContext(mkdtempSync(join(tmpdir(), "rigstream-chromium-b-")), {
    executablePath: chromiumPath,
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic"],
    viewport: { width: 900, height: 600 },
  });
  const openReview = async (ctx: BrowserContext) => {
    const page = await ctx.newPage();
    page.on("pageerror", (e) => console.error("page error:", e.message));
    await page.goto(`${http}/viewer/#${new URLSearchParams({ token, review: hash, size: "480x320", shading: "flat" })}`);
    await page.waitForFunction(() => (window.rigstreamViewer.review()?.duration ?? 0) > 1, undefined, { timeout: 60_000 });
    return page;
  };
  const a = await openReview(browser);
  const b = await openReview(second);
  const state = (p: Page) => p.evaluate(() => window.rigstreamViewer.review()!);
  // A takes the free wheel; B sees who drives.
  await a.evaluate(() => window.rigstreamViewer.reviewDrive(true));
  await a.waitForFunction(() => window.rigstreamViewer.review()!.driving, undefined, { timeout: 10_000 });
  const you = (await state(a)).you;
  await b.waitForFunction((d) => window.rigstreamViewer.review()!.driver === d, you, { timeout: 10_000 });
  // A paused move reaches B exactly, and B's picture follows the pose.
  const moveTo = async (t: number) => {
    await a.evaluate((x) => window.rigstreamViewer.reviewSet({ tS: x, playing: false }), t);
    await b.waitForFunction((x) => Math.abs(window.rigstreamViewer.review()!.tS - x) < 1e-9, t, { timeout: 10_000 });
    await b.waitForTimeout(200);
    return pixels(b, await b.locator("#view canvas").screenshot());
  };
  const at05 = await moveTo(0.5);
  const at15 = await moveTo(1.5);
  expect(meanDiff(at05, at15), "B's CesiumMan moves with A's playhead").toBeGreaterThan(0.2);
  // Playing at half speed: B plays along, within a tenth of a second of A.
  await a.evaluate(() => window.rigstreamViewer.reviewSet({ playing: true, speed: 0.5 }));
  await b.waitForFunction(() => window.rigstreamViewer.review()!.playing, undefined, { timeout: 10_000 });
  await b.waitForTimeout(1000);
  const [ta, tb] = await Promise.all([state(a), state(b)]);
  expect(tb.speed).toBe(0.5);
  expect(Math.abs(ta.tS - tb.tS), `A at ${ta.tS}, B at ${tb.tS}`).toBeLessThan(0.1);
  // A loop range: B's playhead stays inside it.
  await a.evaluate(() => window.rigstreamViewer.reviewSet({ loop: [0.5, 1.0], tS: 0.6, playing: true, speed: 1 }));
  await b.waitForFunction(() => window.rigstreamViewer.review()!.loop !== null, undefined, { timeout: 10_000 });
  const inLoop: number[] = [];
  for (let k = 0; k < 10; k++) {
    inLoop.push((await state(b)).tS);
    await b.waitForTimeout(150);
  }
  expect(inLoop.every((t) => t >= 0.5 - 1e-9 && t <= 1.0 + 1e-9), `B's times ${inLoop}`).toBe(true);
  expect(await b.isChecked("#loop"), "B's loop box shows the shared loop").toBe(true);
  await a.evaluate(() => window.rigstreamViewer.reviewSet({ loop: null, playing: true, speed: 0.5 }));
  // B cannot move the playhead, and asking to drive while A drives is refused with A asked.
  await b.evaluate(() => window.rigstreamViewer.reviewSet({ tS: 0 }));
  expect((await state(b)).lastRefused).toContain("only the driver");
  await b.evaluate(() => window.rigstreamViewer.reviewDrive(true));
  await b.waitForFunction(() => window.rigstreamViewer.review()!.lastRefused.includes("hand over"), undefined, { timeout: 10_000 });
  // A marker from A reaches B (and is stored with the take).
  await a.evaluate(() => window.rigstreamViewer.reviewAddMarker(1.0, "heel strike"));
  await b.waitForFunction(() => window.rigstreamViewer.review()!.markers.some((m) => m.note === "heel strike"), undefined, { timeout: 10_000 });
  const stored = (await api("GET", `/v1/assets/${hash}/markers`)) as { markers: Array<{ note: string }> };
  expect(stored.markers.map((m) => m.note)).toContain("heel strike");
  // How long a move takes to reach the other browser (a figure, not a bound).
  await a.evaluate(() => window.rigstreamViewer.reviewSet({ playing: false }));
  const lags: number[] = [];
  for (let k = 0; k < 20; k++) {
    const t = 0.1 + 0.05 * k;
    const t0 = performance.now();
    await a.evaluate((x) => window.rigstreamViewer.reviewSet({ tS: x }), t);
    await b.waitForFunction((x) => Math.abs(window.rigstreamViewer.review()!.tS - x) < 1e-9, t, { timeout: 10_000, polling: 5 });
    lags.push(performance.now() - t0);
  }
  lags.sort((x, y) => x - y);
  console.log(`review: a playhead move reached the other browser in p50 ${lags[10]!.toFixed(1)} ms, max ${lags[19]!.toFixed(1)} ms over 20 (page round trips and 5 ms polling included)`);
  // In the pages themselves: each move's time from A's send to its arrival at B (one clock).
  const delivery = [...(await state(b)).delivery].sort((x, y) => x - y);
  expect(delivery.length, "B timed the moves it received").toBeGreaterThanOrEqual(20);
  const q = (f: number) => delivery[Math.min(delivery.length - 1, Math.floor(f * delivery.length))]!;
  console.log(`review: driver's send to the follower's page, in-page: p50 ${q(0.5)} ms, p99 ${q(0.99)} ms, max ${delivery[delivery.length - 1]} ms over ${delivery.length} moves (goal p99 <= 50 ms)`);
  writeFileSync(join(artifacts, "review_delivery.json"), JSON.stringify({ delivery }, null, 1));
  writeFileSync(join(artifacts, "viewer_review_b.png"), await b.screenshot());
  // Before/after: the same take baked without filters plays as a translucent ghost on the
  // same playhead; the picture with it differs from the one without.
  const raw = (await api("POST", "/v1/mocap/bake", { take: hashOf("cmu_02_01_walk.bvh"), onto: hashOf("CesiumMan.glb"), format: "glb" })) as { asset: { hash: string } };
  const g = await browser.newPage();
  await g.goto(`${http}/viewer/#${new URLSearchParams({ token, review: hash, ghost: raw.asset.hash, size: "480x320", shading: "flat" })}`);
  await g.waitForFunction(() => (window.rigstreamViewer.review()?.duration ?? 0) > 1, undefined, { timeout: 60_000 });
  await g.waitForFunction(() => window.rigstreamViewer.review()!.ghost, undefined, { timeout: 30_000 });
  await a.evaluate(() => window.rigstreamViewer.reviewSet({ tS: 1.2, playing: false }));
  for (const p of [g, b]) await p.waitForFunction(() => Math.abs(window.rigstreamViewer.review()!.tS - 1.2) < 1e-9, undefined, { timeout: 10_000 });
  await g.waitForTimeout(300);
  const withGhost = await pixels(g, await g.locator("#view canvas").screenshot());
  const without = await pixels(b, await b.locator("#view canvas").screenshot());
  let changed = 0;
  for (let i = 0; i < withGhost.data.length; i += 4) if (Math.abs((withGhost.data[i] ?? 0) - (without.data[i] ?? 0)) > 8) changed++;
  writeFileSync(join(artifacts, "viewer_review_ghost.png"), await g.locator("#view canvas").screenshot());
  expect(changed, "the ghost shows").toBeGreaterThan(300);
  await g.close();
  expect(await a.evaluate(() => window.rigstreamViewer.error())).toBe("");
  expect(await b.evaluate(() => window.rigstreamViewer.error())).toBe("");
  await a.close();
  await second.close();
});

test("200 Foxes of one asset load with one glTF parse, and frames render", async () => {
  const count = 200;
  const scenario = [
    "seed = 7",
    "tick_rate = 60",
    "[[asset]]",
    'name = "fox"',
    'file = "Fox.glb"',
    "scale = 0.01",
    "[[crowd]]",
    'name = "fox"',
    'asset = "fox"',
    `count = ${count}`,
    'clips = ["Survey", "Walk", "Run"]',
    "area = [25.0, 25.0]",
    "[[camera]]",
    "t = 0.0",
    "position = [0.0, 14.0, 26.0]",
    "target = [0.0, 0.0, 0.0]",
  ].join("\n");
  // The Fox at scale 0.01 is about 1.5 m nose to tail: the crowd spreads over 25 × 25 m,
  // seen whole from above.
  const crowd = (await api("POST", "/v1/scenes", { name: "fox-crowd-e2e", scenario })) as { id: string };
  // The default skinning (JavaScript, in this software GL), then the shader's in the same run.
  const started = performance.now();
  const page = await open({ scene: crowd.id, size: "800x500" }, count, 120_000);
  const loadMs = performance.now() - started;
  const loaded = await page.evaluate(() => window.rigstreamViewer.stats());
  const t0 = await page.evaluate(() => window.rigstreamViewer.ticks().displayed);
  const drawn = await drawFor(page, loaded.drawn);
  const t1 = await page.evaluate(() => window.rigstreamViewer.ticks().displayed);
  writeFileSync(join(artifacts, "viewer_crowd_200.png"), await page.locator("#view canvas").screenshot({ timeout: 120_000 }));
  expect(await page.evaluate(() => window.rigstreamViewer.error())).toBe("");
  await page.close();
  const gpuPage = await open({ scene: crowd.id, size: "800x500", skinning: "gpu" }, count, 120_000);
  const gpu = await drawFor(gpuPage, (await gpuPage.evaluate(() => window.rigstreamViewer.stats())).drawn);
  await gpuPage.close();
  await api("DELETE", `/v1/scenes/${crowd.id}`);
  const figures = {
    count,
    loadMs: Math.round(loadMs),
    viewerLoadMs: loaded.loadMs,
    parses: loaded.parses,
    skinning: loaded.skinning,
    frameMs: drawn.frameMs,
    workMs: drawn.stats.workMs,
    framesIn4s: drawn.frames,
    buffer: drawn.stats.buffer,
    gpuSkinning: { frameMs: gpu.frameMs, workMs: gpu.stats.workMs, framesIn4s: gpu.frames },
  };
  console.log(
    `${count} Foxes: in the scene ${(loadMs / 1000).toFixed(2)} s after opening the page (viewer: ${((loaded.loadMs ?? NaN) / 1000).toFixed(2)} s after opening the scene; goal < 10 s), ` +
      `${loaded.parses} glTF parse(s), ${loaded.skinning} skinning: median frame ${drawn.frameMs.toFixed(1)} ms (work ${drawn.stats.workMs?.toFixed(1)} ms; goal < 100 ms), ${drawn.frames} frames in 4 s; ` +
      `gpu skinning in the same run: median frame ${gpu.frameMs.toFixed(1)} ms (${(gpu.frameMs / drawn.frameMs).toFixed(2)}× the default), ${gpu.frames} frames in 4 s`,
  );
  writeFileSync(join(artifacts, "viewer_crowd_200.json"), JSON.stringify(figures, null, 1));
  expect(loaded.named).toBe(count);
  expect(loaded.parses, "one glTF parse for one asset").toBe(1);
  expect(loaded.skinning, "software GL skins in JavaScript by default").toBe("cpu");
  expect(loadMs, "load time (goal 10 s; bound generous for a noisy 2-core VM)").toBeLessThan(30_000);
  expect(drawn.frames, "frames render").toBeGreaterThanOrEqual(4);
  expect(gpu.frames, "frames render with gpu skinning too").toBeGreaterThanOrEqual(4);
  expect(t1, "the crowd moves on screen").toBeGreaterThan(t0);
});

/** Lets `page` draw for 4 s; the median interval between the frames drawn since `since` (the viewer keeps the last 120). */
async function drawFor(page: Page, since: number): Promise<{ frameMs: number; frames: number; stats: ReturnType<Viewer["stats"]> }> {
  await page.waitForTimeout(4000);
  const stats = await page.evaluate(() => window.rigstreamViewer.stats());
  const intervals = await page.evaluate((n) => window.rigstreamViewer.frameTimes().slice(-n), stats.drawn - since);
  const frameMs = [...intervals].sort((a, b) => a - b)[intervals.length >> 1] ?? NaN;
  return { frameMs, frames: stats.drawn - since, stats };
}

// The README's screenshot of the viewer: `RIGSTREAM_DOCS_IMAGES=1 npm run test:e2e` writes
// docs/images/viewer.png (the demo from its scenario camera, lit, the ground grid on).
test.runIf(process.env.RIGSTREAM_DOCS_IMAGES === "1")("the README's viewer screenshot", async () => {
  const page = await open({ size: "800x500" });
  await page.waitForTimeout(1500);
  const png = await page.locator("#view canvas").screenshot();
  mkdirSync(join(repo, "docs", "images"), { recursive: true });
  writeFileSync(join(repo, "docs", "images", "viewer.png"), png);
  await page.close();
});
