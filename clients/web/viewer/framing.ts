/** Orbit-camera framing: put a box in view by moving the camera and its orbit target. */
import * as THREE from "three";

/** How `frameBox` places the camera. */
export interface FramingOptions {
  /** The direction from the target to the camera; by default the camera's current one. */
  direction?: THREE.Vector3;
  /** The bounding sphere's radius is scaled by this, for room around the box. */
  margin?: number;
  /** The least radius framed (a point-sized box still gets a view), in scene units. */
  minRadius?: number;
}

/** The direction the viewer frames a scene from: in front, a little right and above. */
export const DEFAULT_DIRECTION = new THREE.Vector3(0.45, 0.3, 1).normalize();

/**
 * Moves the orbit `target` to the box's centre and the camera back along the view direction
 * until the box's bounding sphere fits the narrower of the vertical and horizontal fields of
 * view. Returns false (nothing moved) for an empty box.
 */
export function frameBox(camera: THREE.PerspectiveCamera, target: THREE.Vector3, box: THREE.Box3, o: FramingOptions = {}): boolean {
  if (box.isEmpty()) return false;
  const centre = box.getCenter(new THREE.Vector3());
  const radius = Math.max((box.getSize(new THREE.Vector3()).length() / 2) * (o.margin ?? 1.2), o.minRadius ?? 0.25);
  const vertical = (camera.fov * Math.PI) / 180;
  const horizontal = 2 * Math.atan(Math.tan(vertical / 2) * Math.max(camera.aspect, 1e-3));
  const distance = radius / Math.sin(Math.min(vertical, horizontal) / 2);
  const dir = (o.direction ?? camera.position.clone().sub(target)).clone();
  if (dir.lengthSq() < 1e-12) dir.copy(DEFAULT_DIRECTION);
  dir.normalize();
  target.copy(centre);
  camera.position.copy(centre).addScaledVector(dir, distance);
  fitClipPlanes(camera, distance);
  return true;
}

/**
 * Near and far planes for a camera `distance` from what it looks at: 0.05 and 1000 for a
 * scene of metres, growing with the distance (far 20×, near 1/2000 of it) for larger ones
 * such as a crowd of Foxes in their own units, so depth precision follows the scene's scale.
 */
export function fitClipPlanes(camera: THREE.PerspectiveCamera, distance: number): void {
  camera.far = Math.max(1000, distance * 20);
  camera.near = Math.max(0.05, distance / 2000);
  camera.updateProjectionMatrix();
}
