/**
 * Joints under the pointer: hovering the canvas names the nearest joint of a character whose
 * bones show (within `PICK_PX`), in a tooltip; a click without a drag selects it, and its
 * `BoneView` marks it. Joints are picked on the screen, by projecting each joint of the last
 * drawn pose with the orbit camera, so a thin bone far away is as easy to hit as a near one.
 */
import * as THREE from "three";

import type { CharacterView } from "./character_view.js";

/** How near the pointer a joint must be, in CSS pixels. */
export const PICK_PX = 12;
/** A pointer that moved more than this between press and release dragged the camera, not clicked. */
const CLICK_PX = 4;

/** A joint on the screen: its character, index and name, and where it is in CSS pixels of the canvas. */
export interface ScreenJoint {
  id: number;
  joint: number;
  name: string;
  x: number;
  y: number;
}

/** Every joint of `v`'s bones projected into a canvas of `width` × `height` CSS pixels (those in front of the camera). */
export function jointsOnScreen(v: CharacterView, camera: THREE.Camera, width: number, height: number): ScreenJoint[] {
  const b = v.bones;
  if (!b) return [];
  const out: ScreenJoint[] = [];
  const p = new THREE.Vector3();
  for (let j = 0; j < b.joints.length / 3; j++) {
    p.fromArray(b.joints, j * 3).project(camera);
    if (p.z < -1 || p.z > 1) continue;
    out.push({ id: v.id, joint: j, name: v.skeleton.names[j] ?? `joint ${j}`, x: ((p.x + 1) / 2) * width, y: ((1 - p.y) / 2) * height });
  }
  return out;
}

/** The joint nearest (`x`, `y`) within `maxPx` over `views`, or null. */
export function pickJoint(views: Iterable<CharacterView>, camera: THREE.Camera, width: number, height: number, x: number, y: number, maxPx = PICK_PX): ScreenJoint | null {
  let best: ScreenJoint | null = null;
  let bestD = maxPx;
  for (const v of views) {
    for (const s of jointsOnScreen(v, camera, width, height)) {
      const d = Math.hypot(s.x - x, s.y - y);
      if (d <= bestD) [best, bestD] = [s, d];
    }
  }
  return best;
}

/** The tooltip and the selection, wired to the canvas's pointer events. */
export class JointPicker {
  /** The joint under the pointer now, or null. */
  hovered: ScreenJoint | null = null;
  /** The selected joint, or null. */
  selected: { id: number; joint: number; name: string } | null = null;
  private pressedAt: [number, number] | null = null;

  constructor(
    private readonly canvas: HTMLCanvasElement,
    private readonly tip: HTMLElement,
    private readonly views: () => Iterable<CharacterView>,
    private readonly camera: THREE.Camera,
    private readonly onSelect: (s: JointPicker["selected"]) => void = () => {},
  ) {
    canvas.addEventListener("pointermove", (e) => this.hover(e.offsetX, e.offsetY));
    canvas.addEventListener("pointerleave", () => this.hover(-1e9, -1e9));
    canvas.addEventListener("pointerdown", (e) => {
      this.pressedAt = [e.offsetX, e.offsetY];
    });
    canvas.addEventListener("pointerup", (e) => {
      const p = this.pressedAt;
      this.pressedAt = null;
      if (p && Math.hypot(e.offsetX - p[0], e.offsetY - p[1]) <= CLICK_PX) this.click(e.offsetX, e.offsetY);
    });
  }

  /** The canvas's size in CSS pixels. */
  size(): [number, number] {
    const r = this.canvas.getBoundingClientRect();
    return [r.width, r.height];
  }

  /** Names the joint at (`x`, `y`) (CSS pixels of the canvas) in the tooltip; the joint, or null. */
  hover(x: number, y: number): ScreenJoint | null {
    const [w, h] = this.size();
    this.hovered = pickJoint(this.views(), this.camera, w, h, x, y);
    const t = this.tip;
    if (!this.hovered) {
      t.style.display = "none";
      return null;
    }
    t.textContent = this.hovered.name;
    t.style.display = "block";
    t.style.left = `${x + 14}px`;
    t.style.top = `${y + 10}px`;
    return this.hovered;
  }

  /** Selects the joint at (`x`, `y`), or clears the selection where there is none. */
  click(x: number, y: number): void {
    const [w, h] = this.size();
    const s = pickJoint(this.views(), this.camera, w, h, x, y);
    this.select(s ? { id: s.id, joint: s.joint, name: s.name } : null);
  }

  /** Marks `s` on its character's bones (null: no joint) and clears any other mark. */
  select(s: JointPicker["selected"]): void {
    this.selected = s;
    for (const v of this.views()) v.bones?.select(s && v.id === s.id ? s.joint : -1);
    this.onSelect(s);
  }
}
