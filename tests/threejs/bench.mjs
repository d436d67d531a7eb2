// The character_tick benchmark's workload through three.js: the CMU rig (BVHLoader) with the
// same three clips in one AnimationMixer at weights 0.5/0.3/0.2, then updateMatrixWorld and
// Skeleton.update (bone palette). Padded with helper bones to the joint count asked for, each
// driven by a copy of a joint's quaternion track. Prints character-ticks per second.
//
//   node tests/threejs/bench.mjs 65
import { readFileSync } from 'node:fs';
import { dirname, join } from 'node:path';
import { fileURLToPath } from 'node:url';
import * as THREE from 'three';
import { BVHLoader } from 'three/examples/jsm/loaders/BVHLoader.js';

const here = dirname(fileURLToPath(import.meta.url));
const dir = join(here, '..', 'assets', 'bvh');
const files = ['cmu_02_01_walk.bvh', 'cmu_16_11_walk_veer_left.bvh', 'cmu_141_16_wave_hello.bvh'];
const weights = [0.5, 0.3, 0.2];
const wanted = Number(process.argv[2] ?? 31);

const loader = new BVHLoader();
const parsed = files.map((f) => loader.parse(readFileSync(join(dir, f), 'utf8')));
const skeleton = parsed[0].skeleton;
const bones = skeleton.bones.filter((b) => !b.name.startsWith('ENDSITE'));
const animated = bones.length;
const clips = parsed.map((p) => p.clip);
for (let k = 0; animated + k < wanted; k++) {
  const parent = bones[k % animated];
  const helper = new THREE.Bone();
  helper.name = `helper${k}`;
  helper.position.set(0, 0.05, 0);
  parent.add(helper);
  skeleton.bones.push(helper);
  for (const clip of clips) {
    const src = clip.tracks.find((t) => t.name === `${parent.name}.quaternion`)
      ?? clip.tracks.find((t) => t.name.endsWith('.quaternion'));
    clip.tracks.push(new THREE.QuaternionKeyframeTrack(`${helper.name}.quaternion`, src.times, src.values));
  }
}
const root = skeleton.bones[0];
root.updateMatrixWorld(true);
const rig = new THREE.Skeleton(skeleton.bones);
rig.calculateInverses();
const mixer = new THREE.AnimationMixer(root);
clips.forEach((clip, i) => mixer.clipAction(clip).setEffectiveWeight(weights[i]).play());

function tick() {
  mixer.update(1 / 60);
  root.updateMatrixWorld(true);
  rig.update();
}
for (let i = 0; i < 20000; i++) tick();
let best = 0;
for (let r = 0; r < 5; r++) {
  const n = 50000;
  const t0 = process.hrtime.bigint();
  for (let i = 0; i < n; i++) tick();
  const s = Number(process.hrtime.bigint() - t0) / 1e9;
  best = Math.max(best, n / s);
}
console.log(best.toFixed(0));
