/**
 * The rigstream viewer: subscribes to a scene's pose stream over WebSocket (ticket auth),
 * loads each character's glTF from the server and drives three.js SkinnedMesh bone matrices
 * and morphTargetInfluences from the decoded frames, so the browser's GPU skins and morphs.
 * Or shows the server-rendered frame stream instead. A client-side buffer of received
 * frames gives pause, scrub, loop and speed; frames are interpolated when drawing faster
 * than the stream.
 */
import * as THREE from "three";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

import {
  type CharacterPose,
  ControlClient,
  type PoseFrame,
  PoseStream,
  type Skeleton,
  decodeRenderResponse,
  modelMatrices,
  skinPalette,
} from "../src/index.js";

const $ = <T extends HTMLElement>(id: string): T => document.getElementById(id) as T;
const params = new URLSearchParams(location.hash.slice(1));
const errorBox = $("error");
const showError = (e: unknown): void => {
  errorBox.textContent = e instanceof Error ? e.message : String(e);
};

// ---- settings from the URL fragment (#token=…&scene=…&size=512x512&camera=…&shading=flat)
const tokenInput = $<HTMLInputElement>("token");
tokenInput.value = params.get("token") ?? localStorage.getItem("rigstream-token") ?? "";
const base = location.origin;
const fixedSize = params.get("size")?.split("x").map(Number);

// ---- three.js
const view = $("view");
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(fixedSize ? 1 : window.devicePixelRatio);
view.appendChild(renderer.domElement);
const scene = new THREE.Scene();
const litBackground = new THREE.Color(0x2e333d);
scene.background = litBackground;
scene.add(new THREE.HemisphereLight(0xffffff, 0x444455, 1.2));
const sun = new THREE.DirectionalLight(0xffffff, 1.6);
sun.position.set(3, 6, 4);
scene.add(sun);
const camera = new THREE.PerspectiveCamera(45, 1, 0.05, 1000);
camera.position.set(0, 2, 8);
const controls = new OrbitControls(camera, renderer.domElement);
controls.target.set(0, 1, 0);
let framed = false;
const cameraParam = params.get("camera");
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
  const img = $<HTMLImageElement>("server-frame");
  img.style.width = `${w}px`;
  img.style.height = `${h}px`;
}
window.addEventListener("resize", resize);
resize();

// ---- characters
const flatMaterial = new THREE.MeshBasicMaterial({ color: 0xffffff });
let shading = params.get("shading") === "flat" ? "flat" : "lit";

/** One character's meshes, detached from the glTF hierarchy and driven from its pose. */
class CharacterView {
  readonly group = new THREE.Group();
  private skinned: Array<{ mesh: THREE.SkinnedMesh; skin: number }> = [];
  private rigid: Array<{ mesh: THREE.Mesh; joint: number }> = [];
  private morphs: Array<{ mesh: THREE.Mesh; offset: number; count: number }> = [];
  private materials = new Map<THREE.Mesh, THREE.Material | THREE.Material[]>();
  private palette = new Float32Array(0);
  lastPose: CharacterPose | null = null;

