/**
 * The viewer's glTF assets, parsed once per asset (by content hash) and copied per
 * character with three.js `SkeletonUtils.clone`: each copy has its own nodes and skeletons
 * (bone matrices, bone texture) and shares the asset's geometry, materials and textures.
 */
import type * as THREE from "three";
import { type GLTF, GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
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

  constructor(
    readonly hash: string,
    private readonly root: THREE.Object3D,
    gltf: Pick<GLTF, "parser">,
  ) {
    const nodeOf = (o: THREE.Object3D | null): number | undefined => {
      for (let x = o; x; x = x.parent) {
        const a = gltf.parser.associations.get(x);
        if (a?.nodes !== undefined) return a.nodes;
      }
      return undefined;
    };
    const nodes = gltf.parser.json?.nodes as Array<{ skin?: number }> | undefined;
    root.updateMatrixWorld(true);
    root.traverse((o) => {
      if (!(o as THREE.Mesh).isMesh) return;
      const node = nodeOf(o);
      const skin = (o as THREE.SkinnedMesh).isSkinnedMesh && node !== undefined ? nodes?.[node]?.skin : undefined;
      this.meshes.push({ node, skin });
    });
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
    this.parses++;
    const gltf = await this.loader.parseAsync(bytes, "");
    return new AssetTemplate(hash, gltf.scene, gltf);
  }
}
