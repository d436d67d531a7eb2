// Flat, unlit colour: silhouettes for comparing renders (the browser-vs-server test).

struct Flat {
    color: vec4<f32>,
}

@group(2) @binding(0) var<uniform> flat_color: Flat;

@fragment
fn fs_flat() -> @location(0) vec4<f32> {
    return flat_color.color;
}
