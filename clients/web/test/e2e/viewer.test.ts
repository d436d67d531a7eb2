// End to end: the real `rigstream serve` with its demo scene, the built viewer it serves at
// /viewer/, and Debian's chromium (headless, WebGL2 in SwiftShader) driven by playwright-core.
// Checks the characters move, a morph changes the mesh, a dropped connection resyncs, the
// server-rendered stream shows in the page, and — for a paused scene at one tick, one camera,
// flat unlit shading — the browser's silhouette matches the server-rendered one (IoU ≥ 0.97).
// Screenshots go to target/e2e-artifacts/.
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
  ticks(): { displayed: number; received: number; buffered: number };
  morphInfluences(id: number): number[];
  morphNames(id: number): string[];
  stream(): { state: string; reconnects: number } | undefined;
  dropConnection(): void;
  error(): string;
  selectCharacter(id: number): void;
  driveAcks(): Array<{ key: string; id: number; ack: { tick?: string } }>;
};
declare const window: { rigstreamViewer: Viewer };

async function open(hash: Record<string, string>): Promise<Page> {
  const page = await browser.newPage();
  page.on("pageerror", (e) => console.error("page error:", e.message));
  await page.goto(`${http}/viewer/#${new URLSearchParams({ token, scene: sceneId, ...hash })}`);
  await page.waitForFunction(() => window.rigstreamViewer?.characters().length === 5, null, { timeout: 60_000 });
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
  const state = (await api("GET", `/v1/scenes/${sceneId}/state`)) as { characters: Array<{ characterId: string; world: { rotation: { y?: number } } }> };
  const player = Number(state.characters[1]!.characterId);
  await page.evaluate((id) => window.rigstreamViewer.selectCharacter(id), player);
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

test("a paused tick's silhouette in the browser matches the server's render (IoU ≥ 0.97)", async () => {
  const [w, h] = [800, 600];
  // Paused first: the subscription gets the paused tick's keyframes at once.
  await api("POST", `/v1/scenes/${sceneId}/control`, { pause: true });
  const camera = "0,0.9,3.6:0,0.85,0:50";
  const page = await open({ size: `${w}x${h}`, camera, shading: "flat" });
  const scene = (await api("GET", `/v1/scenes/${sceneId}`)) as { tick: string };
  const tick = Number(scene.tick);
  await page.waitForFunction((t) => window.rigstreamViewer.ticks().displayed === t, tick, { timeout: 30_000 });
  await page.waitForTimeout(500);
  const browserPng = await canvasShot(page, "silhouette_browser");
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
  console.log(`silhouette IoU ${all.iou.toFixed(4)} over ${all.union} pixels; walkers only ${walkers.iou.toFixed(4)} over ${walkers.union}`);
  writeFileSync(join(artifacts, "silhouette_iou.json"), JSON.stringify({ tick, all, walkers }, null, 1));
  expect(walkers.union, "the walkers must cover part of their strips").toBeGreaterThan(3000);
  expect(all.iou).toBeGreaterThanOrEqual(0.97);
  expect(walkers.iou).toBeGreaterThanOrEqual(0.97);
  await api("POST", `/v1/scenes/${sceneId}/control`, { pause: false });
  await page.close();
});
