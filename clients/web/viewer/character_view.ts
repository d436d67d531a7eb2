/**
 * One character on screen: a copy of its asset's meshes, detached from the glTF hierarchy
 * and driven from the decoded pose. Skinned meshes use `DetachedBindMode` with an identity
 * bind matrix and take `model[joint] · inverseBind` from the stream as their bone matrices
 * (three.js's own `skeleton.update` is switched off), rigid meshes take their joint's model
 * matrix, and morph weights go to `morphTargetInfluences`. With `cpu` skinning a skinned
 * mesh is drawn as the plain mesh of a `CpuSkin` instead, posed from the same palette. A
 * character whose asset has no mesh (a BVH take) is drawn as its bones (`BoneView`), and
 * `showBones` draws them over any character's mesh.
 */
import * as THREE from "three";

import { type CharacterPose, type Skeleton, modelMatrices, skinPalette } from "../src/index.js";
import { type AssetTemplate, fileScale } from "./asset_library.js";
import { BoneView } from "./bone_view.js";
import { CpuSkin } from "./cpu_skin.js";

/** The shadings the viewer draws, as the server's frame stream names them (`shading=`). */
export const SHADINGS = ["lit", "toon", "flat"] as const;
/** One of `SHADINGS`. */
export type Shading = (typeof SHADINGS)[number];

/**
 * Where skinned meshes are skinned: `gpu`, three.js's skinning shader with a bone texture
 * per character, or `cpu`, `CpuSkin` writing each character's positions (for software WebGL,
 * whose vertex stage is the slow part of a crowd's frame).
 */
export type Skinning = "gpu" | "cpu";

/** `s` when it names a shading, else `lit`. */
export function shadingOf(s: string | null | undefined): Shading {
  return (SHADINGS as readonly string[]).includes(s ?? "") ? (s as Shading) : "lit";
}

/** Flat: white and unlit, the silhouette the server's `flat` draws on black. */
const flatMaterial = new THREE.MeshBasicMaterial({ color: 0xffffff });
/** Toon copies of asset materials, made once per material and shared by every character. */
const toonMaterials = new WeakMap<THREE.Material, THREE.MeshToonMaterial>();

/** A two-tone (cel) copy of `m`: its colour, texture and alpha kept. */
function toonOf(m: THREE.Material): THREE.MeshToonMaterial {
  let t = toonMaterials.get(m);
  if (!t) {
    const src = m as THREE.MeshStandardMaterial;
    t = new THREE.MeshToonMaterial({
      color: src.color ?? new THREE.Color(0xffffff),
      map: src.map ?? null,
      transparent: m.transparent,
      opacity: m.opacity,
      alphaTest: m.alphaTest,
      side: m.side,
    });
    toonMaterials.set(m, t);
  }
  return t;
}

function materialFor(m: THREE.Material | THREE.Material[], s: Shading): THREE.Material | THREE.Material[] {
  if (s === "flat") return flatMaterial;
  if (s === "toon") return Array.isArray(m) ? m.map(toonOf) : toonOf(m);
  return m;
}

/** One character's meshes, driven from its pose. */
export class CharacterView {
  /** Everything the character draws; added to the scene by the caller. */
  readonly group = new THREE.Group();
  private skinned: Array<{ mesh: THREE.SkinnedMesh; skin: number; inverseBind: Float32Array; cpu: CpuSkin | null }> = [];
  private rigid: Array<{ mesh: THREE.Mesh; joint: number }> = [];
  /** Morph weights' targets: a mesh's `morphTargetInfluences`, or its `CpuSkin`'s. */
  private morphs: Array<{ influences: number[]; offset: number; count: number }> = [];
  private materials = new Map<THREE.Mesh, THREE.Material | THREE.Material[]>();
  private palette = new Float32Array(0);
  private readonly matrix = new THREE.Matrix4();
  /** The pose last applied. */
  lastPose: CharacterPose | null = null;
  /**
   * Metres per file unit the scene's asset was imported at (its scenario `scale`): the
   * stream's joints are scaled, the glTF's vertices are not, so meshes are scaled by it
   * before the joints move them (1: as the file has it).
   */
  readonly scale: number;
  private readonly scaleMatrix = new THREE.Matrix4();
  /** The skeleton drawn as bones: always for a character without meshes, else when `showBones` asks. */
  bones: BoneView | null = null;
  /** Whether the character has no mesh, so its bones are all it draws. */
  readonly bonesOnly: boolean;
  private flat = false;

