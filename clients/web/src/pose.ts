/**
 * Pose maths for decoded streams: transform rows (t xyz, r xyzw, s xyz) to column-major 4×4
 * matrices, forward kinematics, and skinning palettes, in Float32Arrays ready for the GPU.
 */

/** Writes the column-major 4×4 matrix of a transform row (`rows[o..o+10]`) to `out[k..k+16]`. */
export function trsMatrix(rows: ArrayLike<number>, o: number, out: Float32Array | Float64Array, k: number): void {
  const tx = rows[o] ?? 0, ty = rows[o + 1] ?? 0, tz = rows[o + 2] ?? 0;
  let x = rows[o + 3] ?? 0, y = rows[o + 4] ?? 0, z = rows[o + 5] ?? 0, w = rows[o + 6] ?? 1;
  const n = Math.hypot(x, y, z, w) || 1;
  x /= n; y /= n; z /= n; w /= n;
  const sx = rows[o + 7] ?? 1, sy = rows[o + 8] ?? 1, sz = rows[o + 9] ?? 1;
  out[k] = (1 - 2 * (y * y + z * z)) * sx;
  out[k + 1] = 2 * (x * y + z * w) * sx;
  out[k + 2] = 2 * (x * z - y * w) * sx;
  out[k + 3] = 0;
  out[k + 4] = 2 * (x * y - z * w) * sy;
  out[k + 5] = (1 - 2 * (x * x + z * z)) * sy;
  out[k + 6] = 2 * (y * z + x * w) * sy;
  out[k + 7] = 0;
  out[k + 8] = 2 * (x * z + y * w) * sz;
  out[k + 9] = 2 * (y * z - x * w) * sz;
  out[k + 10] = (1 - 2 * (x * x + y * y)) * sz;
  out[k + 11] = 0;
  out[k + 12] = tx;
  out[k + 13] = ty;
  out[k + 14] = tz;
  out[k + 15] = 1;
}

/** `out[o..o+16] = a[ao..] · b[bo..]` (column-major 4×4). */
export function mul4(a: ArrayLike<number>, ao: number, b: ArrayLike<number>, bo: number, out: Float32Array | Float64Array, o: number): void {
  for (let c = 0; c < 4; c++) {
    for (let r = 0; r < 4; r++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += (a[ao + k * 4 + r] ?? 0) * (b[bo + c * 4 + k] ?? 0);
      out[o + c * 4 + r] = s;
    }
  }
}

/**
 * World matrices of every joint (16 per joint, column-major, float64): `world · parent
 * chain · local`. `parents[j]` is -1 for a root; parents come before children.
 */
export function modelMatrices(parents: ArrayLike<number>, local: ArrayLike<number>, world: ArrayLike<number>): Float64Array {
  const n = parents.length;
  const out = new Float64Array(n * 16);
  const w = new Float64Array(16);
  trsMatrix(world, 0, w, 0);
  const l = new Float64Array(16);
  for (let j = 0; j < n; j++) {
    trsMatrix(local, j * 10, l, 0);
    const p = parents[j] ?? -1;
    if (p < 0) mul4(w, 0, l, 0, out, j * 16);
    else mul4(out, p * 16, l, 0, out, j * 16);
  }
  return out;
}

/** A skin's palette: `model[joint] · inverseBind` per skin joint, into `out` (16 each). */
export function skinPalette(model: Float64Array, joints: ArrayLike<number>, inverseBind: ArrayLike<number>, out: Float32Array): void {
  for (let k = 0; k < joints.length; k++) mul4(model, (joints[k] ?? 0) * 16, inverseBind, k * 16, out, k * 16);
}
