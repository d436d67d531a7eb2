// The shared test vectors (tests/vectors/) decode to the bit, and the malformed corpus gives
// the listed error codes. Run by the repository's ./test.sh.
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { basename, dirname, join } from "node:path";
import { test } from "vitest";
import { fileURLToPath } from "node:url";

import { decodeStream } from "../src/index.js";

// clients/web/test/: the repository root is three levels up.
const root = join(dirname(fileURLToPath(import.meta.url)), "..", "..", "..");
const vectors = join(root, "tests", "vectors");

interface Entry {
  name: string;
  stream: string;
  expected: string;
  profile: string;
  joints: number;
  morph_weights: number;
  frames: number;
}

// The current vectors, and those of format versions 1 and 2 (tests/vectors/v1/, v2/), which
// must keep decoding.
const dirs = [vectors, join(vectors, "v1"), join(vectors, "v2")];
const manifests = dirs.map((d) => ({
  dir: d,
  tag: d === vectors ? "" : `${basename(d)} `,
  vectors: (JSON.parse(readFileSync(join(d, "vectors.json"), "utf8")) as { vectors: Entry[] }).vectors,
  cases: (
    JSON.parse(readFileSync(join(d, "malformed", "malformed.json"), "utf8")) as {
      cases: Array<{ file: string; error: string }>;
    }
  ).cases,
}));

function bytes(path: string): Uint8Array {
  return new Uint8Array(readFileSync(path));
}

for (const { dir, tag, vectors: entries } of manifests) {
for (const entry of entries) {
  test(`${tag}vector ${entry.name} decodes to the bit`, () => {
    const r = decodeStream(bytes(join(dir, entry.stream)));
    assert.ok(r.ok, r.ok ? "" : r.error.message);
    const s = r.value;
    assert.equal(s.profile, entry.profile);
    assert.equal(s.jointNames.length, entry.joints);
    assert.equal(s.poses.length, entry.frames);
    const exp = bytes(join(dir, entry.expected));
    const want = new Uint32Array(exp.buffer, exp.byteOffset, exp.byteLength / 4);
    const perFrame = 10 + 10 * entry.joints + entry.morph_weights + 1;
    assert.equal(want.length, perFrame * entry.frames);
    s.poses.forEach((p, f) => {
      const got = new Float32Array(perFrame);
      got.set(p.world, 0);
      got.set(p.local, 10);
      got.set(p.morph, 10 + 10 * entry.joints);
      got[perFrame - 1] = p.physics;
      const bits = new Uint32Array(got.buffer);
      for (let i = 0; i < perFrame; i++) {
        if (bits[i] !== want[f * perFrame + i]) {
          assert.fail(`frame ${f} value ${i}: got bits ${bits[i]}, want ${want[f * perFrame + i]}`);
        }
      }
    });
  });
}

}

for (const { dir, tag, cases } of manifests) {
  for (const c of cases) {
    test(`${tag}malformed ${c.file} gives ${c.error}`, () => {
      const r = decodeStream(bytes(join(dir, "malformed", c.file)));
      assert.ok(!r.ok, "accepted");
      assert.equal(r.error.code, c.error, r.error.message);
    });
  }
}

test("every truncation is an error result, never a throw", () => {
  const data = bytes(join(vectors, "synthetic_exact_30.rgst"));
  for (let cut = 0; cut < data.length; cut++) {
    const r = decodeStream(data.subarray(0, cut));
    assert.ok(!r.ok, `truncation at ${cut} accepted`);
  }
});

test("byte flips never throw", () => {
  const data = bytes(join(vectors, "synthetic_exact_30.rgst"));
  let seed = 7;
  for (let i = 0; i < 300; i++) {
    seed = (seed * 1103515245 + 12345) >>> 0;
    const flipped = data.slice();
    const at = seed % flipped.length;
    flipped[at] = (flipped[at] ?? 0) ^ (1 << (seed >>> 29));
    decodeStream(flipped);
  }
});

test("crowd vectors carry Rice deltas of both kinds (5: gap varint, 6: next tick) and decode", () => {
  const heads = new Set<number>();
  for (const name of ["cmu_02_01_walk_crowd_60", "synthetic_crowd_30"]) {
    const data = bytes(join(vectors, `${name}.rgst`));
    const r = decodeStream(data);
    assert.ok(r.ok, r.ok ? "" : r.error.message);
    assert.equal(r.value.profile, "crowd");
    // Frame records: after the names and the layout, { varint tick, u32 len, frame }.
    const view = new DataView(data.buffer, data.byteOffset, data.byteLength);
    let p = 9;
    for (let list = 0; list < 2; list++) {
      const n = view.getUint16(p, true);
      p += 2;
      for (let i = 0; i < n; i++) p += 2 + view.getUint16(p, true);
    }
    p += 4 + view.getUint32(p, true);
    const count = view.getUint32(p, true);
    p += 4;
    for (let i = 0; i < count; i++) {
      while ((data[p] ?? 0) & 0x80) p++;
      p++;
      const len = view.getUint32(p, true);
      p += 4;
      if (i > 0) heads.add(data[p] ?? 0);
      p += len;
    }
  }
  assert.deepEqual([...heads].sort(), [0x35, 0x36]);
});
