// A take retargeted, cleaned and exported as glTF loads in three.js with the pose rigstream
// gives it: `rigstream mocap clean` writes the ACCAD walk on CesiumMan (foot lock on) as
// CesiumMan's GLB with one more animation, `baked`; at 7 times of it, three.js
// (GLTFLoader + AnimationMixer) and `rigstream asset pose` agree on every joint and deformed
// vertex within 1e-4 of the bounding-box diagonal.
//
//   RIGSTREAM_BIN=target/debug/rigstream node --test tests/threejs/
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { mkdtempSync } from 'node:fs';
import { tmpdir } from 'node:os';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { comparePose, loadGltf, referencePose } from './reference.mjs';

const here = dirname(fileURLToPath(import.meta.url));
const root = resolve(here, '..', '..');
const bin = process.env.RIGSTREAM_BIN ?? join(root, 'target', 'debug', 'rigstream');

test('a cleaned take exported as glTF plays in three.js as rigstream poses it', async () => {
  const out = join(mkdtempSync(join(tmpdir(), 'rigstream-export-')), 'walk_on_cesium_man.glb');
  execFileSync(bin, ['mocap', 'clean', join(root, 'assets', 'accad_male2_B3_walk.bvh'), '--unit-scale', '0.01',
    '--onto', join(root, 'assets', 'CesiumMan.glb'), '--filter', '{"kind": "foot_lock"}', '--out', out]);
  const gltf = await loadGltf(out);
  const clip = gltf.animations.findIndex((a) => a.name === 'baked');
  assert.ok(clip >= 0, `the baked animation among ${gltf.animations.map((a) => a.name)}`);
  const duration = gltf.animations[clip].duration;
  assert.ok(duration > 4, `the whole take: ${duration} s`);
  let worst = { joint: 0, vertex: 0 };
  for (const f of [0, 0.13, 0.37, 0.5, 0.71, 0.94, 1]) {
    const time = duration * f;
    const ours = JSON.parse(execFileSync(bin, ['asset', 'pose', out, '--clip', 'baked', '--time', String(time), '--json'], { maxBuffer: 1 << 28 }).toString());
    const w = comparePose(`baked t=${time}`, ours, referencePose(gltf, clip, time));
    worst = { joint: Math.max(worst.joint, w.joint), vertex: Math.max(worst.vertex, w.vertex) };
  }
  console.log(`exported glTF: worst joint ${worst.joint.toExponential(2)}, worst vertex ${worst.vertex.toExponential(2)} of the bounding-box diagonal`);
});