  constructor(
    readonly id: number,
    readonly skeleton: Skeleton,
    gltf: { scene: THREE.Object3D; parser: { associations: Map<THREE.Object3D, { nodes?: number }>; json: { nodes?: Array<{ skin?: number }> } } },
  ) {
    const jointOfNode = new Map<number, number>();
    skeleton.sourceIndex.forEach((node, j) => jointOfNode.set(node, j));
    const nodeOf = (o: THREE.Object3D | null): number | undefined => {
      for (let x = o; x; x = x.parent) {
        const a = gltf.parser.associations.get(x);
        if (a?.nodes !== undefined) return a.nodes;
      }
      return undefined;
    };
    const meshes: THREE.Mesh[] = [];
    gltf.scene.updateMatrixWorld(true);
    gltf.scene.traverse((o) => {
      if ((o as THREE.Mesh).isMesh) meshes.push(o as THREE.Mesh);
    });
    for (const mesh of meshes) {
      const node = nodeOf(mesh);
      const joint = node === undefined ? undefined : jointOfNode.get(node);
      if (joint === undefined) continue;
      this.group.add(mesh);
      mesh.matrixAutoUpdate = false;
      mesh.matrix.identity();
      mesh.frustumCulled = false;
      this.materials.set(mesh, mesh.material);
      const sm = mesh as THREE.SkinnedMesh;
      const skinIndex = node === undefined ? undefined : gltf.parser.json.nodes?.[node]?.skin;
      if (sm.isSkinnedMesh && skinIndex !== undefined && skeleton.skins[skinIndex]) {
        sm.bindMode = THREE.DetachedBindMode;
        sm.bindMatrix.identity();
        sm.bindMatrixInverse.identity();
        // The palette comes from the stream: three.js must not recompute it.
        sm.skeleton.update = () => {};
        this.skinned.push({ mesh: sm, skin: skinIndex });
      } else {
        this.rigid.push({ mesh, joint });
      }
      const set = skeleton.morphSets.find((s) => s.joint === joint);
      if (set && mesh.morphTargetInfluences) this.morphs.push({ mesh, offset: set.offset, count: mesh.morphTargetInfluences.length });
    }
    this.setShading(shading);
  }

  setShading(s: string): void {
    for (const [mesh, m] of this.materials) mesh.material = s === "flat" ? flatMaterial : m;
  }

  /** Poses the meshes: bone palettes, rigid node matrices, morph weights. */
  apply(p: CharacterPose): void {
    this.lastPose = p;
    const model = modelMatrices(this.skeleton.parents, p.local, p.world);
    for (const { mesh, skin } of this.skinned) {
      const s = this.skeleton.skins[skin];
      if (!s) continue;
      if (this.palette.length < s.joints.length * 16) this.palette = new Float32Array(s.joints.length * 16);
      skinPalette(model, s.joints, s.inverseBind, this.palette);
      mesh.skeleton.boneMatrices?.set(this.palette.subarray(0, s.joints.length * 16));
      if (mesh.skeleton.boneTexture) mesh.skeleton.boneTexture.needsUpdate = true;
    }
    for (const { mesh, joint } of this.rigid) {
      mesh.matrix.fromArray(Array.from(model.subarray(joint * 16, joint * 16 + 16)));
    }
    for (const { mesh, offset, count } of this.morphs) {
      const inf = mesh.morphTargetInfluences;
      if (!inf) continue;
      for (let i = 0; i < count; i++) inf[i] = p.morph[offset + i] ?? 0;
    }
  }

  morphInfluences(): number[] {
    return this.morphs.flatMap(({ mesh }) => [...(mesh.morphTargetInfluences ?? [])]);
  }
}

// ---- state
let client: ControlClient | null = null;
let sceneId = "";
let stream: PoseStream | null = null;
let frameSocket: WebSocket | null = null;
const views = new Map<number, CharacterView>();
const loading = new Map<number, Promise<void>>();
const assetCache = new Map<string, Promise<ArrayBuffer>>();
const loader = new GLTFLoader();
/** Received frames, each with every character's latest pose. */
const buffer: Array<{ t: number; tick: number; poses: Map<number, CharacterPose> }> = [];
const MAX_BUFFER = 1800;
let latest: PoseFrame | null = null;
let tickRate = 60;
let live = true;
let playing = true;
let playhead = 0;
let speed = 1;
let displayedTick = 0;
let latencyMs = 0;

function character(id: number, skeleton: Skeleton): void {
  if (views.has(id) || loading.has(id) || !client) return;
  const c = client;
  const p = (async () => {
    let bytes = assetCache.get(skeleton.assetHash);
    if (!bytes) {
      bytes = c.assetBytes(skeleton.assetHash);
      assetCache.set(skeleton.assetHash, bytes);
    }
    const gltf = await loader.parseAsync((await bytes).slice(0), "");
    const v = new CharacterView(id, skeleton, gltf as unknown as ConstructorParameters<typeof CharacterView>[2]);
    views.set(id, v);
    scene.add(v.group);
    refreshCharacterList();
  })().catch(showError);
  loading.set(id, p);
}

