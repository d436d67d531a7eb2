// Linear blend skinning as a compute stage: every vertex's position and normal by its 4 or 8
// weighted palette matrices (glTF JOINTS_0/WEIGHTS_0 and, for 8, JOINTS_1/WEIGHTS_1).

struct Params {
    vertex_count: u32,
    // 4 or 8.
    influences: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
// One model-space skinning matrix per skin joint (joint world · inverse bind).
@group(0) @binding(1) var<storage, read> palette: array<mat4x4<f32>>;
@group(0) @binding(2) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> normals: array<vec4<f32>>;
// influences / 4 groups per vertex.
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
    var m = mat4x4<f32>(vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0), vec4<f32>(0.0));
    for (var g = 0u; g < groups; g += 1u) {
        let j = joints[v * groups + g];
        let w = weights[v * groups + g];
        m += palette[j.x] * w.x + palette[j.y] * w.y + palette[j.z] * w.z + palette[j.w] * w.w;
    }
    let p = m * vec4<f32>(positions[v].xyz, 1.0);
    let n = cofactor_normal(m, normals[v].xyz);
    out_positions[v] = vec4<f32>(p.xyz, 1.0);
    out_normals[v] = vec4<f32>(safe_normalize(n), 0.0);
}
