// three.js reference for `rigstream asset pose`: loads a glTF with GLTFLoader, plays one clip
// with AnimationMixer (LoopOnce, clamped) at a time, and reports every node's world matrix and
// every mesh primitive's deformed vertex positions (SkinnedMesh.getVertexPosition: morphs,
// then skinning) in scene space.
//
//   node tests/threejs/reference.mjs FILE CLIP_INDEX TIME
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

if (process.argv[1] && process.argv[1].endsWith('reference.mjs') && process.argv.length >= 5) {
  const gltf = await loadGltf(process.argv[2]);
  const pose = referencePose(gltf, Number(process.argv[3]), Number(process.argv[4]));
  console.log(JSON.stringify({ joints: Object.fromEntries(pose.joints), meshes: pose.meshes }));
}
