// Shared by every stage (prepended by rigstream-render's loader): the quaternion and
// dual-quaternion helpers of dual quaternion skinning (quaternions are (x, y, z, w)), and the
// camera, material and fragment-input types the vertex and fragment stages agree on.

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

// The camera uniform (group 0, binding 0).
struct Camera {
    view_proj: mat4x4<f32>,
    eye: vec4<f32>,
}

// The material uniform (group 2, binding 0) of the lit and toon stages.
struct Material {
    base_color: vec4<f32>,
    // xyz: direction the light travels (world); w: ambient.
    light: vec4<f32>,
    // Toon: x rim strength, y rim exponent, z outline darkness (0..1), w unused.
    rim: vec4<f32>,
}

// What the vertex stage hands the fragment stages.
struct FsIn {
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
}
