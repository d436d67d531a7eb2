/**
 * The rigstream viewer: subscribes to a scene's pose stream over WebSocket (ticket auth),
 * loads each asset's glTF from the server once and gives every character its own copy
 * (`AssetLibrary`), and drives three.js SkinnedMesh bone matrices and morphTargetInfluences
 * from the decoded frames, so the browser's GPU skins and morphs (`CharacterView`). Or shows
 * the server-rendered frame stream instead. A memory-bounded buffer of received frames
 * (`FrameBuffer`) gives pause, scrub, loop and speed (`Playback`); frames are interpolated
 * when drawing faster than the stream. With a view budget (`budget=` bytes/s, or the budget
 * field) the orbit camera goes to the server as the stream's view whenever it moves, at most
 * 10 times a second (`PoseStream.setView`), and the server streams what that camera sees.
 * A character without a mesh (a BVH take) is drawn as its bones, and `bones=1` (or the
 * checkbox) draws every skeleton over its mesh; hovering a joint names it, a click selects it
 * (`JointPicker`). The take panel plots the selected joint's curves and bakes the
 * character's take with cleanup filters on the server (`TakePanel`). With `review=HASH` the
 * page reviews one take instead of a scene, on a playhead shared with the other reviewers
 * (`ReviewMode`).
 *
 * This file is the page's wiring (state, the loop, connecting, each control's handler) and
 * runs past 600 lines for that reason: the work of each part lives in its own module
 * (`AssetLibrary`, `CharacterView`, `BoneView`, `FrameBuffer`, `Playback`, `JointPicker`,
 * `TakePanel`, `framing`).
 */
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

import { ControlClient, type PoseFrame, PoseStream, type Skeleton, type View, type ViewRejected, decodeRenderResponse } from "../src/index.js";
import { AssetLibrary } from "./asset_library.js";
import { CharacterView, type Shading, type Skinning, shadingOf } from "./character_view.js";
import { FrameBuffer, SLOWEST_GAP_TICKS, type Shown } from "./frame_buffer.js";
import { DEFAULT_DIRECTION, fitClipPlanes, frameBox } from "./framing.js";
import { JointPicker, jointsOnScreen } from "./joint_picker.js";
import { Playback } from "./playback.js";
import { ReviewMode } from "./review_mode.js";
import { TakePanel } from "./take_panel.js";
import "uplot/dist/uPlot.min.css";
import { rateDivisorFor } from "./stream_rate.js";

const $ = <T extends HTMLElement>(id: string): T => document.getElementById(id) as T;
const params = new URLSearchParams(location.hash.slice(1));
const errorBox = $("error");
const showError = (e: unknown): void => {
  errorBox.textContent = e instanceof Error ? e.message : String(e);
};

// Settings from the URL fragment (#token=…&scene=…&size=512x512&camera=…&shading=flat|toon|lit&msaa=true|false&skinning=cpu|gpu&budget=bytes/s&bones=1&review=<take asset hash>&ghost=<the take before cleanup>).
const tokenInput = $<HTMLInputElement>("token");
tokenInput.value = params.get("token") ?? localStorage.getItem("rigstream-token") ?? "";
const base = location.origin;
const fixedSize = params.get("size")?.split("x").map(Number);
const cameraParam = params.get("camera");
let shading: Shading = shadingOf(params.get("shading"));
/** Whether bones are drawn over every character's mesh (characters without one always show theirs). */
let bonesOn = params.get("bones") === "1";

const ui = {
  interp: $<HTMLInputElement>("interp"),
  loop: $<HTMLInputElement>("loop"),
  loopA: $<HTMLInputElement>("loop-a"),
  loopB: $<HTMLInputElement>("loop-b"),
  scrub: $<HTMLInputElement>("scrub"),
  play: $("play"),
  character: $<HTMLSelectElement>("character"),
  mode: $<HTMLSelectElement>("mode"),
  stats: $("stats"),
  t0: $("t0"),
  t1: $("t1"),
  serverFrame: $<HTMLImageElement>("server-frame"),
  budget: $<HTMLInputElement>("budget"),
  bones: $<HTMLInputElement>("bones"),
  joint: $("joint"),
};

