/**
 * A character's skeleton drawn as bones: an octahedron from every joint to each child and a
 * diamond on every joint, rebuilt from the pose's model matrices each time the character is
 * posed (24 vertices a bone or joint, a few thousand for a mocap rig), so any skeleton is
 * visible, a BVH take without a mesh included. The shapes are the server render's
 * (`rigstream_assets::bone_mesh`): width 12 % of a bone's length within 0.6–3.5 % of the
 * skeleton's extent, widest at 18 % of the bone, the square waist turned with the parent's
 * x axis. Over a character's mesh (`overlay`) the bones draw without the depth test, so
 * they show through it. The selected joint gets a marker on top of everything.
 */
import * as THREE from "three";

import type { Skeleton } from "../src/index.js";

const WIDTH_OF_LENGTH = 0.12;
const WIDTH_RANGE_OF_EXTENT: [number, number] = [0.006, 0.035];
const WAIST = 0.18;
const DIAMOND_OF_EXTENT = 0.012;
/** The colours of bones and of joints (lit shading), and of the selected joint's marker. */
export const BONE_COLOR = 0x6fc3ff;
export const JOINT_COLOR = 0xffd166;
export const SELECTED_COLOR = 0xff3d7f;
const VERTICES_PER_SHAPE = 24;

/** One character's bones, joints and selection marker. */
export class BoneView {
  /** Everything drawn: the bones mesh and the marker. */
  readonly group = new THREE.Group();
  /** The joints' positions in the last pose, 3 per joint (scene space). */
  readonly joints: Float32Array;
  private readonly mesh: THREE.Mesh;
  private readonly marker: THREE.Mesh;
  private readonly positions: THREE.BufferAttribute;
  private readonly lit: THREE.MeshLambertMaterial;
  private readonly white = new THREE.MeshBasicMaterial({ color: 0xffffff });
  /** Skeleton extent (joints' box diagonal) of the first pose: sets widths and the marker's size. */
  private extent = 0;
  /** The joint the marker sits on, or -1. */
  selected = -1;

  constructor(
    readonly skeleton: Skeleton,
    readonly overlay: boolean,
  ) {
    const n = skeleton.parents.length;
    this.joints = new Float32Array(n * 3);
    const shapes = n + [...skeleton.parents].filter((p) => p >= 0).length;
    const g = new THREE.BufferGeometry();
    this.positions = new THREE.BufferAttribute(new Float32Array(shapes * VERTICES_PER_SHAPE * 3), 3);
    this.positions.setUsage(THREE.DynamicDrawUsage);
    g.setAttribute("position", this.positions);
    g.setAttribute("normal", new THREE.BufferAttribute(new Float32Array(shapes * VERTICES_PER_SHAPE * 3), 3));
    g.setAttribute("color", new THREE.BufferAttribute(this.colours(shapes), 3));
    this.lit = new THREE.MeshLambertMaterial({ vertexColors: true, depthTest: !overlay, transparent: overlay, opacity: overlay ? 0.9 : 1 });
    this.mesh = new THREE.Mesh(g, this.lit);
    this.mesh.frustumCulled = false;
    this.mesh.renderOrder = overlay ? 10 : 0;
    this.marker = new THREE.Mesh(new THREE.SphereGeometry(1, 12, 8), new THREE.MeshBasicMaterial({ color: SELECTED_COLOR, depthTest: false, transparent: true }));
    this.marker.renderOrder = 11;
    this.marker.visible = false;
    this.marker.frustumCulled = false;
    this.group.add(this.mesh, this.marker);
  }

  /** Bones first (in joint order, a bone per joint with a parent), then one diamond per joint. */
  private colours(shapes: number): Float32Array {
    const out = new Float32Array(shapes * VERTICES_PER_SHAPE * 3);
    const bones = shapes - this.skeleton.parents.length;
    const bone = new THREE.Color(BONE_COLOR);
    const joint = new THREE.Color(JOINT_COLOR);
    for (let s = 0; s < shapes; s++) {
      const c = s < bones ? bone : joint;
      for (let v = 0; v < VERTICES_PER_SHAPE; v++) c.toArray(out, (s * VERTICES_PER_SHAPE + v) * 3);
    }
    return out;
  }

  /** `flat`: white and unlit like the silhouettes; otherwise lit in the bone colours. */
  setFlat(flat: boolean): void {
    this.white.depthTest = !this.overlay;
    this.mesh.material = flat ? this.white : this.lit;
  }

  /** Rebuilds the shapes from the pose's model matrices (16 a joint, column-major, scene space). */
  update(model: ArrayLike<number>): void {
    const parents = this.skeleton.parents;
    const n = parents.length;
    for (let j = 0; j < n; j++) for (let k = 0; k < 3; k++) this.joints[j * 3 + k] = model[j * 16 + 12 + k] ?? 0;
    if (this.extent === 0) this.extent = extentOf(this.joints) || 1;
    const out = this.positions.array as Float32Array;
    let v = 0;
    for (let j = 0; j < n; j++) {
      const p = parents[j] ?? -1;
      if (p >= 0) v = this.bone(out, v, model, p, j);
    }
    for (let j = 0; j < n; j++) v = this.diamond(out, v, j, this.extent * DIAMOND_OF_EXTENT);
    this.positions.needsUpdate = true;
    this.mesh.geometry.computeVertexNormals();
    this.placeMarker();
  }