function onFrame(f: PoseFrame): void {
  latest = f;
  latencyMs = f.receivedMs - f.serverTimeUnixNs / 1e6;
  const prev = buffer[buffer.length - 1]?.poses ?? new Map<number, CharacterPose>();
  const poses = new Map(prev);
  for (const r of f.removed) {
    poses.delete(r);
    const v = views.get(r);
    if (v) scene.remove(v.group);
    views.delete(r);
    loading.delete(r);
  }
  for (const [id, p] of f.characters) {
    poses.set(id, p);
    character(id, p.skeleton);
  }
  if (buffer.length > 0 && f.simTimeS < (buffer[buffer.length - 1]?.t ?? 0)) buffer.length = 0; // a seek back
  buffer.push({ t: f.simTimeS, tick: f.tick, poses });
  if (buffer.length > MAX_BUFFER) buffer.shift();
}

const lerp = (a: Float32Array, b: Float32Array, s: number): Float32Array => {
  const out = new Float32Array(a.length);
  for (let i = 0; i < a.length; i++) out[i] = (a[i] ?? 0) + ((b[i] ?? 0) - (a[i] ?? 0)) * s;
  return out;
};

/** Transform rows blended: lerp t and s, nlerp r (shortest path). */
function blendRows(a: Float32Array, b: Float32Array, s: number): Float32Array {
  const out = lerp(a, b, s);
  for (let o = 0; o + 10 <= a.length; o += 10) {
    const dot = (a[o + 3] ?? 0) * (b[o + 3] ?? 0) + (a[o + 4] ?? 0) * (b[o + 4] ?? 0) + (a[o + 5] ?? 0) * (b[o + 5] ?? 0) + (a[o + 6] ?? 0) * (b[o + 6] ?? 0);
    const sign = dot < 0 ? -1 : 1;
    let n = 0;
    for (let k = 3; k < 7; k++) {
      out[o + k] = (a[o + k] ?? 0) * (1 - s) + sign * (b[o + k] ?? 0) * s;
      n += (out[o + k] ?? 0) ** 2;
    }
    n = Math.sqrt(n) || 1;
    for (let k = 3; k < 7; k++) out[o + k] = (out[o + k] ?? 0) / n;
  }
  return out;
}

function poseAt(t: number): { tick: number; poses: Map<number, CharacterPose> } | null {
  if (buffer.length === 0) return null;
  let i = buffer.length - 1;
  while (i > 0 && (buffer[i]?.t ?? 0) > t) i--;
  const a = buffer[i];
  const b = buffer[i + 1];
  if (!a) return null;
  if (!b || !$<HTMLInputElement>("interp").checked || b.t <= a.t) return a;
  const s = Math.min(Math.max((t - a.t) / (b.t - a.t), 0), 1);
  const poses = new Map<number, CharacterPose>();
  for (const [id, pa] of a.poses) {
    const pb = b.poses.get(id);
    if (!pb) {
      poses.set(id, pa);
      continue;
    }
    poses.set(id, { ...pa, world: blendRows(pa.world, pb.world, s), local: blendRows(pa.local, pb.local, s), morph: lerp(pa.morph, pb.morph, s) });
  }
  return { tick: s < 0.5 ? a.tick : b.tick, poses };
}