// ---- three.js
const view = $("view");
/** Whether WebGL runs in software (SwiftShader, llvmpipe): there 4× multisampling costs more than it shows. */
function softwareGl(): boolean {
  const gl = document.createElement("canvas").getContext("webgl2");
  const info = gl?.getExtension("WEBGL_debug_renderer_info");
  const name = gl && info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
  gl?.getExtension("WEBGL_lose_context")?.loseContext();
  return /swiftshader|llvmpipe|softpipe|software/i.test(name);
}
const software = softwareGl();
// Multisampling unless WebGL is software, or as the URL's `msaa=true|false` says.
const msaa = params.has("msaa") ? params.get("msaa") !== "false" : !software;
// Skinning in JavaScript where WebGL is software (its vertex stage is most of a crowd's
// frame there), in the shader elsewhere, or as the URL's `skinning=cpu|gpu` says.
const skinningParam = params.get("skinning");
const skinning: Skinning = skinningParam === "cpu" || skinningParam === "gpu" ? skinningParam : software ? "cpu" : "gpu";
const renderer = new THREE.WebGLRenderer({ antialias: msaa, preserveDrawingBuffer: true });
renderer.setPixelRatio(fixedSize ? 1 : window.devicePixelRatio);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const litBackground = new THREE.Color(0x2e333d);
const flatBackground = new THREE.Color(0x000000);
scene.add(new THREE.HemisphereLight(0xffffff, 0x444455, 1.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(3, 6, 4);
scene.add(sun);
/** The ground: a 1 m grid at y = 0, resized to the scene when it is framed; hidden in `flat` shading, whose silhouettes the server's match. */
let grid = groundGrid(20, 1);
scene.add(grid);
function groundGrid(size: number, cell: number): THREE.GridHelper {
  const g = new THREE.GridHelper(size, Math.max(2, Math.round(size / cell)), 0x8a93a6, 0x4a505c);
  g.name = "ground";
  return g;
}
/** A grid that reaches past `box` on every side, its cells about a tenth of the scene (1, 2 or 5 × a power of ten). */
function fitGrid(box: THREE.Box3): void {
  const extent = Math.max(Math.abs(box.min.x), Math.abs(box.max.x), Math.abs(box.min.z), Math.abs(box.max.z), 1);
  const rough = extent / 10;
  const decade = 10 ** Math.floor(Math.log10(rough));
  const cell = [1, 2, 5, 10].map((m) => m * decade).find((c) => c >= rough) ?? decade * 10;
  const size = Math.ceil((4 * extent) / cell) * cell;
  const visible = grid.visible;
  scene.remove(grid);
  grid.geometry.dispose();
  (grid.material as THREE.Material).dispose();
  grid = groundGrid(size, cell);
  grid.visible = visible;
  scene.add(grid);
}
const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 1000);
camera.position.set(0, 2, 8);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 1, 0);
/** Whether the camera was placed (URL, scenario or framing); until then the first full frame is framed. */
let framed = false;
if (cameraParam) {
  const [p, t, f] = cameraParam.split(":");
  const v = (s: string | undefined) => (s ?? "0,0,0").split(",").map(Number);
  const [px = 0, py = 0, pz = 0] = v(p);
  const [tx = 0, ty = 0, tz = 0] = v(t);
  camera.position.set(px, py, pz);
  controls.target.set(tx, ty, tz);
  camera.fov = f ? Number(f) : 45;
  framed = true;
}
controls.update();

function resize(): void {
  const [w, h] = fixedSize ?? [view.clientWidth, view.clientHeight];
  renderer.setSize(w ?? 512, h ?? 512, !fixedSize);
  camera.aspect = (w ?? 1) / (h ?? 1);
  camera.updateProjectionMatrix();
  ui.serverFrame.style.width = `${w}px`;
  ui.serverFrame.style.height = `${h}px`;
}
window.addEventListener("resize", resize);
resize();

// ---- state
let client: ControlClient | null = null;
let assets: AssetLibrary | null = null;
let sceneId = "";
/** Bumped per opened scene, so an asset that arrives after a scene change is dropped. */
let sceneGeneration = 0;
let stream: PoseStream | null = null;
let frameSocket: WebSocket | null = null;
const views = new Map<number, CharacterView>();
/** Characters whose asset is loading (or failed to: not retried every frame). */
const loading = new Set<number>();
const buffer = new FrameBuffer();
const playback = new Playback(buffer);
let latest: PoseFrame | null = null;
let tickRate = 60;
/** The stream carries every `rateDivisor`-th tick (`rateDivisorFor` the scene's characters). */
let rateDivisor = 1;
let displayedTick = 0;
let latencyMs = 0;
/** The character list needs rebuilding (done once per drawn frame, not per character loaded). */
let listDirty = false;
/** Scenario names by character id (from the scene's state when it opens). */
const names = new Map<number, string>();
/** A character picked before its first pose arrived: focused when it has one. */
let pendingFocus: number | null = null;
/** When the scene was opened, and how long until every character the stream named was in the scene. */
let openedAt = performance.now();
let loadMs: number | null = null;

