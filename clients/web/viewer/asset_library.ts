/**
 * The viewer's glTF assets, parsed once per asset (by content hash) and copied per
 * character with three.js `SkeletonUtils.clone`: each copy has its own nodes and skeletons
 * (bone matrices, bone texture) and shares the asset's geometry, materials and textures.
 * The file's node translations are kept so a character can tell the scale its scenario
 * gave the asset (`fileScale`). Unindexed geometry without morph targets is indexed once
 * per asset (three.js `mergeVertices`), so each shared vertex is skinned once: the Fox's
 * 1,728 vertices are 434. A file that is not glTF (the server serves a BVH take's own text)
 * gives a template without meshes: its characters are drawn as bones (`BoneView`).
 */
import * as THREE from "three";
import { type GLTF, GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { mergeVertices } from "three/addons/utils/BufferGeometryUtils.js";
import { clone as cloneSkinned } from "three/addons/utils/SkeletonUtils.js";

/** One mesh of an asset: the glTF node it belongs to and, when skinned, that node's skin. */
export interface TemplateMesh {
  node: number | undefined;
  skin: number | undefined;
}

/** An asset parsed once: the glTF scene, never shown itself, and what each of its meshes is. */
export class AssetTemplate {
  /** The meshes in the scene's traversal order, which every copy shares. */
  readonly meshes: TemplateMesh[] = [];
  /** Each glTF node's translation as the file has it (from `translation` or `matrix`). */
  readonly nodeTranslations: Array<[number, number, number]> = [];

  constructor(
    readonly hash: string,
    private readonly root: THREE.Object3D,
    gltf: Pick<GLTF, "parser"> | null,
  ) {
    if (!gltf) return;
    const nodeOf = (o: THREE.Object3D | null): number | undefined => {
      for (let x = o; x; x = x.parent) {
        const a = gltf.parser.associations.get(x);
        if (a?.nodes !== undefined) return a.nodes;
      }
      return undefined;
    };
    const nodes = gltf.parser.json?.nodes as Array<{ skin?: number; translation?: number[]; matrix?: number[] }> | undefined;
    for (const n of nodes ?? []) {
      const t = n.translation ?? (n.matrix ? n.matrix.slice(12, 15) : [0, 0, 0]);
      this.nodeTranslations.push([t[0] ?? 0, t[1] ?? 0, t[2] ?? 0]);
    }
    root.updateMatrixWorld(true);
    root.traverse((o) => {
      if (!(o as THREE.Mesh).isMesh) return;
      indexOnce(o as THREE.Mesh);
      const node = nodeOf(o);
      const skin = (o as THREE.SkinnedMesh).isSkinnedMesh && node !== undefined ? nodes?.[node]?.skin : undefined;
      this.meshes.push({ node, skin });
    });
  }

  /** A template without meshes, for an asset that is a skeleton only (a BVH take). */
  static skeletonOnly(hash: string): AssetTemplate {
    return new AssetTemplate(hash, new THREE.Group(), null);
  }

  /** A fresh copy's meshes, in `meshes` order: own nodes and skeletons, shared geometry and materials. */
  instantiate(): THREE.Mesh[] {
    const copy = cloneSkinned(this.root);
    const out: THREE.Mesh[] = [];
    copy.traverse((o) => {
      if ((o as THREE.Mesh).isMesh) out.push(o as THREE.Mesh);
    });
    return out;
  }
}

/**
 * Indexes `mesh`'s geometry when the file left it unindexed, merging equal vertices (every
 * attribute equal). Geometry with morph targets is left as it is: `mergeVertices` compares
 * the base attributes only, and would merge vertices whose targets differ.
 */
function indexOnce(mesh: THREE.Mesh): void {
  const g = mesh.geometry;
  if (g.index || Object.keys(g.morphAttributes).length > 0) return;
  const indexed = mergeVertices(g);
  if (indexed.getAttribute("position").count < g.getAttribute("position").count) mesh.geometry = indexed;
}

/** Assets by content hash: fetched and parsed once, whatever the number of characters using them. */
export class AssetLibrary {
  private readonly templates = new Map<string, Promise<AssetTemplate>>();
  private readonly loader = new GLTFLoader();
  /** glTF parses done (one per asset). */
  parses = 0;

  constructor(private readonly fetchBytes: (hash: string) => Promise<ArrayBuffer>) {}

  /** The asset's template; a failed fetch or parse is forgotten, so a later call tries again. */
  template(hash: string): Promise<AssetTemplate> {
    let t = this.templates.get(hash);
    if (!t) {
      t = this.load(hash);
      this.templates.set(hash, t);
      t.catch(() => this.templates.delete(hash));
    }
    return t;
  }

  private async load(hash: string): Promise<AssetTemplate> {
    const bytes = await this.fetchBytes(hash);
    if (!isGltf(bytes)) return AssetTemplate.skeletonOnly(hash);
    this.parses++;
    const gltf = await this.loader.parseAsync(bytes, "");
    return new AssetTemplate(hash, gltf.scene, gltf);
  }
}

/** Whether `bytes` are glTF: a GLB (magic `glTF`) or JSON (first non-blank byte `{`). */
export function isGltf(bytes: ArrayBuffer): boolean {
  const b = new Uint8Array(bytes, 0, Math.min(bytes.byteLength, 64));
  if (b[0] === 0x67 && b[1] === 0x6c && b[2] === 0x54 && b[3] === 0x46) return true;
  const first = b.find((c) => c !== 0x20 && c !== 0x09 && c !== 0x0a && c !== 0x0d && c !== 0xef && c !== 0xbb && c !== 0xbf);
  return first === 0x7b;
}

/**
 * The scale a scenario applied to an asset at import (`scale` in `[[asset]]`): the median
 * ratio of the stream's rest translations to the file's, over joints whose file translation
 * is not zero; 1 when they agree to 1e-4. Only lengths are compared, so an `up_axis` turn
 * of the roots does not change it.
 */
export function fileScale(streamRest: ArrayLike<number>, sourceIndex: ArrayLike<number>, nodeTranslations: ReadonlyArray<readonly [number, number, number]>): number {
  const ratios: number[] = [];
  for (let j = 0; j < sourceIndex.length; j++) {
    const t = nodeTranslations[sourceIndex[j] ?? -1];
    if (!t) continue;
    const file = Math.hypot(t[0], t[1], t[2]);
    if (file < 1e-6) continue;
    const o = j * 10;
    ratios.push(Math.hypot(streamRest[o] ?? 0, streamRest[o + 1] ?? 0, streamRest[o + 2] ?? 0) / file);
  }
  if (ratios.length === 0) return 1;
  ratios.sort((a, b) => a - b);
  const s = ratios[ratios.length >> 1] ?? 1;
  return Math.abs(s - 1) < 1e-4 || !(s > 0) ? 1 : s;
}
