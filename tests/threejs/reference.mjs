// three.js reference for `rigstream asset pose`: loads a glTF with GLTFLoader, plays one clip
// with AnimationMixer (LoopOnce, clamped) at a time, and reports every node's world matrix and
// every mesh primitive's deformed vertex positions (SkinnedMesh.getVertexPosition: morphs,
// then skinning) in scene space.
//
//   node tests/threejs/reference.mjs FILE CLIP_INDEX TIME
import assert from 'node:assert/strict';
import { readFileSync } from 'node:fs';
import * as THREE from 'three';
import { GLTFLoader } from 'three/examples/jsm/loaders/GLTFLoader.js';

// three.js's FileLoader (used for `data:` buffer URIs in .gltf files) reports progress with
// the browser's ProgressEvent, which Node lacks.
if (typeof globalThis.ProgressEvent === 'undefined') {
  globalThis.ProgressEvent = class ProgressEvent extends Event {
    constructor(type, init = {}) {
      super(type);
      this.lengthComputable = !!init.lengthComputable;
      this.loaded = init.loaded ?? 0;
      this.total = init.total ?? 0;
    }
  };
}

/** Loads a glTF/GLB file without decoding its textures (Node has no image decoder). */
export async function loadGltf(file) {
  const data = readFileSync(file);
  const buffer = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  const loader = new GLTFLoader();
  loader.register(() => ({
    name: 'rigstream_no_textures',
    loadTexture: () => Promise.resolve(new THREE.Texture()),
  }));
  const gltf = await new Promise((resolve, reject) =>
    loader.parse(buffer, '', resolve, (e) => reject(new Error(`${file}: ${e?.message ?? e}`))),
  );
  return gltf;
}

function nodeIndexOf(parser, obj) {
  const own = parser.associations.get(obj);
  if (own && own.nodes !== undefined) return own.nodes;
  const up = obj.parent && parser.associations.get(obj.parent);
  return up && up.nodes !== undefined ? up.nodes : undefined;
}

/** Poses `gltf` at `time` of clip `clipIndex` (or the rest pose when there is no clip). */
export function referencePose(gltf, clipIndex, time) {
  const scene = gltf.scene;
  const mixer = new THREE.AnimationMixer(scene);
  const clip = gltf.animations[clipIndex];
  if (clip) {
    const action = mixer.clipAction(clip);
    action.setLoop(THREE.LoopOnce, 1);
    action.clampWhenFinished = true;
    action.play();
    mixer.setTime(Math.min(Math.max(time, 0), clip.duration));
  }
  // glTF rotations are unit quaternions; some files store keys rounded off unit length
  // (SimpleSkin: 0.707, 0.707). rigstream normalises keys at import; three.js uses them as
  // they are, which skews its matrices by ~3e-4. Normalise here so both follow the spec.
  scene.traverse((obj) => obj.quaternion.normalize());
  scene.updateMatrixWorld(true);
  const parser = gltf.parser;
  const joints = new Map();
  const meshes = [];
  scene.traverse((obj) => {
    const assoc = parser.associations.get(obj);
    if (assoc && assoc.nodes !== undefined && !joints.has(assoc.nodes)) {
      joints.set(assoc.nodes, obj.matrixWorld.toArray());
    }
    if (obj.isMesh && assoc && assoc.meshes !== undefined) {
      const pos = obj.geometry.attributes.position;
      const v = new THREE.Vector3();
      const positions = [];
      for (let i = 0; i < pos.count; i++) {
        obj.getVertexPosition(i, v);
        // Local space of the mesh object. For skinned meshes three.js keeps
        // bindMatrixInverse = inverse(matrixWorld) (AttachedBindMode), so the world matrix
        // cancels and the result is the glTF-spec skinned position; for unskinned meshes
        // it is the node's world transform.
        v.applyMatrix4(obj.matrixWorld);
        positions.push([v.x, v.y, v.z]);
      }
      meshes.push({
        node: nodeIndexOf(parser, obj),
        mesh: assoc.meshes,
        primitive: assoc.primitives ?? 0,
        skinned: !!obj.isSkinnedMesh,
        positions,
      });
    }
  });
  mixer.stopAllAction();
  mixer.uncacheRoot(scene);
  return { joints, meshes };
}

/** The tolerance of every comparison: 1e-4 of the bounding-box diagonal (positions) or of the column length (the joints' 3×3 parts). */
export const TOL = 1e-4;

/** The diagonal of the box of every deformed vertex of `meshes`. */
export function bboxDiagonal(meshes) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (const m of meshes) for (const p of m.positions) for (let k = 0; k < 3; k++) {
    lo[k] = Math.min(lo[k], p[k]);
    hi[k] = Math.max(hi[k], p[k]);
  }
  return Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
}

/**
 * Asserts `rigstream asset pose --json` output `ours` matches three.js's `ref` (every joint's
 * world matrix, every mesh primitive's deformed vertices) within `TOL`; the worst joint and
 * vertex distances as shares of the diagonal.
 */
export function comparePose(label, ours, ref) {
  let worstJoint = 0;
  let worstVertex = 0;
  const diag = Math.max(bboxDiagonal(ref.meshes), 1e-6);
  // Joints: every skin joint's world matrix.
  for (const j of ours.joints) {
    const m = ref.joints.get(j.node);
    assert.ok(m, `${label}: three.js has no object for node ${j.node}`);
    for (let c = 0; c < 3; c++) {
      const colLen = Math.hypot(m[4 * c], m[4 * c + 1], m[4 * c + 2]);
      for (let r = 0; r < 3; r++) {
        const d = Math.abs(j.world[4 * c + r] - m[4 * c + r]) / Math.max(colLen, 1e-6);
        assert.ok(d <= TOL, `${label}: joint ${j.name} [${c},${r}] off by ${d}`);
      }
    }
    const dt = Math.hypot(j.world[12] - m[12], j.world[13] - m[13], j.world[14] - m[14]) / diag;
    worstJoint = Math.max(worstJoint, dt);
    assert.ok(dt <= TOL, `${label}: joint ${j.name} position off by ${dt} of the diagonal`);
  }
  // Meshes: every primitive instance's deformed vertices.
  assert.equal(ours.meshes.length, ref.meshes.length, `${label}: mesh instance count`);
  for (const m of ours.meshes) {
    const r = ref.meshes.find((x) => x.node === m.node && x.mesh === m.mesh && x.primitive === m.primitive);
    assert.ok(r, `${label}: three.js lacks node ${m.node} mesh ${m.mesh} primitive ${m.primitive}`);
    assert.equal(m.positions.length, r.positions.length, `${label}: vertex count`);
    for (let i = 0; i < m.positions.length; i++) {
      const a = m.positions[i];
      const b = r.positions[i];
      const d = Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]) / diag;
      worstVertex = Math.max(worstVertex, d);
      assert.ok(d <= TOL, `${label}: vertex ${i} of mesh ${m.mesh} off by ${d} of the diagonal`);
    }
  }
  return { joint: worstJoint, vertex: worstVertex };
}

if (process.argv[1] && process.argv[1].endsWith('reference.mjs') && process.argv.length >= 5) {
  const gltf = await loadGltf(process.argv[2]);
  const pose = referencePose(gltf, Number(process.argv[3]), Number(process.argv[4]));
  console.log(JSON.stringify({ joints: Object.fromEntries(pose.joints), meshes: pose.meshes }));
}
