// A second `characterAdded` for a known id replaces its decoder: the server sends one at a
// tier change (docs/viewer-budgets.md), with the new chain's layout, and the new chain's
// keyframe must decode with that layout. The layouts and frames are two shared test vectors
// of one skeleton (tests/vectors/: CMU 02_01 in the exact and preview profiles).
import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

import protobuf from "protobufjs/light.js";
import { expect, test } from "vitest";

import { FrameDecoder, decodeServerMessage, decodeStream } from "../src/index.js";
import { descriptor } from "../src/proto_descriptor.js";

const here = dirname(fileURLToPath(import.meta.url));
const vectors = join(here, "..", "..", "..", "tests", "vectors");
const ServerMessage = protobuf.Root.fromJSON(descriptor as protobuf.INamespace).lookupType("rigstream.v1.ServerMessage");
const CHARACTER = 7;

/** The layout and frames of a stream file (docs/wire-format.md, "Stream file"). */
function split(bytes: Uint8Array): { layout: Uint8Array; frames: Array<[number, Uint8Array]> } {
  const v = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  let o = 4 + 1 + 4;
  for (let l = 0; l < 2; l++) {
    const n = v.getUint16(o, true);
    o += 2;
    for (let i = 0; i < n; i++) o += 2 + v.getUint16(o, true);
  }
  const ll = v.getUint32(o, true);
  o += 4;
  const layout = bytes.subarray(o, o + ll);
  o += ll;
  const count = v.getUint32(o, true);
  o += 4;
  const frames: Array<[number, Uint8Array]> = [];
  for (let f = 0; f < count; f++) {
    let tick = 0;
    let shift = 0;
    for (;;) {
      const b = bytes[o++] ?? 0;
      tick += (b & 0x7f) * 2 ** shift;
      shift += 7;
      if (b < 0x80) break;
    }
    const n = v.getUint32(o, true);
    o += 4;
    frames.push([tick, bytes.subarray(o, o + n)]);
    o += n;
  }
  return { layout, frames };
}

const enc = (m: object) => decodeServerMessage(ServerMessage.encode(ServerMessage.fromObject(m)).finish());

/** `characterAdded` for the stream's character: its joints and its layout. */
function added(file: Uint8Array) {
  const s = decodeStream(file);
  assert.ok(s.ok);
  return enc({
    characterAdded: {
      characterId: CHARACTER,
      skeleton: {
        assetHash: "h",
        joints: s.value.parents.map((p, i) => ({ name: s.value.jointNames[i], parent: p, sourceIndex: i })),
        codecLayout: split(file).layout,
      },
    },
  });
}

const frame = (tick: number, payload: Uint8Array) => enc({ frame: { sceneId: "s", tick, characters: [{ characterId: CHARACTER, payload }] } });

test("a second characterAdded replaces the decoder and the new layout's keyframe decodes", () => {
  const exact = new Uint8Array(readFileSync(join(vectors, "cmu_02_01_walk_exact_60.rgst")));
  const preview = new Uint8Array(readFileSync(join(vectors, "cmu_02_01_walk_preview_30.rgst")));
  expect(Array.from(split(exact).layout)).not.toEqual(Array.from(split(preview).layout));
  const dec = new FrameDecoder();
  dec.apply(added(exact));
  const first = split(exact).frames.slice(0, 3);
  for (const [tick, payload] of first) assert.ok(dec.apply(frame(tick, payload))?.characters.get(CHARACTER));
  // The tier change: the new chain's layout, then its keyframe at the next tick.
  dec.apply(added(preview));
  expect(dec.characterIds()).toEqual([CHARACTER]);
  const [, key] = split(preview).frames[0] ?? [0, new Uint8Array()];
  const tick = (first[2]?.[0] ?? 0) + 1;
  const p = dec.apply(frame(tick, key))?.characters.get(CHARACTER);
  assert.ok(p);
  // The keyframe holds the preview stream's first pose, to the bit.
  const want = decodeStream(preview);
  assert.ok(want.ok);
  const pose = want.value.poses[0];
  assert.ok(pose);
  expect(Array.from(p.world)).toEqual(Array.from(pose.world));
  expect(Array.from(p.local)).toEqual(Array.from(pose.local.subarray(0, want.value.jointNames.length * 10)));
});

test("a characterAdded naming a skeleton sent before uses it, and one never sent is refused", () => {
  const exact = new Uint8Array(readFileSync(join(vectors, "cmu_02_01_walk_exact_60.rgst")));
  const s = decodeStream(exact);
  assert.ok(s.ok);
  const joints = s.value.parents.map((p, i) => ({ name: s.value.jointNames[i], parent: p, sourceIndex: i }));
  const layout = split(exact).layout;
  const dec = new FrameDecoder();
  // The first character of a skeleton carries it in full with its id; the next only the id.
  dec.apply(enc({ characterAdded: { characterId: 1, skeleton: { assetHash: "h", joints, codecLayout: layout, skeletonId: 3 } } }));
  dec.apply(enc({ characterAdded: { characterId: 2, skeleton: { assetHash: "h", codecLayout: layout, skeletonId: 3 } } }));
  const [tick, key] = split(exact).frames[0] ?? [0, new Uint8Array()];
  const f = dec.apply(enc({ frame: { sceneId: "s", tick, characters: [{ characterId: 1, payload: key }, { characterId: 2, payload: key }] } }));
  const one = f?.characters.get(1);
  const two = f?.characters.get(2);
  assert.ok(one && two);
  expect(two.skeleton.names).toEqual(s.value.jointNames);
  expect(Array.from(two.local)).toEqual(Array.from(one.local));
  expect(() => dec.apply(enc({ characterAdded: { characterId: 4, skeleton: { assetHash: "h", codecLayout: layout, skeletonId: 9 } } }))).toThrow(
    /skeleton 9, which this stream has not sent/,
  );
  // A new connection forgets the skeletons with the characters.
  dec.reset();
  expect(() => dec.apply(enc({ characterAdded: { characterId: 2, skeleton: { assetHash: "h", codecLayout: layout, skeletonId: 3 } } }))).toThrow(/not sent/);
});