function character(id: number, skeleton: Skeleton): void {
  if (views.has(id) || loading.has(id) || !assets) return;
  const generation = sceneGeneration;
  loading.add(id);
  assets
    .template(skeleton.assetHash)
    .then((template) => {
      if (generation !== sceneGeneration || !loading.has(id)) return;
      loading.delete(id);
      const v = new CharacterView(id, skeleton, template, shading, skinning);
      v.showBones(bonesOn);
      const sel = joints.selected;
      if (sel?.id === id) v.bones?.select(sel.joint);
      views.set(id, v);
      scene.add(v.group);
      listDirty = true;
    })
    .catch(showError);
}

function removeCharacter(id: number): void {
  views.get(id)?.dispose();
  views.delete(id);
  loading.delete(id);
  listDirty = true;
}

// ---- joints: hover names one, a click selects it
const joints = new JointPicker(renderer.domElement, $("joint-tip"), () => views.values(), camera, (s) => {
  ui.joint.textContent = s ? `joint      ${s.name} (character ${names.get(s.id) ?? s.id})` : "";
});
ui.bones.checked = bonesOn;
ui.bones.onchange = () => {
  bonesOn = ui.bones.checked;
  for (const v of views.values()) v.showBones(bonesOn);
};

// ---- the take panel: the selected joint's curves, and baking the character's take
const take = new TakePanel(
  {
    curves: $("curves"),
    spikes: $<HTMLInputElement>("f-spikes"),
    butterworth: $<HTMLInputElement>("f-butter"),
    cutoff: $<HTMLInputElement>("f-cutoff"),
    footLock: $<HTMLInputElement>("f-lock"),
    handLock: $<HTMLInputElement>("f-hand-lock"),
    onto: $<HTMLSelectElement>("onto"),
    bake: $<HTMLButtonElement>("bake"),
    out: $("bake-out"),
    download: $<HTMLAnchorElement>("download"),
  },
  () => client,
  buffer,
  () => joints.selected,
  () => views.get(joints.selected?.id ?? Number(ui.character.value))?.skeleton.assetHash ?? null,
);

// ---- review mode: a take on a playhead shared through its review room (`#review=HASH`)
const reviewHash = params.get("review");
let review: ReviewMode | null = null;
async function startReview(c: ControlClient, hash: string): Promise<void> {
  const r = new ReviewMode(c, hash, reviewChanged, params.get("ghost"));
  review = r;
  scene.add(r.root);
  await r.start();
  frameBox(camera, controls.target, new THREE.Box3().setFromObject(r.root), { direction: DEFAULT_DIRECTION, margin: 1.4, minRadius: 0.5 });
  framed = true;
  $("review").style.display = "block";
  ui.scrub.oninput = () => r.set({ tS: (Number(ui.scrub.value) / 1000) * r.duration });
  ui.play.onclick = () => r.set({ playing: !r.playhead.playing });
  $<HTMLSelectElement>("speed").onchange = (e) => r.set({ speed: Number((e.target as HTMLSelectElement).value) });
  // The loop checkbox and its range loop the take (seconds into it) for everyone.
  ui.loopA.disabled = ui.loopB.disabled = false;
  ui.loopB.value = r.duration.toFixed(1);
  ui.loop.onchange = ui.loopA.onchange = ui.loopB.onchange = () =>
    r.set({ loop: ui.loop.checked ? [Number(ui.loopA.value), Math.max(Number(ui.loopB.value), Number(ui.loopA.value) + 0.1)] : null });
  $("r-drive").onclick = () => r.drive(!r.driving);
  $("r-mark").onclick = () => void r.addMarker(r.playhead.tS, $<HTMLInputElement>("r-note").value).catch(showError);
  reviewChanged();
}
function reviewChanged(): void {
  const r = review;
  if (!r) return;
  const who = r.driver === null ? "no one drives" : r.driving ? "you drive" : `member ${r.driver} drives`;
  $("r-status").textContent = `${who}${r.lastRefused ? `\nrefused: ${r.lastRefused}` : ""}`;
  $("r-drive").textContent = r.driving ? "let go" : "drive";
  $("r-markers").textContent = r.markers.map((m) => `${m.tS.toFixed(2)} s  ${m.note}`).join("\n");
}
function updateReview(dt: number, now: number): void {
  const r = review;
  if (!r) return;
  r.update(dt, now);
  if (document.activeElement !== ui.scrub && r.duration > 0) ui.scrub.value = String(Math.round((r.playhead.tS / r.duration) * 1000));
  ui.t0.textContent = "0.0";
  ui.t1.textContent = r.duration.toFixed(1);
  ui.play.textContent = r.playhead.playing ? "pause" : "play";
  if (document.activeElement !== ui.loop) ui.loop.checked = r.playhead.loop !== null;
}

