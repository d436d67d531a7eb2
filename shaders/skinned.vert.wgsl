// The skinned, morphed vertex stage: morph deltas looked up by vertex index (only active
// targets), then linear blend or dual quaternion skinning with 4 or 8 influences, many
// characters per draw (instance i reads palette i). `vs_main` draws the mesh; `vs_outline`
// pushes it out along the normal for the toon outline (drawn with front faces culled).

struct Draw {
    vertex_count: u32,
    // Skin joints per palette (instance i's palette starts at i · joint_count).
    joint_count: u32,
    // Active morph targets per instance (instance i's list starts at i · active_count).
    active_count: u32,
    // 0: linear blend skinning, 1: dual quaternion skinning, 2: rigid (no skin).
    skinning: u32,
    // 4 or 8.
    influences: u32,
    // Outline width in world units (vs_outline).
    outline: f32,
    _pad0: u32,
    _pad1: u32,
}

struct VsIn {
    @builtin(vertex_index) vertex: u32,
    @builtin(instance_index) instance: u32,
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) joints0: vec4<u32>,
    @location(4) weights0: vec4<f32>,
    @location(5) joints1: vec4<u32>,
    @location(6) weights1: vec4<f32>,
}

struct VsOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
}

@group(0) @binding(0) var<uniform> camera: Camera;
@group(1) @binding(0) var<uniform> draw: Draw;
@group(1) @binding(1) var<storage, read> palette: array<mat4x4<f32>>;
@group(1) @binding(2) var<storage, read> dual_quats: array<DualQuat>;
@group(1) @binding(3) var<storage, read> active_morphs: array<ActiveMorph>;
@group(1) @binding(4) var<storage, read> position_deltas: array<vec4<f32>>;
@group(1) @binding(5) var<storage, read> normal_deltas: array<vec4<f32>>;

fn lbs(base: u32, j: vec4<u32>, w: vec4<f32>) -> mat4x4<f32> {
    return palette[base + j.x] * w.x + palette[base + j.y] * w.y + palette[base + j.z] * w.z
        + palette[base + j.w] * w.w;
}

fn skinned(v: VsIn) -> VsOut {
    // Morph first (deltas are in bind space), only the active targets.
    var p = v.position;
    var n = v.normal;
    let first_active = v.instance * draw.active_count;
    for (var k = 0u; k < draw.active_count; k += 1u) {
        let a = active_morphs[first_active + k];
        let at = a.target_index * draw.vertex_count + v.vertex;
        p += position_deltas[at].xyz * a.weight;
        n += normal_deltas[at].xyz * a.weight;
    }
    let base = v.instance * draw.joint_count;
    var world: vec3<f32>;
    var normal: vec3<f32>;
    if (draw.skinning == 1u) {
        let first = dual_quats[base + v.joints0.x].real;
        var acc = DualQuat(vec4<f32>(0.0), vec4<f32>(0.0));
        dq_accumulate(&acc, first, dual_quats[base + v.joints0.x], v.weights0.x);
        dq_accumulate(&acc, first, dual_quats[base + v.joints0.y], v.weights0.y);
        dq_accumulate(&acc, first, dual_quats[base + v.joints0.z], v.weights0.z);
        dq_accumulate(&acc, first, dual_quats[base + v.joints0.w], v.weights0.w);
        if (draw.influences == 8u) {
            dq_accumulate(&acc, first, dual_quats[base + v.joints1.x], v.weights1.x);
            dq_accumulate(&acc, first, dual_quats[base + v.joints1.y], v.weights1.y);
            dq_accumulate(&acc, first, dual_quats[base + v.joints1.z], v.weights1.z);
            dq_accumulate(&acc, first, dual_quats[base + v.joints1.w], v.weights1.w);
        }
        let dq = dq_normalize(acc);
        world = quat_rotate(dq.real, p) + dq_translation(dq.real, dq.dual);
        normal = quat_rotate(dq.real, n);
    } else if (draw.skinning == 0u) {
        var m = lbs(base, v.joints0, v.weights0);
        if (draw.influences == 8u) {
            m += lbs(base, v.joints1, v.weights1);
        }
        world = (m * vec4<f32>(p, 1.0)).xyz;
        normal = cofactor_normal(m, n);
    } else {
        // Rigid: the palette holds the mesh node's world matrix.
        let m = palette[base];
        world = (m * vec4<f32>(p, 1.0)).xyz;
        normal = cofactor_normal(m, n);
    }
    var out: VsOut;
    out.world = world;
    out.normal = safe_normalize(normal);
    out.uv = v.uv;
    out.clip = camera.view_proj * vec4<f32>(world, 1.0);
    return out;
}

@vertex
fn vs_main(v: VsIn) -> VsOut {
    return skinned(v);
}

@vertex
fn vs_outline(v: VsIn) -> VsOut {
    var out = skinned(v);
    out.world = out.world + out.normal * draw.outline;
    out.clip = camera.view_proj * vec4<f32>(out.world, 1.0);
    return out;
}