// ---- the loop
let fps = 0;
let frames = 0;
let lastFpsAt = performance.now();
let lastBytes = 0;
let bandwidth = 0;
let last = performance.now();
function loop(now: number): void {
  const dt = (now - last) / 1000;
  last = now;
  const first = buffer[0]?.t ?? 0;
  const newest = buffer[buffer.length - 1]?.t ?? 0;
  const delay = $<HTMLInputElement>("interp").checked ? 1 / tickRate : 0;
  if (live) {
    // One tick behind the newest frame, so there is a next frame to interpolate towards;
    // when none comes (a paused scene), catch up to the newest.
    const stale = latest !== null && Date.now() - latest.receivedMs > 3000 * Math.max(delay, 1 / 60);
    playhead = stale ? newest : Math.max(first, newest - delay);
  } else if (playing) {
    playhead += dt * speed;
    const loopOn = $<HTMLInputElement>("loop").checked;
    const a = Number($<HTMLInputElement>("loop-a").value);
    const b = Number($<HTMLInputElement>("loop-b").value);
    if (loopOn && b > a && (playhead > b || playhead < a)) playhead = a;
    if (playhead >= newest) playhead = newest;
  }
  const shown = poseAt(playhead);
  if (shown) {
    displayedTick = shown.tick;
    for (const [id, p] of shown.poses) views.get(id)?.apply(p);
    if (!framed && views.size > 0 && views.size === shown.poses.size) frameAll(shown.poses);
  }
  const scrub = $<HTMLInputElement>("scrub");
  if (document.activeElement !== scrub) scrub.value = String(newest > first ? Math.round(((playhead - first) / (newest - first)) * 1000) : 1000);
  $("t0").textContent = first.toFixed(1);
  $("t1").textContent = newest.toFixed(1);
  controls.update();
  renderer.render(scene, camera);
  frames++;
  if (now - lastFpsAt >= 1000) {
    const bytes = (stream?.status.bytes ?? 0) + frameBytes;
    bandwidth = ((bytes - lastBytes) * 1000) / (now - lastFpsAt);
    lastBytes = bytes;
    fps = (frames * 1000) / (now - lastFpsAt);
    frames = 0;
    lastFpsAt = now;
  }
  $("stats").textContent =
    `fps        ${fps.toFixed(0)}\n` +
    `tick       ${displayedTick} (received ${latest?.tick ?? "-"})\n` +
    `bandwidth  ${(bandwidth / 1024).toFixed(1)} KiB/s\n` +
    `latency    ${latencyMs.toFixed(1)} ms\n` +
    `buffer     ${buffer.length} frames\n` +
    `stream     ${stream?.status.state ?? "-"}, ${stream?.status.reconnects ?? 0} reconnects`;
  requestAnimationFrame(loop);
}

function frameAll(poses: Map<number, CharacterPose>): void {
  const box = new THREE.Box3();
  for (const [id, p] of poses) {
    const v = views.get(id);
    if (!v) continue;
    const m = modelMatrices(p.skeleton.parents, p.local, p.world);
    for (let j = 0; j < p.skeleton.parents.length; j++) box.expandByPoint(new THREE.Vector3(m[j * 16 + 12], m[j * 16 + 13], m[j * 16 + 14]));
  }
  if (box.isEmpty()) return;
  const c = box.getCenter(new THREE.Vector3());
  const r = Math.max(box.getSize(new THREE.Vector3()).length() * 0.7, 0.5);
  controls.target.copy(c);
  camera.position.copy(c).add(new THREE.Vector3(0.45, 0.3, 1).normalize().multiplyScalar(r / Math.sin((camera.fov * Math.PI) / 360)));
  framed = true;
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
    const img = $<HTMLImageElement>("server-frame");
    img.src = url;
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
  client = new ControlClient(base, token);
  const scenes = await client.listScenes();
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
  for (const v of views.values()) scene.remove(v.group);
  views.clear();
  loading.clear();
  buffer.length = 0;
  sceneId = id;
  if (!client || !id) return;
  const c = client;
  const info = await c.getScene(id);
  tickRate = info.tickRateHz || 60;
  // The scenario's camera, unless the URL names one.
  if (!cameraParam) {
    const cam = (await c.state(id)).scenarioCamera;
    if (cam?.position && cam.target) {
      camera.position.set(cam.position.x ?? 0, cam.position.y ?? 0, cam.position.z ?? 0);
      controls.target.set(cam.target.x ?? 0, cam.target.y ?? 0, cam.target.z ?? 0);
      camera.fov = cam.fovYDeg || 45;
      camera.updateProjectionMatrix();
      controls.update();
      framed = true;
    }
  }
  stream = new PoseStream({
    url: async () => `${base.replace(/^http/, "ws")}/v1/scenes/${id}/stream?ticket=${await c.ticket(id)}`,
    request: { sceneId: id, profile: "PROFILE_EXACT", events: true },
    onFrame,
    onError: showError,
  });
  stream.start();
  if ($<HTMLSelectElement>("mode").value === "server") await openFrameStream();
}