// ---- the view: the orbit camera and a byte budget, sent when either changes
/** Bytes a second the stream may take; null: no view (every character at the subscription's rate). */
let budget: number | null = budgetOf(params.get("budget"));
ui.budget.value = budget === null ? "" : String(budget);
/** The last view handed to the stream, as a key of rounded figures (a still camera sends nothing). */
let viewKey = "";
let lastRejected: ViewRejected | null = null;
function budgetOf(s: string | null | undefined): number | null {
  const n = Number(s);
  return s && Number.isFinite(n) && n > 0 ? Math.round(n) : null;
}
/** The orbit camera as a view: camera-to-world pose (three.js cameras look along -z, as the wire's), fov and the drawing buffer's size. */
function cameraView(bytesPerS: number): View {
  const p = camera.position;
  const q = camera.quaternion;
  const size = renderer.getDrawingBufferSize(new THREE.Vector2());
  const px = (v: number): number => Math.min(16_384, Math.max(1, Math.round(v)));
  return {
    camera: {
      position: { x: p.x, y: p.y, z: p.z },
      orientation: { x: q.x, y: q.y, z: q.z, w: q.w },
      vfovRad: THREE.MathUtils.degToRad(camera.fov),
      viewportHeightPx: px(size.y),
      viewportWidthPx: px(size.x),
    },
    budgetBytesPerS: bytesPerS,
  };
}
/** A view's figures rounded (mm, 10⁻⁴ rad): views with the same key look the same. */
function keyOf(v: View): string {
  const c = v.camera;
  const r = (x: number, k: number): string => (Math.round(x * k) / k).toString();
  const metres = [c.position.x, c.position.y, c.position.z].map((x) => r(x, 1e3));
  const radians = [c.orientation.x, c.orientation.y, c.orientation.z, c.orientation.w, c.vfovRad].map((x) => r(x, 1e4));
  return [...metres, ...radians, c.viewportHeightPx, c.viewportWidthPx ?? 0, v.budgetBytesPerS].join(",");
}
/** Hands the stream the camera's view when it moved or the budget changed; the stream paces them to 10 a second. */
function updateView(): void {
  if (budget === null || !stream) return;
  const v = cameraView(budget);
  const key = keyOf(v);
  if (key === viewKey) return;
  viewKey = key;
  stream.setView(v);
}

function onFrame(f: PoseFrame): void {
  latest = f;
  latencyMs = f.receivedMs - f.serverTimeUnixNs / 1e6;
  for (const r of f.removed) removeCharacter(r);
  for (const [id, p] of f.characters) character(id, p.skeleton);
  buffer.push(f);
}

// ---- the loop: advance the playhead, pose, draw, report
const timings = { frames: [] as number[], work: [] as number[] };
const TIMING_WINDOW = 120;
const record = (xs: number[], x: number): void => {
  xs.push(x);
  if (xs.length > TIMING_WINDOW) xs.shift();
};
const median = (xs: number[]): number | null => {
  if (xs.length === 0) return null;
  const s = [...xs].sort((a, b) => a - b);
  return s[s.length >> 1] ?? null;
};
let fps = 0;
/** Frames drawn since the page opened. */
let drawn = 0;
let frames = 0;
let lastFpsAt = performance.now();
let lastBytes = 0;
let bandwidth = 0;
let last = performance.now();

function loop(now: number): void {
  const dt = (now - last) / 1000;
  record(timings.frames, now - last);
  last = now;
  const shown = advance(dt);
  if (shown) show(shown);
  // The timeline and the stats panel are text the page lays out again on each change:
  // updated at most every 100 ms, not on every frame (a crowd's frames in software GL are
  // slow enough without it).
  const panels = now - lastPanelsAt >= 100;
  if (panels) {
    updateTimeline();
    lastPanelsAt = now;
  }
  if (listDirty) refreshCharacterList();
  noteLoaded(now);
  controls.update();
  updateView();
  take.update(now);
  if (review) updateReview(dt, now);
  renderer.render(scene, camera);
  record(timings.work, performance.now() - now);
  drawn++;
  updateStats(now, panels);
  requestAnimationFrame(loop);
}
let lastPanelsAt = -Infinity;

function advance(dt: number): Shown | null {
  // With a view, characters come at their own rates, down to every 6th tick: play that far
  // behind so each is blended between its own poses rather than held.
  const behind = budget === null ? rateDivisor : Math.max(rateDivisor, SLOWEST_GAP_TICKS);
  const delayS = ui.interp.checked ? behind / tickRate : 0;
  // When no frame comes for a while (a paused scene), live shows the newest as it is.
  const stale = latest !== null && Date.now() - latest.receivedMs > 3000 * Math.max(delayS, 1 / 60);
  return playback.step(dt, { interpolate: ui.interp.checked, delayS, stale });
}

