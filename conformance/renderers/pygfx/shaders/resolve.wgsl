// gfx-oracle resolve pass for the pygfx adapter: one full-screen triangle reading the
// forward pass's N-sample targets texel by texel (textureLoad, no filtering), as
// oracle.pipeline.render resolves: color and coverage (alpha) are the mean of the N
// samples; depth is the nearest sample's (the smallest window depth, the first of
// equals) with that sample's eye depth. N = 1 reads single-sample textures.
// The adapter substitutes N, COLOR_T ("texture_2d<f32>" or
// "texture_multisampled_2d<f32>") and DEPTH_T ("texture_depth_2d" or
// "texture_depth_multisampled_2d").

@group(0) @binding(0) var color_in: COLOR_T;
@group(0) @binding(1) var eye_in: COLOR_T;
@group(0) @binding(2) var depth_in: DEPTH_T;

struct ResolveOut {
    @location(0) color: vec4f,  // rgb, coverage
    @location(1) depth: vec4f,  // eye depth, window depth of the nearest sample
};

@vertex
fn vs_resolve(@builtin(vertex_index) i: u32) -> @builtin(position) vec4f {
    let x = select(-1.0, 3.0, i == 1u);
    let y = select(-1.0, 3.0, i == 2u);
    return vec4f(x, y, 0.0, 1.0);
}

@fragment
fn fs_resolve(@builtin(position) p: vec4f) -> ResolveOut {
    let c = vec2i(p.xy);
    var sum = vec4f(0.0);
    var best = 2.0;
    var eye = 0.0;
    for (var s = 0; s < N; s++) {
        sum += textureLoad(color_in, c, s);
        let d = textureLoad(depth_in, c, s);
        if d < best {
            best = d;
            eye = textureLoad(eye_in, c, s).r;
        }
    }
    var out: ResolveOut;
    out.color = sum / f32(N);
    out.depth = vec4f(eye, best, 0.0, 0.0);
    return out;
}
