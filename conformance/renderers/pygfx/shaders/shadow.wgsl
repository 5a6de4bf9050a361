// gfx-oracle shadow pass for the pygfx adapter (oracle.shadow.depth_map, seed "Shadow
// mapping", step 1): the scene's world-space triangles through the light's matrix
// (CLIP_DEPTH times oracle.lighting.light_matrix, so the depth test sees the oracle's
// window depth (1 - z_ndc) / 2), single-sample, no culling, depth test less, into an
// rg32float target: r the window depth, g the triangle's depth slope
// m = |(dz/dx_w, dz/dy_w)| in depth units per texel (GL 4.6 14.6.5), cleared to (1, 0).

@group(0) @binding(0) var<uniform> light_clip: mat4x4f;

@vertex
fn vs_shadow(@location(0) world: vec3f) -> @builtin(position) vec4f {
    return light_clip * vec4f(world, 1.0);
}

@fragment
fn fs_shadow(@builtin(position) p: vec4f) -> @location(0) vec4f {
    let z = p.z;
    return vec4f(z, length(vec2f(dpdxFine(z), dpdyFine(z))), 0.0, 0.0);
}