/** What was last posed, so a held frame (paused, or a paused scene) is not posed again every frame. */
let posed: { shown: Shown | null; views: number } = { shown: null, views: 0 };

function show(shown: Shown): void {
  displayedTick = shown.tick;
  if (posed.shown !== shown || posed.views !== views.size) {
    for (const [id, p] of shown.poses) views.get(id)?.apply(p);
    posed = { shown, views: views.size };
  }
  if (!framed && views.size > 0 && views.size === shown.poses.size) frameAll();
  if (pendingFocus !== null && views.get(pendingFocus)?.lastPose) focusCharacter(pendingFocus);
}

function updateTimeline(): void {
  const first = buffer.first?.t ?? 0;
  const newest = buffer.newest?.t ?? 0;
  if (document.activeElement !== ui.scrub) ui.scrub.value = String(Math.round(playback.fraction() * 1000));
  ui.t0.textContent = first.toFixed(1);
  ui.t1.textContent = newest.toFixed(1);
  const offsets = playback.loopOffsets();
  ui.loopA.disabled = ui.loopB.disabled = offsets === null;
  if (offsets && document.activeElement !== ui.loopA) ui.loopA.value = offsets.start.toFixed(1);
  if (offsets && document.activeElement !== ui.loopB) ui.loopB.value = offsets.end.toFixed(1);
  ui.play.textContent = playback.mode === "paused" ? "play" : "pause";
}

function noteLoaded(now: number): void {
  const named = stream?.decoder.characterIds().length ?? 0;
  if (loadMs === null && named > 0 && views.size >= named) loadMs = now - openedAt;
}

function updateStats(now: number, write: boolean): void {
  frames++;
  if (now - lastFpsAt >= 1000) {
    const bytes = (stream?.status.bytes ?? 0) + frameBytes;
    bandwidth = ((bytes - lastBytes) * 1000) / (now - lastFpsAt);
    lastBytes = bytes;
    fps = (frames * 1000) / (now - lastFpsAt);
    frames = 0;
    lastFpsAt = now;
  }
  if (!write) return;
  ui.stats.textContent =
    `fps        ${fps.toFixed(0)}\n` +
    `tick       ${displayedTick} (received ${latest?.tick ?? "-"})\n` +
    `characters ${views.size} shown, ${loading.size} loading\n` +
    `bandwidth  ${(bandwidth / 1024).toFixed(1)} KiB/s\n` +
    `latency    ${latencyMs.toFixed(1)} ms\n` +
    `buffer     ${buffer.length} frames, ${buffer.durationS.toFixed(1)} s, ${(buffer.bytes / 2 ** 20).toFixed(0)} MiB\n` +
    `stream     ${stream?.status.state ?? "-"}, ${stream?.status.reconnects ?? 0} reconnects, ${(tickRate / rateDivisor).toFixed(0)} Hz` +
    viewStats();
}

/** The view's line of the stats panel: the budget, the bandwidth's share of it, views sent, coalesced and refused. */
function viewStats(): string {
  if (budget === null) return "";
  const v = stream?.status.views;
  const share = budget > 0 ? (100 * bandwidth) / budget : 0;
  const refused = lastRejected ? `\nrefused    ${lastRejected.field || "rate"}: ${lastRejected.reason}` : "";
  return `\nview       ${(budget / 1000).toFixed(0)} kB/s budget (${share.toFixed(0)} % used), ${v?.sent ?? 0} sent, ${v?.coalesced ?? 0} coalesced, ${v?.rejected ?? 0} refused` + refused;
}

/** Frames every shown character from the default direction. */
function frameAll(): void {
  const box = new THREE.Box3();
  for (const v of views.values()) box.union(v.bounds());
  fitGrid(box);
  if (frameBox(camera, controls.target, box, { direction: DEFAULT_DIRECTION, margin: 1.4, minRadius: 0.5 })) framed = true;
}

/** Points the orbit camera at the character and backs off until its bounding box fills the view. */
function focusCharacter(id: number): void {
  const v = views.get(id);
  pendingFocus = v?.lastPose ? null : id;
  if (!v?.lastPose) return;
  if (!frameBox(camera, controls.target, v.bounds(), { margin: 1.3, minRadius: 0.3 })) return;
  framed = true;
  controls.update();
  if (frameSocket) void openFrameStream().catch(showError);
}