function refreshCharacterList(): void {
  const select = $<HTMLSelectElement>("character");
  const current = select.value;
  select.innerHTML = "";
  for (const id of [...views.keys()].sort((a, b) => a - b)) select.add(new Option(`character ${id}`, String(id)));
  if (current) select.value = current;
}

// ---- keyboard drive: the selected character's `gait` blend space and heading
const drive = new Map<number, { x: number; started: boolean }>();
async function driveKey(key: string): Promise<void> {
  const id = Number($<HTMLSelectElement>("character").value);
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
const driveAcks: Array<{ key: string; id: number; ack: unknown }> = [];
window.addEventListener("keydown", (e) => {
  if (e.target instanceof HTMLInputElement && e.target.type !== "checkbox") return;
  void driveKey(e.key.toLowerCase());
});

// ---- controls
$("play").onclick = () => {
  if (live) {
    live = false;
    playing = false;
  } else playing = !playing;
  $("play").textContent = playing && !live ? "pause" : "play";
};
$("live").onclick = () => {
  live = true;
  playing = true;
  $("play").textContent = "pause";
};
$("server-pause").onclick = async () => {
  if (!client || !sceneId) return;
  const s = await client.getScene(sceneId);
  await client.pause(sceneId, !s.paused).catch(showError);
  $("server-pause").textContent = s.paused ? "pause scene" : "resume scene";
};
$("server-step").onclick = () => void client?.step(sceneId, 1).catch(showError);
$<HTMLSelectElement>("speed").onchange = (e) => {
  speed = Number((e.target as HTMLSelectElement).value);
};
$<HTMLInputElement>("scrub").oninput = (e) => {
  live = false;
  playing = false;
  $("play").textContent = "play";
  const first = buffer[0]?.t ?? 0;
  const newest = buffer[buffer.length - 1]?.t ?? 0;
  playhead = first + ((newest - first) * Number((e.target as HTMLInputElement).value)) / 1000;
};
$<HTMLSelectElement>("mode").onchange = async (e) => {
  const server = (e.target as HTMLSelectElement).value === "server";
  renderer.domElement.style.visibility = server ? "hidden" : "visible";
  $<HTMLImageElement>("server-frame").style.display = server ? "block" : "none";
  if (server) await openFrameStream().catch(showError);
  else closeFrameStream();
};
$<HTMLSelectElement>("shading").value = shading;
function applyShading(): void {
  scene.background = shading === "flat" ? new THREE.Color(0x000000) : litBackground;
  for (const v of views.values()) v.setShading(shading);
}
$<HTMLSelectElement>("shading").onchange = (e) => {
  shading = (e.target as HTMLSelectElement).value;
  applyShading();
  if (frameSocket) void openFrameStream();
};
controls.addEventListener("end", () => {
  if (frameSocket) void openFrameStream();
});
$("drop").onclick = () => stream?.dropConnection();
$<HTMLSelectElement>("scene").onchange = (e) => void openScene((e.target as HTMLSelectElement).value).catch(showError);
tokenInput.onchange = () => void connect().catch(showError);
applyShading();

// ---- hooks for tests and the console
declare global {
  interface Window {
    rigstreamViewer: unknown;
  }
}
window.rigstreamViewer = {
  /** Characters with loaded meshes. */
  characters: () => [...views.keys()],
  /** The tick on screen, the newest received, frames buffered. */
  ticks: () => ({ displayed: displayedTick, received: latest?.tick ?? -1, buffered: buffer.length }),
  morphInfluences: (id: number) => views.get(id)?.morphInfluences() ?? [],
  morphNames: (id: number) => views.get(id)?.skeleton.morphSets.flatMap((s) => s.names) ?? [],
  selectCharacter: (id: number) => {
    $<HTMLSelectElement>("character").value = String(id);
  },
  error: () => errorBox.textContent ?? "",
  /** Keyboard-drive commands the server acknowledged. */
  driveAcks: () => driveAcks,
  stream: () => stream?.status,
  dropConnection: () => stream?.dropConnection(),
  fps: () => fps,
};

requestAnimationFrame(loop);
if (tokenInput.value) connect().catch(showError);