  constructor(
    readonly id: number,
    readonly skeleton: Skeleton,
    template: AssetTemplate,
    shading: Shading,
    skinning: Skinning = "gpu",
  ) {
    const jointOfNode = new Map<number, number>();
    skeleton.sourceIndex.forEach((node, j) => jointOfNode.set(node, j));
    const meshes = template.instantiate();
    this.scale = fileScale(skeleton.streamRest, skeleton.sourceIndex, template.nodeTranslations);
    this.scaleMatrix.makeScale(this.scale, this.scale, this.scale);
    template.meshes.forEach(({ node, skin }, k) => {
      const mesh = meshes[k];
      const joint = node === undefined ? undefined : jointOfNode.get(node);
      if (!mesh || joint === undefined) return;
      const sm = mesh as THREE.SkinnedMesh;
      const skinned = sm.isSkinnedMesh && skin !== undefined && skeleton.skins[skin] !== undefined;
      const cpu = skinned && skinning === "cpu" ? new CpuSkin(sm) : null;
      const drawn = cpu?.mesh ?? mesh;
      this.group.add(drawn);
      drawn.matrixAutoUpdate = false;
      drawn.matrix.identity();
      drawn.frustumCulled = false;
      this.materials.set(drawn, drawn.material);
      if (skinned && skin !== undefined) {
        sm.bindMode = THREE.DetachedBindMode;
        sm.bindMatrix.identity();
        sm.bindMatrixInverse.identity();
        // The palette comes from the stream: three.js must not recompute it.
        sm.skeleton.update = () => {};
        this.skinned.push({ mesh: sm, skin, inverseBind: this.inverseBind(sm, skeleton.skins[skin]?.inverseBind ?? new Float32Array(0)), cpu });
      } else {
        this.rigid.push({ mesh, joint });
      }
      const set = skeleton.morphSets.find((s) => s.joint === joint);
      const influences = cpu?.influences ?? mesh.morphTargetInfluences;
      if (set && influences && influences.length > 0) this.morphs.push({ influences, offset: set.offset, count: influences.length });
    });
    this.bonesOnly = this.group.children.length === 0;
    if (this.bonesOnly) this.showBones(true);
    this.setShading(shading);
  }

  /** Draws the bones over the meshes (a character without meshes always shows them). */
  showBones(on: boolean): void {
    if (this.bonesOnly) on = true;
    if (on === (this.bones !== null)) return;
    if (!on) {
      this.bones?.dispose();
      this.bones = null;
      return;
    }
    this.bones = new BoneView(this.skeleton, !this.bonesOnly);
    this.bones.setFlat(this.flat);
    this.group.add(this.bones.group);
    if (this.lastPose) this.bones.update(modelMatrices(this.skeleton.parents, this.lastPose.local, this.lastPose.world));
  }

  /**
   * The inverse binds a skinned mesh's palette uses: the stream's, or at a scale other than
   * 1 the file's own (three.js `boneInverses`) with the scale applied after them, `S · B⁻¹`,
   * so `model · S · B⁻¹` takes the file's vertices to where the scaled skeleton has them.
   */
  private inverseBind(mesh: THREE.SkinnedMesh, fromStream: Float32Array): Float32Array {
    if (this.scale === 1 || mesh.skeleton.boneInverses.length * 16 !== fromStream.length) return fromStream;
    const out = new Float32Array(fromStream.length);
    mesh.skeleton.boneInverses.forEach((b, k) => out.set(b.clone().premultiply(this.scaleMatrix).elements, k * 16));
    return out;
  }

  /** Swaps every mesh to the shading's materials (the asset's own for `lit`). */
  setShading(s: Shading): void {
    for (const [mesh, m] of this.materials) mesh.material = materialFor(m, s);
    this.flat = s === "flat";
    this.bones?.setFlat(this.flat);
  }

  /** Poses the meshes: bone palettes, rigid node matrices, morph weights. */
  apply(p: CharacterPose): void {
    this.lastPose = p;
    // Morph weights first: a `CpuSkin` morphs before it skins.
    for (const { influences, offset, count } of this.morphs) {
      for (let i = 0; i < count; i++) influences[i] = p.morph[offset + i] ?? 0;
    }
    const model = modelMatrices(this.skeleton.parents, p.local, p.world);
    this.bones?.update(model);
    for (const { mesh, skin, inverseBind, cpu } of this.skinned) {
      const s = this.skeleton.skins[skin];
      if (!s) continue;
      if (this.palette.length < s.joints.length * 16) this.palette = new Float32Array(s.joints.length * 16);
      skinPalette(model, s.joints, inverseBind, this.palette);
      if (cpu) {
        cpu.update(this.palette);
        continue;
      }
      mesh.skeleton.boneMatrices?.set(this.palette.subarray(0, s.joints.length * 16));
      if (mesh.skeleton.boneTexture) mesh.skeleton.boneTexture.needsUpdate = true;
    }
    for (const { mesh, joint } of this.rigid) {
      mesh.matrix.fromArray(model, joint * 16);
      if (this.scale !== 1) mesh.matrix.multiply(this.scaleMatrix);
    }
  }

  /**
   * The box the character fills in the last applied pose: its joints, and its rigid meshes'
   * geometry boxes placed by their joints (empty before the first pose).
   */
  bounds(out = new THREE.Box3()): THREE.Box3 {
    out.makeEmpty();
    const p = this.lastPose;
    if (!p) return out;
    const model = modelMatrices(this.skeleton.parents, p.local, p.world);
    const v = new THREE.Vector3();
    for (let j = 0; j < this.skeleton.parents.length; j++) out.expandByPoint(v.set(model[j * 16 + 12] ?? 0, model[j * 16 + 13] ?? 0, model[j * 16 + 14] ?? 0));
    for (const { mesh, joint } of this.rigid) {
      const g = mesh.geometry;
      if (!g.boundingBox) g.computeBoundingBox();
      if (g.boundingBox) out.union(g.boundingBox.clone().applyMatrix4(this.matrix.fromArray(model, joint * 16).multiply(this.scaleMatrix)));
    }
    return out;
  }

  /** The morph weights on the meshes now, mesh by mesh. */
  morphInfluences(): number[] {
    return this.morphs.flatMap(({ influences }) => [...influences]);
  }

  /** Frees what is the character's own (bone textures); geometry and materials belong to the asset. */
  dispose(): void {
    for (const { mesh, cpu } of this.skinned) {
      mesh.skeleton.dispose();
      cpu?.dispose();
    }
    this.bones?.dispose();
    this.group.removeFromParent();
  }
}