// ---- server-rendered frames
let frameBytes = 0;
let lastUrl = "";
function cameraQuery(): string {
  const p = camera.position;
  const t = controls.target;
  return `${p.x},${p.y},${p.z}:${t.x},${t.y},${t.z}:${camera.fov}`;
}
async function openFrameStream(): Promise<void> {
  closeFrameStream();
  if (!client || !sceneId) return;
  const ticket = await client.ticket(sceneId);
  const [w, h] = fixedSize ?? [view.clientWidth, view.clientHeight];
  const q = new URLSearchParams({ ticket, fps: "10", width: String(Math.min(w ?? 512, 2048)), height: String(Math.min(h ?? 512, 2048)), camera: cameraQuery(), shading });
  const ws = new WebSocket(`${base.replace(/^http/, "ws")}/v1/scenes/${sceneId}/frames?${q}`);
  ws.binaryType = "arraybuffer";
  ws.onmessage = (ev) => {
    const bytes = new Uint8Array(ev.data as ArrayBuffer);
    frameBytes += bytes.length;
    const r = decodeRenderResponse(bytes);
    const url = URL.createObjectURL(new Blob([new Uint8Array(r.image)], { type: r.format === "IMAGE_FORMAT_PNG" ? "image/png" : "image/jpeg" }));
    ui.serverFrame.src = url;
    if (lastUrl) URL.revokeObjectURL(lastUrl);
    lastUrl = url;
    displayedTick = r.tick;
  };
  ws.onclose = (ev) => {
    if (frameSocket === ws && ev.code !== 1000) showError(`frame stream closed: ${ev.code} ${ev.reason}`);
  };
  frameSocket = ws;
}
function closeFrameStream(): void {
  frameSocket?.close(1000);
  frameSocket = null;
}

// ---- connecting
async function connect(): Promise<void> {
  errorBox.textContent = "";
  const token = tokenInput.value.trim();
  if (!token) {
    showError("paste a token (the server writes the operator's to DATA_DIR/admin-token)");
    return;
  }
  localStorage.setItem("rigstream-token", token);
  const c = new ControlClient(base, token);
  client = c;
  assets = new AssetLibrary((hash) => c.assetBytes(hash));
  void take.refreshTargets().catch(showError);
  if (reviewHash) {
    await startReview(c, reviewHash);
    return;
  }
  const scenes = await c.listScenes();
  const select = $<HTMLSelectElement>("scene");
  select.innerHTML = "";
  for (const s of scenes) select.add(new Option(`${s.name} (${s.characterCount})`, s.id));
  const wanted = params.get("scene");
  select.value = wanted && scenes.some((s) => s.id === wanted) ? wanted : (scenes[0]?.id ?? "");
  await openScene(select.value);
}

async function openScene(id: string): Promise<void> {
  stream?.stop();
  closeFrameStream();
  for (const v of views.values()) v.dispose();
  views.clear();
  loading.clear();
  buffer.clear();
  playback.goLive();
  ui.loop.checked = false;
  sceneGeneration++;
  openedAt = performance.now();
  loadMs = null;
  listDirty = true;
  sceneId = id;
  if (!client || !id) return;
  const c = client;
  const info = await c.getScene(id);
  tickRate = info.tickRateHz || 60;
  rateDivisor = rateDivisorFor(info.characterCount, tickRate);
  // The scenario's camera, unless the URL names one.
  const state = await c.state(id);
  names.clear();
  for (const ch of state.characters ?? []) if (ch.name) names.set(Number(ch.characterId ?? 0), ch.name);
  if (!cameraParam) {
    const cam = state.scenarioCamera;
    if (cam?.position && cam.target) {
      camera.position.set(cam.position.x ?? 0, cam.position.y ?? 0, cam.position.z ?? 0);
      controls.target.set(cam.target.x ?? 0, cam.target.y ?? 0, cam.target.z ?? 0);
      camera.fov = cam.fovYDeg || 45;
      fitClipPlanes(camera, camera.position.distanceTo(controls.target));
      controls.update();
      framed = true;
    }
  }
  lastRejected = null;
  const first = budget === null ? undefined : cameraView(budget);
  stream = new PoseStream({
    url: async () => `${base.replace(/^http/, "ws")}/v1/scenes/${id}/stream?ticket=${await c.ticket(id)}`,
    request: { sceneId: id, profile: "PROFILE_EXACT", events: true, rateDivisor },
    view: first,
    onFrame,
    onError: showError,
    onViewRejected: (r) => {
      lastRejected = r;
    },
  });
  viewKey = first ? keyOf(first) : "";
  stream.start();
  if (ui.mode.value === "server") await openFrameStream();
}

