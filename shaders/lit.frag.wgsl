// Lit material: the glTF base colour (factor × texture) under one directional light with
// Lambert diffuse and a constant ambient term.

@group(2) @binding(0) var<uniform> material: Material;
@group(2) @binding(1) var base_texture: texture_2d<f32>;
@group(2) @binding(2) var base_sampler: sampler;

@fragment
fn fs_lit(f: FsIn) -> @location(0) vec4<f32> {
    let base = material.base_color * textureSample(base_texture, base_sampler, f.uv);
    let n = normalize(f.normal);
    let l = -normalize(material.light.xyz);
    let diffuse = max(dot(n, l), 0.0);
    return vec4<f32>(base.rgb * (material.light.w + diffuse), base.a);
}
