// Shared by every skinning stage (prepended by rigstream-render's loader): the quaternion and
// dual-quaternion helpers of dual quaternion skinning. Quaternions are (x, y, z, w).

struct DualQuat {
    real: vec4<f32>,
    dual: vec4<f32>,
}

// A morph target that is on: which target, with what weight (only non-zero weights are sent).
struct ActiveMorph {
    target_index: u32,
    weight: f32,
}

fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

// The translation a unit dual quaternion carries: 2 · dual · conj(real).
fn dq_translation(real: vec4<f32>, dual: vec4<f32>) -> vec3<f32> {
    return 2.0 * (real.w * dual.xyz - dual.w * real.xyz + cross(real.xyz, dual.xyz));
}

// Accumulates `d` with weight `w` into (real, dual), flipping it onto the first's hemisphere.
fn dq_accumulate(acc: ptr<function, DualQuat>, first: vec4<f32>, d: DualQuat, w: f32) {
    var s = w;
    if (dot(d.real, first) < 0.0) {
        s = -w;
    }
    (*acc).real += d.real * s;
    (*acc).dual += d.dual * s;
}

// Normalises an accumulated dual quaternion (a zero blend stays the identity).
fn dq_normalize(acc: DualQuat) -> DualQuat {
    let len = length(acc.real);
    if (len < 1e-12) {
        return DualQuat(vec4<f32>(0.0, 0.0, 0.0, 1.0), vec4<f32>(0.0));
    }
    return DualQuat(acc.real / len, acc.dual / len);
}

// A unit normal, or zero for a degenerate one (no NaN).
fn safe_normalize(n: vec3<f32>) -> vec3<f32> {
    let l = length(n);
    return select(vec3<f32>(0.0), n / l, l > 1e-20);
}

// A normal through a blended skinning matrix: by its cofactor (det · inverse-transpose, right
// under non-uniform scale), sign-corrected for mirroring; the CPU reference does the same.
fn cofactor_normal(m: mat4x4<f32>, n: vec3<f32>) -> vec3<f32> {
    let c0 = m[0].xyz;
    let c1 = m[1].xyz;
    let c2 = m[2].xyz;
    let cof = mat3x3<f32>(cross(c1, c2), cross(c2, c0), cross(c0, c1));
    let r = cof * n;
    return select(r, -r, dot(c0, cross(c1, c2)) < 0.0);
}