function refreshCharacterList(): void {
  listDirty = false;
  const select = ui.character;
  const current = select.value;
  select.innerHTML = "";
  for (const id of [...views.keys()].sort((a, b) => a - b)) select.add(new Option(names.get(id) ?? `character ${id}`, String(id)));
  if (current) select.value = current;
}

/** Picks the character the keyboard drives, and focuses the camera on it. */
function selectCharacter(id: number): void {
  if (listDirty) refreshCharacterList();
  ui.character.value = String(id);
  focusCharacter(id);
}

// ---- keyboard drive: the selected character's `gait` blend space and heading
const drive = new Map<number, { x: number; started: boolean }>();
const driveAcks: Array<{ key: string; id: number; ack: unknown }> = [];
async function driveKey(key: string): Promise<void> {
  const id = Number(ui.character.value);
  if (!client || !sceneId || !Number.isFinite(id) || !views.has(id)) return;
  const d = drive.get(id) ?? { x: 0, started: false };
  drive.set(id, d);
  const commands: unknown[] = [];
  if (key === "w" || key === "s") {
    d.x = Math.min(Math.max(d.x + (key === "w" ? 0.5 : -0.5), 0), 2.5);
    commands.push(d.started ? { characterId: String(id), setParam: { x: d.x, durationS: 0.4 } } : { characterId: String(id), playSpace: { space: "gait", fadeInS: 0.4, x: d.x } });
    d.started = true;
  } else if (key === "a" || key === "d") {
    const p = views.get(id)?.lastPose;
    if (!p) return;
    const w = p.world;
    const q = new THREE.Quaternion(w[3], w[4], w[5], w[6]);
    q.premultiply(new THREE.Quaternion().setFromAxisAngle(new THREE.Vector3(0, 1, 0), ((key === "a" ? 15 : -15) * Math.PI) / 180));
    commands.push({
      characterId: String(id),
      world: { translation: { x: w[0], y: w[1], z: w[2] }, rotation: { x: q.x, y: q.y, z: q.z, w: q.w }, scale: { x: w[7], y: w[8], z: w[9] } },
    });
  } else {
    return;
  }
  const ack = await client.commands(sceneId, commands).catch(showError);
  if (ack) driveAcks.push({ key, id, ack });
}
window.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement && e.target.type !== "checkbox") return;
  void driveKey(e.key.toLowerCase());
});

// ---- controls
ui.play.onclick = () => {
  if (playback.mode === "paused") playback.play();
  else playback.pause();
};
$("live").onclick = () => {
  playback.goLive();
  ui.loop.checked = false;
};
$("server-pause").onclick = async () => {
  if (!client || !sceneId) return;
  const s = await client.getScene(sceneId);
  await client.pause(sceneId, !s.paused).catch(showError);
  $("server-pause").textContent = s.paused ? "pause scene" : "resume scene";
};
$("server-step").onclick = () => void client?.step(sceneId, 1).catch(showError);
$<HTMLSelectElement>("speed").onchange = (e) => {
  playback.speed = Number((e.target as HTMLSelectElement).value);
};
ui.scrub.oninput = () => playback.scrub(Number(ui.scrub.value) / 1000);
ui.loop.onchange = () => playback.setLoop(ui.loop.checked);
ui.loopA.onchange = ui.loopB.onchange = () => {
  if (playback.looping) playback.setLoopOffsets({ start: Number(ui.loopA.value), end: Number(ui.loopB.value) });
};
ui.character.onchange = () => focusCharacter(Number(ui.character.value));
ui.mode.onchange = async () => {
  const server = ui.mode.value === "server";
  renderer.domElement.style.visibility = server ? "hidden" : "visible";
  ui.serverFrame.style.display = server ? "block" : "none";
  if (server) await openFrameStream().catch(showError);
  else closeFrameStream();
};
$<HTMLSelectElement>("shading").value = shading;
function applyShading(): void {
  scene.background = shading === "flat" ? flatBackground : litBackground;
  grid.visible = shading !== "flat";
  for (const v of views.values()) v.setShading(shading);
}
$<HTMLSelectElement>("shading").onchange = (e) => {
  shading = shadingOf((e.target as HTMLSelectElement).value);
  applyShading();
  if (frameSocket) void openFrameStream();
};
controls.addEventListener("end", () => {
  if (frameSocket) void openFrameStream();
});
$("drop").onclick = () => stream?.dropConnection();
ui.budget.onchange = () => {
  budget = budgetOf(ui.budget.value);
  updateView();
};
$<HTMLSelectElement>("scene").onchange = (e) => void openScene((e.target as HTMLSelectElement).value).catch(showError);
tokenInput.onchange = () => void connect().catch(showError);
applyShading();