  /** Puts the marker on `joint` (-1: none). */
  select(joint: number): void {
    this.selected = joint >= 0 && joint < this.skeleton.parents.length ? joint : -1;
    this.placeMarker();
  }

  private placeMarker(): void {
    const j = this.selected;
    this.marker.visible = j >= 0;
    if (j < 0) return;
    this.marker.position.fromArray(this.joints, j * 3);
    this.marker.scale.setScalar(this.extent * DIAMOND_OF_EXTENT * 2.2);
  }

  /** The octahedron from joint `p` to joint `j`, written at vertex `v`; the next vertex. */
  private bone(out: Float32Array, v: number, model: ArrayLike<number>, p: number, j: number): number {
    const a = new THREE.Vector3().fromArray(this.joints, p * 3);
    const b = new THREE.Vector3().fromArray(this.joints, j * 3);
    const axis = b.clone().sub(a);
    const length = axis.length();
    if (length < 1e-6 * this.extent) return this.degenerate(out, v, a);
    const dir = axis.clone().divideScalar(length);
    const [lo, hi] = WIDTH_RANGE_OF_EXTENT;
    const half = Math.min(Math.max(length * WIDTH_OF_LENGTH, lo * this.extent), hi * this.extent) * 0.5;
    const e1 = perpendicular(dir, model, p);
    const e2 = dir.clone().cross(e1);
    const waist = a.clone().addScaledVector(axis, WAIST);
    const ring = [e1, e2, e1.clone().negate(), e2.clone().negate()].map((e) => waist.clone().addScaledVector(e, half));
    for (let k = 0; k < 4; k++) {
      const r0 = ring[k] as THREE.Vector3;
      const r1 = ring[(k + 1) % 4] as THREE.Vector3;
      v = triangle(out, v, a, r0, r1, waist);
      v = triangle(out, v, b, r1, r0, waist);
    }
    return v;
  }

  private diamond(out: Float32Array, v: number, j: number, r: number): number {
    const c = new THREE.Vector3().fromArray(this.joints, j * 3);
    const ring = [new THREE.Vector3(r, 0, 0), new THREE.Vector3(0, 0, r), new THREE.Vector3(-r, 0, 0), new THREE.Vector3(0, 0, -r)].map((e) => e.add(c));
    const top = c.clone().setY(c.y + r);
    const bottom = c.clone().setY(c.y - r);
    for (let k = 0; k < 4; k++) {
      const r0 = ring[k] as THREE.Vector3;
      const r1 = ring[(k + 1) % 4] as THREE.Vector3;
      v = triangle(out, v, top, r0, r1, c);
      v = triangle(out, v, bottom, r1, r0, c);
    }
    return v;
  }

  /** A zero-length bone: its vertices all on one point (drawn as nothing). */
  private degenerate(out: Float32Array, v: number, at: THREE.Vector3): number {
    for (let k = 0; k < VERTICES_PER_SHAPE; k++) at.toArray(out, (v + k) * 3);
    return v + VERTICES_PER_SHAPE;
  }

  dispose(): void {
    this.mesh.geometry.dispose();
    this.lit.dispose();
    this.white.dispose();
    this.marker.geometry.dispose();
    (this.marker.material as THREE.Material).dispose();
    this.group.removeFromParent();
  }
}

/** The diagonal of the box of `xyz` (3 per point). */
function extentOf(xyz: Float32Array): number {
  const box = new THREE.Box3();
  const p = new THREE.Vector3();
  for (let i = 0; i < xyz.length; i += 3) box.expandByPoint(p.fromArray(xyz, i));
  return box.isEmpty() ? 0 : box.getSize(p).length();
}

/** A unit vector perpendicular to `dir`: joint `p`'s x axis without its `dir` part, else its z axis, else any. */
function perpendicular(dir: THREE.Vector3, model: ArrayLike<number>, p: number): THREE.Vector3 {
  for (const col of [0, 8]) {
    const a = new THREE.Vector3(model[p * 16 + col] ?? 0, model[p * 16 + col + 1] ?? 0, model[p * 16 + col + 2] ?? 0);
    a.addScaledVector(dir, -a.dot(dir));
    if (a.lengthSq() > 1e-12) return a.normalize();
  }
  const any = Math.abs(dir.y) < 0.9 ? new THREE.Vector3(0, 1, 0) : new THREE.Vector3(1, 0, 0);
  return any.addScaledVector(dir, -any.dot(dir)).normalize();
}

/** Writes a triangle at vertex `v`, wound counter-clockwise seen from outside `centre`; the next vertex. */
function triangle(out: Float32Array, v: number, a: THREE.Vector3, b: THREE.Vector3, c: THREE.Vector3, centre: THREE.Vector3): number {
  const n = b.clone().sub(a).cross(c.clone().sub(a));
  const mid = a.clone().add(b).add(c).divideScalar(3).sub(centre);
  const [x, y] = n.dot(mid) < 0 ? [c, b] : [b, c];
  a.toArray(out, v * 3);
  x.toArray(out, (v + 1) * 3);
  y.toArray(out, (v + 2) * 3);
  return v + 3;
}
