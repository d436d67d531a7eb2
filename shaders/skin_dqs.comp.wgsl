// Dual quaternion skinning as a compute stage: the weighted dual quaternions of 4 or 8 joints
// blended (antipodality fixed against the first), normalised, applied to position and normal.

struct Params {
    vertex_count: u32,
    // 4 or 8.
    influences: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
// One unit dual quaternion per skin joint (joint world · inverse bind, rigid part).
@group(0) @binding(1) var<storage, read> dual_quats: array<DualQuat>;
@group(0) @binding(2) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> normals: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> joints: array<vec4<u32>>;
@group(0) @binding(5) var<storage, read> weights: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> out_positions: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> out_normals: array<vec4<f32>>;

@compute @workgroup_size(64)
fn skin(@builtin(global_invocation_id) id: vec3<u32>) {
    let v = id.x;
    if (v >= params.vertex_count) {
        return;
    }
    let groups = max(params.influences / 4u, 1u);
    let first = dual_quats[joints[v * groups].x].real;
    var acc = DualQuat(vec4<f32>(0.0), vec4<f32>(0.0));
    for (var g = 0u; g < groups; g += 1u) {
        let j = joints[v * groups + g];
        let w = weights[v * groups + g];
        dq_accumulate(&acc, first, dual_quats[j.x], w.x);
        dq_accumulate(&acc, first, dual_quats[j.y], w.y);
        dq_accumulate(&acc, first, dual_quats[j.z], w.z);
        dq_accumulate(&acc, first, dual_quats[j.w], w.w);
    }
    let dq = dq_normalize(acc);
    let p = quat_rotate(dq.real, positions[v].xyz) + dq_translation(dq.real, dq.dual);
    let n = quat_rotate(dq.real, normals[v].xyz);
    out_positions[v] = vec4<f32>(p, 1.0);
    out_normals[v] = vec4<f32>(safe_normalize(n), 0.0);
}
