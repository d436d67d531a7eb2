// Property: for random skeletons, clips and profiles, the TypeScript decoder gives the Rust
// decoder's bits. Each example writes a random BVH file (a random joint tree, channel orders,
// offsets and frames), encodes it with the Rust encoder (`rigstream codec encode`), and
// decodes the stream with `rigstream codec decode --json` and with `decodeStream`; every
// local transform and tick must match to the bit. Bounded and seeded (a fixed sequence of
// examples), so a run takes seconds and a failure reproduces. Run by ./test.sh, which sets
// RIGSTREAM_BIN.
import assert from "node:assert/strict";
import { spawnSync } from "node:child_process";
import { mkdtempSync, readFileSync, rmSync, writeFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { dirname, join } from "node:path";
import { fileURLToPath } from "node:url";
import fc from "fast-check";
import { test } from "vitest";

import { decodeStream } from "../src/index.js";

// clients/web/test/: the repository root is three levels up.
const root = join(dirname(fileURLToPath(import.meta.url)), "..", "..", "..");
const bin = process.env.RIGSTREAM_BIN ?? join(root, "target", "debug", "rigstream");

const ROTATIONS = ["Xrotation", "Yrotation", "Zrotation"];
const POSITIONS = ["Xposition", "Yposition", "Zposition"];

interface Joint {
  parent: number;
  offset: number[];
  channels: string[];
}

/** A random clip: 1..8 joints, each parent among the earlier ones, the root with positions. */
const clips = fc
  .integer({ min: 1, max: 8 })
  .chain((n) =>
    fc.tuple(
      fc.tuple(
        ...Array.from({ length: n }, (_, j) =>
          fc.record({
            parent: j === 0 ? fc.constant(-1) : fc.integer({ min: 0, max: j - 1 }),
            offset: fc.array(fc.double({ min: -50, max: 50, noNaN: true }), { minLength: 3, maxLength: 3 }),
            order: fc.shuffledSubarray(ROTATIONS, { minLength: 3, maxLength: 3 }),
            moves: j === 0 ? fc.constant(true) : fc.boolean(),
          }),
        ),
      ),
      fc.integer({ min: 1, max: 12 }),
      fc.constantFrom(1 / 24, 1 / 30, 1 / 60),
    ),
  )
  .chain(([specs, frames, frameTime]) => {
    const joints: Joint[] = specs.map((s) => ({
      parent: s.parent,
      offset: s.offset,
      channels: [...(s.moves ? POSITIONS : []), ...s.order],
    }));
    const row = fc.tuple(
      ...joints.flatMap((j) =>
        j.channels.map((c) =>
          c.endsWith("position")
            ? fc.double({ min: -200, max: 200, noNaN: true })
            : fc.double({ min: -180, max: 180, noNaN: true }),
        ),
      ),
    );
    return fc
      .array(row, { minLength: frames, maxLength: frames })
      .map((values) => bvh(joints, values, frameTime));
  });

function bvh(joints: Joint[], values: number[][], frameTime: number): string {
  const num = (x: number) => x.toFixed(4);
  const lines = ["HIERARCHY"];
  const write = (j: number, depth: number) => {
    const pad = "  ".repeat(depth);
    const joint = joints[j]!;
    const children = joints.flatMap((c, i) => (c.parent === j ? [i] : []));
    lines.push(`${pad}${j === 0 ? "ROOT" : "JOINT"} J${j}`, `${pad}{`);
    lines.push(`${pad}  OFFSET ${joint.offset.map(num).join(" ")}`);
    lines.push(`${pad}  CHANNELS ${joint.channels.length} ${joint.channels.join(" ")}`);
    for (const c of children) write(c, depth + 1);
    if (children.length === 0) lines.push(`${pad}  End Site`, `${pad}  {`, `${pad}    OFFSET 0 1 0`, `${pad}  }`);
    lines.push(`${pad}}`);
  };
  write(0, 0);
  lines.push("MOTION", `Frames: ${values.length}`, `Frame Time: ${frameTime.toFixed(6)}`);
  for (const row of values) lines.push(row.map(num).join(" "));
  return `${lines.join("\n")}\n`;
}

function run(args: string[]): string {
  const r = spawnSync(bin, args, { encoding: "utf8" });
  assert.equal(r.status, 0, `rigstream ${args.join(" ")} failed: ${r.stderr}`);
  return r.stdout;
}

interface RustStream {
  profile: string;
  joints: string[];
  parents: number[];
  frames: Array<{ tick: number; local: number[][] }>;
}

test("the TypeScript decoder matches the Rust decoder bit for bit", () => {
  fc.assert(
    fc.property(
      clips,
      fc.constantFrom("exact", "preview", "crowd", "raw"),
      fc.constantFrom(10, 24, 30, 60),
      fc.constantFrom(0.01, 0.1, 1),
      (clip, profile, hz, unitScale) => {
        const dir = mkdtempSync(join(tmpdir(), "rigstream-prop-"));
        try {
          const src = join(dir, "clip.bvh");
          const out = join(dir, "clip.rgst");
          writeFileSync(src, clip);
          run(["codec", "encode", src, "--hz", String(hz), "--profile", profile, "--unit-scale", String(unitScale), "--out", out]);
          const rust = JSON.parse(run(["codec", "decode", out, "--json"])) as RustStream;
          const r = decodeStream(new Uint8Array(readFileSync(out)));
          assert.ok(r.ok, r.ok ? "" : r.error.message);
          const s = r.value;
          assert.equal(s.profile, profile);
          assert.deepEqual(s.jointNames, rust.joints);
          assert.deepEqual(s.parents, rust.parents);
          assert.deepEqual(s.ticks, rust.frames.map((f) => f.tick));
          rust.frames.forEach((f, i) => {
            const want = new Uint32Array(new Float32Array(f.local.flat()).buffer);
            const got = new Uint32Array(new Float32Array(s.poses[i]!.local).buffer);
            assert.deepEqual(got, want, `frame ${i} differs`);
          });
        } finally {
          rmSync(dir, { recursive: true, force: true });
        }
      },
    ),
    { numRuns: 60, seed: 20261218 },
  );
}, 60_000);