// ---- read-only hooks for tests and the console (and a few actions a user could click)
declare global {
  interface Window {
    rigstreamViewer: unknown;
  }
}
window.rigstreamViewer = {
  /** Characters with loaded meshes. */
  characters: () => [...views.keys()],
  /** The character list's labels, in list order (scenario names, `character N` for the unnamed). */
  labels: () => [...ui.character.options].map((o) => o.text),
  /** The ground grid: shown, and its side in scene units. */
  ground: () => ({ visible: grid.visible, size: new THREE.Box3().setFromObject(grid).getSize(new THREE.Vector3()).x }),
  /** Metres per file unit each character's asset was imported at (its scenario `scale`). */
  scales: () => Object.fromEntries([...views].map(([id, v]) => [id, v.scale])),
  /** The tick on screen, the newest received, frames buffered. */
  ticks: () => ({ displayed: displayedTick, received: latest?.tick ?? -1, buffered: buffer.length }),
  /**
   * Load and draw figures: characters the stream named, those in the three.js scene, glTF
   * parses, ms from opening the scene until all were in it, the median ms between drawn
   * frames (of the last 120) and of the work in one, frames drawn, and the buffer's extent.
   */
  stats: () => ({
    named: stream?.decoder.characterIds().length ?? 0,
    inScene: [...views.values()].filter((v) => v.group.parent === scene).length,
    parses: assets?.parses ?? 0,
    loadMs,
    frameMs: median(timings.frames),
    workMs: median(timings.work),
    drawn,
    buffer: { frames: buffer.length, seconds: buffer.durationS, bytes: buffer.bytes },
    playback: playback.mode,
    rateDivisor,
    msaa,
    skinning,
  }),
  /** The last 120 intervals between drawn frames, ms, oldest first. */
  frameTimes: () => [...timings.frames],
  /** The orbit camera: position and target. */
  camera: () => ({ position: camera.position.toArray(), target: controls.target.toArray() }),
  /** Moves the orbit camera, as dragging it would. */
  setCamera: (position: [number, number, number], target: [number, number, number]) => {
    camera.position.set(...position);
    controls.target.set(...target);
    controls.update();
  },
  /** The view: the budget (null: none), views sent, coalesced and refused, the last refusal. */
  view: () => ({ budget, ...(stream?.status.views ?? { sent: 0, coalesced: 0, rejected: 0 }), lastRejected }),
  /** The newest received frame: its tick and how many characters it carried. */
  lastFrame: () => ({ tick: latest?.tick ?? -1, characters: latest?.characters.size ?? 0 }),
  morphInfluences: (id: number) => views.get(id)?.morphInfluences() ?? [],
  /** Characters drawn as bones only (no mesh). */
  bonesOnly: () => [...views].filter(([, v]) => v.bonesOnly).map(([id]) => id),
  /** A character's joints in the last drawn pose, in CSS pixels of the canvas (none unless its bones show). */
  jointsOnScreen: (id: number) => {
    const v = views.get(id);
    const [w, h] = joints.size();
    return v ? jointsOnScreen(v, camera, w, h) : [];
  },
  /** Review mode: the playhead, who drives, the markers; and the driver's actions. */
  review: () =>
    review && { ...review.playhead, ghost: review.root.getObjectByName("ghost") !== undefined, duration: review.duration, you: review.you, driver: review.driver, driving: review.driving, markers: review.markers, received: review.received, delivery: [...review.delivery], lastRefused: review.lastRefused },
  reviewDrive: (on: boolean) => review?.drive(on),
  reviewSet: (p: { tS?: number; playing?: boolean; speed?: number; loop?: [number, number] | null }) => review?.set(p),
  reviewAddMarker: (tS: number, note: string) => review?.addMarker(tS, note),
  /** The take panel: points in the curves, the form's filters, the last bake. */
  take: () => ({ points: take.points, filters: take.filters(), lastBake: take.lastBake }),
  /** The joint the tooltip names, and the selected one. */
  joints: () => ({ hovered: joints.hovered?.name ?? null, selected: joints.selected, tip: $("joint-tip").textContent }),
  morphNames: (id: number) => views.get(id)?.skeleton.morphSets.flatMap((s) => s.names) ?? [],
  /** As picking it in the character list: the keyboard drives it and the camera focuses on it. */
  selectCharacter,
  error: () => errorBox.textContent ?? "",
  /** Keyboard-drive commands the server acknowledged. */
  driveAcks: () => driveAcks,
  stream: () => stream?.status,
  dropConnection: () => stream?.dropConnection(),
  fps: () => fps,
};

requestAnimationFrame(loop);
if (tokenInput.value) connect().catch(showError);
