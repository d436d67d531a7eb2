// The viewer's JavaScript skinning against the same sums written out by hand: two joints,
// a vertex on each and one shared half and half, a morph target, normals.
import * as THREE from "three";
import { expect, test } from "vitest";

import { CpuSkin } from "../viewer/cpu_skin.js";

function mesh(): THREE.SkinnedMesh {
  const g = new THREE.BufferGeometry();
  g.setAttribute("position", new THREE.BufferAttribute(new Float32Array([1, 0, 0, 0, 1, 0, 0, 0, 1]), 3));
  g.setAttribute("normal", new THREE.BufferAttribute(new Float32Array([1, 0, 0, 0, 1, 0, 0, 0, 1]), 3));
  g.setAttribute("skinIndex", new THREE.BufferAttribute(new Uint16Array([0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0]), 4));
  g.setAttribute("skinWeight", new THREE.BufferAttribute(new Float32Array([1, 0, 0, 0, 1, 0, 0, 0, 0.5, 0.5, 0, 0]), 4));
  g.morphAttributes.position = [new THREE.BufferAttribute(new Float32Array([0, 0, 0, 0, 0, 0, 0, 0, 2]), 3)];
  g.morphTargetsRelative = true;
  g.setIndex([0, 1, 2]);
  const bones = [new THREE.Bone(), new THREE.Bone()];
  const m = new THREE.SkinnedMesh(g, new THREE.MeshBasicMaterial());
  m.bind(new THREE.Skeleton(bones));
  return m;
}

test("CpuSkin morphs, then skins positions and normals with Σ w·B", () => {
  const skin = new CpuSkin(mesh());
  // Joint 0 moves by (10, 0, 0); joint 1 turns 90° about z.
  const b0 = new THREE.Matrix4().makeTranslation(10, 0, 0);
  const b1 = new THREE.Matrix4().makeRotationZ(Math.PI / 2);
  const palette = new Float32Array(32);
  palette.set(b0.elements, 0);
  palette.set(b1.elements, 16);
  skin.influences[0] = 0.5;
  skin.update(palette);
  const p = Array.from(skin.mesh.geometry.getAttribute("position").array as Float32Array);
  const n = Array.from(skin.mesh.geometry.getAttribute("normal").array as Float32Array);
  // Vertex 0 on joint 0: (1, 0, 0) + (10, 0, 0). Vertex 1 on joint 1: (0, 1, 0) turned to (-1, 0, 0).
  // Vertex 2, morphed to (0, 0, 2), half on each: 0.5·(10, 0, 2) + 0.5·(0, 0, 2) = (5, 0, 2).
  const expected = [11, 0, 0, -1, 0, 0, 5, 0, 2];
  p.forEach((v, i) => expect(v).toBeCloseTo(expected[i] ?? NaN, 5));
  // Normals take the linear part only: (1,0,0) stays, (0,1,0) turns to (-1,0,0), (0,0,1) stays.
  const normals = [1, 0, 0, -1, 0, 0, 0, 0, 1];
  n.forEach((v, i) => expect(v).toBeCloseTo(normals[i] ?? NaN, 5));
  // The index and other attributes are the asset's, shared; skin attributes are not drawn.
  expect(skin.mesh.geometry.index).not.toBeNull();
  expect(skin.mesh.geometry.getAttribute("skinIndex")).toBeUndefined();
  expect(skin.mesh.isMesh && !(skin.mesh as THREE.SkinnedMesh).isSkinnedMesh).toBe(true);
});

test("CpuSkin frees only its own buffers", () => {
  const source = mesh();
  const skin = new CpuSkin(source);
  skin.dispose();
  expect(source.geometry.index).not.toBeNull();
  expect(source.geometry.getAttribute("position").count).toBe(3);
});
