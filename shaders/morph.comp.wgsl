// Morph targets as a compute stage: every target's deltas live in one storage buffer, looked
// up by vertex index (one invocation per vertex, `global_invocation_id.x`); only the targets
// with a non-zero weight are listed, so any number of targets costs only the active ones.

struct Params {
    vertex_count: u32,
    active_count: u32,
    _pad0: u32,
    _pad1: u32,
}

@group(0) @binding(0) var<uniform> params: Params;
@group(0) @binding(1) var<storage, read> active_morphs: array<ActiveMorph>;
// Position deltas, target-major: [target · vertex_count + vertex].
@group(0) @binding(2) var<storage, read> position_deltas: array<vec4<f32>>;
// Normal deltas, same layout (zero where a target has none).
@group(0) @binding(3) var<storage, read> normal_deltas: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(5) var<storage, read> normals: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> out_positions: array<vec4<f32>>;
@group(0) @binding(7) var<storage, read_write> out_normals: array<vec4<f32>>;

@compute @workgroup_size(64)
fn morph(@builtin(global_invocation_id) id: vec3<u32>) {
    let v = id.x;
    if (v >= params.vertex_count) {
        return;
    }
    var p = positions[v].xyz;
    var n = normals[v].xyz;
    for (var k = 0u; k < params.active_count; k += 1u) {
        let a = active_morphs[k];
        let at = a.target_index * params.vertex_count + v;
        p += position_deltas[at].xyz * a.weight;
        n += normal_deltas[at].xyz * a.weight;
    }
    out_positions[v] = vec4<f32>(p, 1.0);
    out_normals[v] = vec4<f32>(safe_normalize(n), 0.0);
}
