// The client library beyond the codec: the generated wire descriptor is fresh, FrameDecoder
// turns real server messages (built from the shared vectors) into the same poses as the
// stream decoder, and the pose maths agree with hand-computed matrices.
import assert from "node:assert/strict";
import { execFileSync } from "node:child_process";
import { readFileSync } from "node:fs";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";

import protobuf from "protobufjs/light.js";
import { expect, test } from "vitest";

import { FrameDecoder, decodeServerMessage, decodeStream, encodeSubscribe, modelMatrices, skinPalette } from "../src/index.js";
import { descriptor } from "../src/proto_descriptor.js";

const here = dirname(fileURLToPath(import.meta.url));
const vectors = join(here, "..", "..", "..", "tests", "vectors");
const root = protobuf.Root.fromJSON(descriptor as protobuf.INamespace);
const ServerMessage = root.lookupType("rigstream.v1.ServerMessage");
const ClientMessage = root.lookupType("rigstream.v1.ClientMessage");

test("src/proto_descriptor.ts matches proto/", () => {
  execFileSync(process.execPath, [join(here, "..", "scripts", "gen-proto.mjs"), "--check"], { stdio: "pipe" });
});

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

test("FrameDecoder gives the stream decoder's poses from wire messages", () => {
  const file = new Uint8Array(readFileSync(join(vectors, "cmu_02_01_walk_exact_60.rgst")));
  const stream = decodeStream(file);
  assert.ok(stream.ok);
  const { layout, frames } = split(file);
  const joints = stream.value.jointNames.length;
  const enc = (m: object) => ServerMessage.encode(ServerMessage.fromObject(m)).finish();
  const dec = new FrameDecoder();
  dec.apply(decodeServerMessage(enc({ ack: { sceneId: "s", tickRateHz: 60 } })));
  expect(dec.tickRateHz).toBe(60);
  dec.apply(
    decodeServerMessage(
      enc({
        characterAdded: {
          characterId: 7,
          skeleton: {
            assetHash: "h",
            joints: stream.value.parents.map((p, i) => ({ name: stream.value.jointNames[i], parent: p, sourceIndex: i })),
            codecLayout: layout,
          },
        },
      }),
    ),
  );
  frames.forEach(([tick, payload], f) => {
    const m = decodeServerMessage(enc({ frame: { sceneId: "s", tick, characters: [{ characterId: 7, payload }] } }));
    const out = dec.apply(m);
    assert.ok(out);
    const p = out.characters.get(7);
    assert.ok(p);
    const want = stream.value.poses[f];
    assert.ok(want);
    expect(Array.from(p.local)).toEqual(Array.from(want.local.subarray(0, joints * 10)));
    expect(Array.from(p.world)).toEqual(Array.from(want.world));
  });
  // A frame's live marks: which pushed sample each live character shows.
  const live = dec.apply(decodeServerMessage(enc({ frame: { tick: 99998, live: [{ characterId: 7, sequence: 41, sentUnixNs: 1_700_000_000_000 }] } })));
  expect(live?.live.get(7)).toEqual({ sequence: 41, sentUnixNs: 1_700_000_000_000 });
  expect(live?.live.size).toBe(1);
  // A frame for a character that was never added is skipped, not a crash.
  const stray = dec.apply(decodeServerMessage(enc({ frame: { tick: 99999, characters: [{ characterId: 8, payload: new Uint8Array([1, 2]) }] } })));
  expect(stray?.characters.size).toBe(0);
  // Garbage is an exception the stream catches (and reconnects on), never a silent pose.
  expect(() => decodeServerMessage(new Uint8Array([0xff, 0xff, 0xff]))).toThrow();
});

test("a subscribe message round-trips", () => {
  const bytes = encodeSubscribe({ sceneId: "sc_1", characterIds: [3, 4], profile: "PROFILE_PREVIEW", events: true });
  const back = ClientMessage.toObject(ClientMessage.decode(bytes), { longs: Number, enums: String }) as { subscribe: { sceneId: string; characterIds: number[]; profile: string } };
  expect(back.subscribe.sceneId).toBe("sc_1");
  expect(back.subscribe.characterIds).toEqual([3, 4]);
  expect(back.subscribe.profile).toBe("PROFILE_PREVIEW");
});

test("forward kinematics and palettes match hand-computed matrices", () => {
  // Root at (1, 0, 0) rotated 90° about +z; child 2 along the parent's +x, scaled 2.
  const s = Math.SQRT1_2;
  const local = new Float32Array([1, 0, 0, 0, 0, s, s, 1, 1, 1, 2, 0, 0, 0, 0, 0, 1, 2, 2, 2]);
  const world = new Float32Array([0, 0, 5, 0, 0, 0, 1, 1, 1, 1]);
  const m = modelMatrices([-1, 0], local, world);
  // The child's origin: world (0,0,5) + root (1,0,0) + Rz90·(2,0,0) = (1, 2, 5).
  expect(m[16 + 12]).toBeCloseTo(1, 5);
  expect(m[16 + 13]).toBeCloseTo(2, 5);
  expect(m[16 + 14]).toBeCloseTo(5, 5);
  // Its x axis: Rz90·(2,0,0) = (0, 2, 0).
  expect(m[16]).toBeCloseTo(0, 5);
  expect(m[17]).toBeCloseTo(2, 5);
  // A palette with an inverse bind that undoes the child's translation.
  const ib = new Float32Array([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, -1, -2, -5, 1]);
  const pal = new Float32Array(16);
  skinPalette(m, [1], ib, pal);
  // palette · (1, 2, 5) = the child's matrix at the origin = (1, 2, 5).
  const x = pal[0]! * 1 + pal[4]! * 2 + pal[8]! * 5 + pal[12]!;
  const y = pal[1]! * 1 + pal[5]! * 2 + pal[9]! * 5 + pal[13]!;
  expect(x).toBeCloseTo(1, 4);
  expect(y).toBeCloseTo(2, 4);
});
