// Compares `rigstream asset pose` with three.js (GLTFLoader + AnimationMixer +
// SkinnedMesh.getVertexPosition) for every glTF in tests/assets/gltf, at 7 times per clip,
// with linear blend skinning. Tolerance: 1e-4 of the model's bounding-box diagonal for joint
// positions and deformed vertices; 1e-4 (relative to the column length) for the joints'
// 3×3 parts.
//
//   RIGSTREAM_BIN=target/debug/rigstream node --test tests/threejs/
import { test } from 'node:test';
import assert from 'node:assert/strict';
import { execFileSync } from 'node:child_process';
import { readdirSync } from 'node:fs';
import { dirname, join, resolve } from 'node:path';
import { fileURLToPath } from 'node:url';
import { comparePose, loadGltf, referencePose } from './reference.mjs';

const here = dirname(fileURLToPath(import.meta.url));
const root = resolve(here, '..', '..');
const bin = process.env.RIGSTREAM_BIN ?? join(root, 'target', 'debug', 'rigstream');
const assetDir = join(root, 'tests', 'assets', 'gltf');
const FRACTIONS = [0, 0.13, 0.37, 0.5, 0.71, 0.94, 1];

function rigstream(...args) {
  const out = execFileSync(bin, args, { maxBuffer: 1 << 28 }).toString();
  return JSON.parse(out);
}


const files = readdirSync(assetDir).filter((f) => /\.(glb|gltf)$/i.test(f)).sort();
const summary = [];

for (const file of files) {
  test(`three.js agrees with rigstream on ${file}`, async () => {
    const path = join(assetDir, file);
    const info = rigstream('asset', 'inspect', path, '--json');
    const hasSkinOrMorph = info.skins.length > 0 || info.meshes.some((m) => m.morph_targets.length > 0);
    const gltf = await loadGltf(path);
    assert.equal(gltf.animations.length, info.clips.length, 'clip count');
    const clips = info.clips.length ? info.clips.map((c, i) => [i, c.duration]) : [[null, 0]];
    let worstVertex = 0;
    let worstJoint = 0;
    let checks = 0;
    for (const [clip, duration] of clips) {
      for (const f of FRACTIONS) {
        const time = duration * f;
        const args = ['asset', 'pose', path, '--time', String(time), '--json'];
        if (clip !== null) args.push('--clip', String(clip));
        const ours = rigstream(...args);
        const ref = referencePose(gltf, clip ?? -1, time);
        const w = comparePose(`${file} clip ${clip} t=${time}`, ours, ref);
        worstJoint = Math.max(worstJoint, w.joint);
        worstVertex = Math.max(worstVertex, w.vertex);
        checks++;
      }
    }
    summary.push({ file, skinsOrMorphs: hasSkinOrMorph, poses: checks, worstVertex, worstJoint });
    assert.ok(checks >= 5 * Math.max(1, info.clips.length));
  });
}

test('summary', () => {
  for (const s of summary) {
    console.log(`${s.file}: ${s.poses} poses, worst vertex ${s.worstVertex.toExponential(2)}, worst joint ${s.worstJoint.toExponential(2)} (of bbox diagonal)`);
  }
  assert.ok(summary.filter((s) => s.skinsOrMorphs).length >= 6, 'skinned or morphed files compared');
});
