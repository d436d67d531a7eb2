/**
 * A skinned mesh skinned in JavaScript: a plain `THREE.Mesh` whose positions (and normals)
 * are written each pose from the stream's bone palette and morph weights, for software
 * WebGL (SwiftShader, llvmpipe), where the skinning vertex shader's 16 bone-texture fetches
 * per vertex are most of a crowd's frame and the same sums in JavaScript cost a few
 * milliseconds. The maths is three.js's skinning shader with identity bind matrices:
 * morphed position `p = base + Σ wₜ·Δₜ` (glTF morph targets are relative), skin matrix
 * `S = Σ wᵢ·Bᵢ` over the four influences, position `S·p`, normal `S₃ₓ₃·n` (the material's
 * shader normalises it).
 */
import * as THREE from "three";

/** One skinned mesh's CPU skinning: its own position and normal buffers, the rest shared with the asset. */
export class CpuSkin {
  /** What the scene draws in place of the skinned mesh. */
  readonly mesh: THREE.Mesh;
  /** The morph weights the next `update` applies, one per morph target. */
  readonly influences: number[];
  private readonly basePositions: ArrayLike<number>;
  private readonly baseNormals: ArrayLike<number> | null;
  private readonly morphPositions: Array<ArrayLike<number>>;
  private readonly morphNormals: Array<ArrayLike<number>>;
  private readonly skinIndex: ArrayLike<number>;
  private readonly skinWeight: ArrayLike<number>;
  private readonly positions: THREE.BufferAttribute;
  private readonly normals: THREE.BufferAttribute | null;
  /** The attributes (and index) the asset owns, which `dispose` must not free. */
  private readonly shared: string[] = [];

  constructor(source: THREE.SkinnedMesh) {
    const g = source.geometry;
    const position = g.getAttribute("position");
    const normal = g.getAttribute("normal") as THREE.BufferAttribute | undefined;
    this.basePositions = attributeArray(position);
    this.baseNormals = normal ? attributeArray(normal) : null;
    this.morphPositions = (g.morphAttributes.position ?? []).map(attributeArray);
    this.morphNormals = (g.morphAttributes.normal ?? []).map(attributeArray);
    this.skinIndex = attributeArray(g.getAttribute("skinIndex"));
    this.skinWeight = attributeArray(g.getAttribute("skinWeight"));
    this.influences = new Array<number>(this.morphPositions.length).fill(0);

    const own = new THREE.BufferGeometry();
    this.positions = dynamic(new Float32Array(position.count * 3));
    own.setAttribute("position", this.positions);
    this.normals = normal ? dynamic(new Float32Array(position.count * 3)) : null;
    if (this.normals) own.setAttribute("normal", this.normals);
    for (const [name, a] of Object.entries(g.attributes)) {
      if (name === "position" || name === "normal" || name === "skinIndex" || name === "skinWeight") continue;
      own.setAttribute(name, a);
      this.shared.push(name);
    }
    if (g.index) own.setIndex(g.index);
    for (const group of g.groups) own.addGroup(group.start, group.count, group.materialIndex);
    this.mesh = new THREE.Mesh(own, source.material);
    this.mesh.name = source.name;
    this.mesh.matrixAutoUpdate = false;
    this.mesh.frustumCulled = false;
  }

  /** Skins the base mesh, morphed by `influences`, with `palette` (16 floats a skin joint, column-major). */
  update(palette: Float32Array): void {
    const p0 = this.basePositions;
    const n0 = this.baseNormals;
    const out = this.positions.array as Float32Array;
    const outN = this.normals ? (this.normals.array as Float32Array) : null;
    const si = this.skinIndex;
    const sw = this.skinWeight;
    const morphs = this.activeMorphs();
    const m = new Float64Array(12);
    const count = out.length / 3;
    for (let v = 0; v < count; v++) {
      const o = v * 3;
      let x = p0[o] ?? 0;
      let y = p0[o + 1] ?? 0;
      let z = p0[o + 2] ?? 0;
      let nx = n0 ? (n0[o] ?? 0) : 0;
      let ny = n0 ? (n0[o + 1] ?? 0) : 0;
      let nz = n0 ? (n0[o + 2] ?? 0) : 0;
      for (const { w, dp, dn } of morphs) {
        x += w * (dp[o] ?? 0);
        y += w * (dp[o + 1] ?? 0);
        z += w * (dp[o + 2] ?? 0);
        if (dn) {
          nx += w * (dn[o] ?? 0);
          ny += w * (dn[o + 1] ?? 0);
          nz += w * (dn[o + 2] ?? 0);
        }
      }
      skinMatrix(palette, si, sw, v * 4, m);
      out[o] = m[0]! * x + m[3]! * y + m[6]! * z + m[9]!;
      out[o + 1] = m[1]! * x + m[4]! * y + m[7]! * z + m[10]!;
      out[o + 2] = m[2]! * x + m[5]! * y + m[8]! * z + m[11]!;
      if (outN) {
        outN[o] = m[0]! * nx + m[3]! * ny + m[6]! * nz;
        outN[o + 1] = m[1]! * nx + m[4]! * ny + m[7]! * nz;
        outN[o + 2] = m[2]! * nx + m[5]! * ny + m[8]! * nz;
      }
    }
    this.positions.needsUpdate = true;
    if (this.normals) this.normals.needsUpdate = true;
  }

  /** Frees this mesh's own buffers; the asset's shared attributes stay uploaded for the other characters. */
  dispose(): void {
    const g = this.mesh.geometry;
    for (const name of this.shared) g.deleteAttribute(name);
    g.setIndex(null);
    g.dispose();
  }

  private activeMorphs(): Array<{ w: number; dp: ArrayLike<number>; dn: ArrayLike<number> | undefined }> {
    const out = [];
    for (let t = 0; t < this.influences.length; t++) {
      const w = this.influences[t] ?? 0;
      const dp = this.morphPositions[t];
      if (w !== 0 && dp) out.push({ w, dp, dn: this.morphNormals[t] });
    }
    return out;
  }
}

/** `m` (3×4, column-major) = Σ wᵢ·Bᵢ over vertex `o/4`'s four influences. */
function skinMatrix(palette: Float32Array, si: ArrayLike<number>, sw: ArrayLike<number>, o: number, m: Float64Array): void {
  m.fill(0);
  for (let c = 0; c < 4; c++) {
    const w = sw[o + c] ?? 0;
    if (w === 0) continue;
    const b = (si[o + c] ?? 0) * 16;
    for (let col = 0; col < 4; col++) {
      for (let row = 0; row < 3; row++) m[col * 3 + row]! += w * (palette[b + col * 4 + row] ?? 0);
    }
  }
}

/** An attribute's values as a flat array (de-interleaved and de-normalised when it is not a plain one). */
function attributeArray(a: THREE.BufferAttribute | THREE.InterleavedBufferAttribute): ArrayLike<number> {
  if (!(a as THREE.InterleavedBufferAttribute).isInterleavedBufferAttribute && !a.normalized) return a.array;
  const out = new Float32Array(a.count * a.itemSize);
  for (let i = 0; i < a.count; i++) for (let k = 0; k < a.itemSize; k++) out[i * a.itemSize + k] = a.getComponent(i, k);
  return out;
}

function dynamic(values: Float32Array): THREE.BufferAttribute {
  const a = new THREE.BufferAttribute(values, 3);
  a.setUsage(THREE.DynamicDrawUsage);
  return a;
}
