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
import { loadGltf, referencePose } from './reference.mjs';

const here = dirname(fileURLToPath(import.meta.url));
const root = resolve(here, '..', '..');
const bin = process.env.RIGSTREAM_BIN ?? join(root, 'target', 'debug', 'rigstream');
const assetDir = join(root, 'tests', 'assets', 'gltf');
const FRACTIONS = [0, 0.13, 0.37, 0.5, 0.71, 0.94, 1];
const TOL = 1e-4;

function rigstream(...args) {
  const out = execFileSync(bin, args, { maxBuffer: 1 << 28 }).toString();
  return JSON.parse(out);
}

function bboxDiagonal(meshes) {
  const lo = [Infinity, Infinity, Infinity];
  const hi = [-Infinity, -Infinity, -Infinity];
  for (const m of meshes) for (const p of m.positions) for (let k = 0; k < 3; k++) {
    lo[k] = Math.min(lo[k], p[k]);
    hi[k] = Math.max(hi[k], p[k]);
  }
  return Math.hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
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
        const diag = Math.max(bboxDiagonal(ref.meshes), 1e-6);
        // Joints: every skin joint's world matrix.
        for (const j of ours.joints) {
          const m = ref.joints.get(j.node);
          assert.ok(m, `${file}: three.js has no object for node ${j.node}`);
          for (let c = 0; c < 3; c++) {
            const colLen = Math.hypot(m[4 * c], m[4 * c + 1], m[4 * c + 2]);
            for (let r = 0; r < 3; r++) {
              const d = Math.abs(j.world[4 * c + r] - m[4 * c + r]) / Math.max(colLen, 1e-6);
              assert.ok(d <= TOL, `${file} clip ${clip} t=${time}: joint ${j.name} [${c},${r}] off by ${d}`);
            }
          }
          const dt = Math.hypot(j.world[12] - m[12], j.world[13] - m[13], j.world[14] - m[14]) / diag;
          worstJoint = Math.max(worstJoint, dt);
          assert.ok(dt <= TOL, `${file} clip ${clip} t=${time}: joint ${j.name} position off by ${dt} of the diagonal`);
        }
        // Meshes: every primitive instance's deformed vertices.
        assert.equal(ours.meshes.length, ref.meshes.length, `${file}: mesh instance count`);
        for (const m of ours.meshes) {
          const r = ref.meshes.find((x) => x.node === m.node && x.mesh === m.mesh && x.primitive === m.primitive);
          assert.ok(r, `${file}: three.js lacks node ${m.node} mesh ${m.mesh} primitive ${m.primitive}`);
          assert.equal(m.positions.length, r.positions.length, `${file}: vertex count`);
          for (let i = 0; i < m.positions.length; i++) {
            const a = m.positions[i];
            const b = r.positions[i];
            const d = Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]) / diag;
            worstVertex = Math.max(worstVertex, d);
            assert.ok(d <= TOL, `${file} clip ${clip} t=${time}: vertex ${i} of mesh ${m.mesh} off by ${d} of the diagonal`);
          }
        }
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
