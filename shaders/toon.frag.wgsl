// Team Fortress 2-style illustrative shading: half-Lambert diffuse looked up in a warp ramp,
// a view-dependent rim light masked to up-facing surfaces, on the glTF base colour. Outlines come from skinned.vert.wgsl's `vs_outline` with
// `fs_outline` here.

@group(0) @binding(0) var<uniform> camera: Camera;
@group(2) @binding(0) var<uniform> material: Material;
@group(2) @binding(1) var base_texture: texture_2d<f32>;
@group(2) @binding(2) var base_sampler: sampler;
// A 1-D ramp (any height; row 0.5 is read) from dark to lit.
@group(2) @binding(3) var warp_texture: texture_2d<f32>;

@fragment
fn fs_toon(f: FsIn) -> @location(0) vec4<f32> {
    let base = material.base_color * textureSample(base_texture, base_sampler, f.uv);
    let n = normalize(f.normal);
    let l = -normalize(material.light.xyz);
    let half_lambert = clamp(0.5 * dot(n, l) + 0.5, 0.0, 1.0);
    let warp = textureSample(warp_texture, base_sampler, vec2<f32>(half_lambert, 0.5)).rgb;
    let v = normalize(camera.eye.xyz - f.world);
    let fresnel = pow(1.0 - clamp(dot(n, v), 0.0, 1.0), max(material.rim.y, 1.0));
    let rim = material.rim.x * fresnel * max(n.y, 0.0);
    return vec4<f32>(base.rgb * (material.light.w + warp) + vec3<f32>(rim), base.a);
}

@fragment
fn fs_outline(f: FsIn) -> @location(0) vec4<f32> {
    let base = material.base_color * textureSample(base_texture, base_sampler, f.uv);
    return vec4<f32>(base.rgb * (1.0 - clamp(material.rim.z, 0.0, 1.0)), 1.0);
}
