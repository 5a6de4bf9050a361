// gfx-oracle forward pass for the pygfx adapter (WGSL, WebGPU through wgpu-py).
//
// Mirrors oracle/pipeline.py as conformance/renderers/pyrender/shaders/mesh.{vert,frag}
// do for OpenGL: world position x = M p, clip = VP x with VP the scene's projection and
// view, converted to WebGPU's clip depth (0 <= z <= w) by the adapter; normals by the
// inverse transpose of the model matrix (computed in float64 by the adapter), normalized
// per vertex and again after interpolation. Gouraud and flat shading light in vs_main,
// per vertex; Phong shading in fs_main, per fragment. The fragment stage writes LINEAR
// radiance, unclamped, alpha 1 (so that the resolved alpha is the coverage mask), and
// the perspective-correct eye depth into a second (r32float) target.

struct Globals {
    view_proj: mat4x4f,  // WebGPU clip from world: C P V (C: z' = (w - z) / 2)
    view: mat4x4f,
    cam_pos: vec4f,
    ambient: vec4f,
    n_lights: u32,
    // ssaaK (the adapter renders K times larger and box-filters): the oracle snaps vertices
    // to 1 / 2^bits of an OUTPUT pixel (oracle.raster.snap, round half up, y up), lavapipe
    // to 1 / 256 of a large-image pixel. With snap = K / 2^bits > 0 the window position is
    // rounded here to the oracle's grid, which lavapipe's finer one keeps; 0: no rounding.
    snap: f32,
    viewport: vec2f,  // the target's size in pixels
};

// mode: 0 unlit, 1 vertex_color, 2 phong, 3 gouraud, 4 flat. kind: 0 point, 1 spot
// (axis = unit direction from the light to its target, cos_cutoff = cos(cutoff)),
// 2 directional (axis = the unit direction of travel).
struct Object {
    model: mat4x4f,
    normal_matrix: mat4x4f,
    color: vec4f,
    ka: vec4f,
    kd: vec4f,
    ks: vec4f,
    reflectivity: vec4f,
    bump_texel: vec4f,  // (1 / W, 1 / H) of the height image
    shininess: f32,
    mode: u32,
    specular_gate: u32,
    textured: u32,
    lod_bias: f32,
    ao: u32,  // 1: Material.ao (red channel) scales ka Ia
    detail: u32,  // 0 none, 1 normal map, 2 bump map (height in red)
    bump_scale: f32,
    env_kind: u32,  // Material.environment: 0 none, 1 cube, 2 latlong, 3 sphere
    env_linear: u32,  // cube: 1 bilinear, 0 nearest
    solid: u32,  // Material.solid: 0 none, 1 marble, 2 wood
    solid_scale: f32,
    solid_color0: vec4f,
    solid_color1: vec4f,
};

// Shadow maps (oracle.shadow, seed "Shadow mapping", step 2): light i casts a mapped
// shadow iff shadow_layer >= 0; shadow_vp is the oracle's light view-projection
// (oracle.lighting.light_matrix: NDC z +1 at near), the map an N x N region at the top
// left of layer shadow_layer of shadow_maps (rg32float: r the window depth from the
// light, cleared to 1, g the winning triangle's depth slope m per texel, cleared to 0),
// texel (x, y) with y up at row N - 1 - y.
struct Light {
    position: vec4f,
    intensity: vec4f,
    axis: vec4f,
    shadow_vp: mat4x4f,
    kind: u32,
    cos_cutoff: f32,
    shadow_layer: i32,
    shadow_size: i32,
    shadow_pcf: i32,
    bias_constant: f32,
    bias_slope: f32,
    pad0: f32,
};

@group(0) @binding(0) var<uniform> g: Globals;
@group(0) @binding(1) var<storage, read> lights: array<Light>;
@group(0) @binding(2) var shadow_maps: texture_2d_array<f32>;
// oracle.surface.PERLIN_PERMUTATION, twice (512 entries)
@group(0) @binding(3) var<storage, read> perm: array<i32>;
@group(1) @binding(0) var<uniform> obj: Object;
// Material.texture: rgba32float, the oracle's own mip levels, rows uploaded bottom first
// (uv (0, 0) is the image's bottom-left), the texture's filters and wrap mode; a 1 x 1
// texture when the mesh has none (sampled anyway: textureSampleBias needs uniform flow).
@group(1) @binding(1) var tex: texture_2d<f32>;
@group(1) @binding(2) var samp: sampler;
// Maps that are not filtered as Material.texture (oracle.texture.sample_bilinear, or the
// environment map's filter): level 0 only, rgba32float, rows bottom first, each with its
// own sampler (the map's wrap mode; latlong u repeat, v clamp-to-edge; sphere clamp).
// The cube map's six N x N faces are stacked in GL order in one 2-D texture (face f's row
// j, as stored, at texel row f N + j), filtered here with textureLoad, clamped to the
// edge inside each face: oracle.envmap.cube_lookup exactly (no seamless filtering).
@group(1) @binding(3) var ao_tex: texture_2d<f32>;
@group(1) @binding(4) var ao_samp: sampler;
@group(1) @binding(5) var detail_tex: texture_2d<f32>;
@group(1) @binding(6) var detail_samp: sampler;
@group(1) @binding(7) var env_tex: texture_2d<f32>;
@group(1) @binding(8) var env_samp: sampler;
@group(1) @binding(9) var cube_tex: texture_2d<f32>;

const MODE_UNLIT: u32 = 0u;
const MODE_VERTEX_COLOR: u32 = 1u;
const MODE_PHONG: u32 = 2u;
const MODE_GOURAUD: u32 = 3u;
const MODE_FLAT: u32 = 4u;

struct VertexIn {
    @location(0) position: vec3f,
    @location(1) normal: vec3f,
    @location(2) color: vec3f,
    @location(3) uv: vec2f,
    // flat shading: the face centroid in model space (homogeneous), on each of the face's
    // three unshared vertices
    @location(4) centroid: vec4f,
    // normal and bump maps: the face's world tangent T = dp/du and bitangent B = dp/dv
    // (oracle.surface.triangle_tangents), on the face's unshared vertices
    @location(5) tangent: vec3f,
    @location(6) bitangent: vec3f,
};

struct VertexOut {
    @builtin(position) position: vec4f,
    @location(0) world: vec3f,
    @location(1) eye_depth: f32,
    @location(2) normal: vec3f,
    @location(3) color: vec3f,
    @location(4) @interpolate(flat) flat_color: vec3f,
    @location(5) @interpolate(flat) flat_irradiance: vec3f,
    @location(6) uv: vec2f,
    @location(7) tangent: vec3f,
    @location(8) bitangent: vec3f,
};

struct FragmentOut {
    @location(0) color: vec4f,
    @location(1) eye_depth: f32,
};

// oracle.lighting.incident: l, the unit vector to the light, and e, the energy arriving:
// I / r^2 for point and spot lights (0 outside a spot's hard cone, dot(-l, axis) >=
// cos(cutoff)), I itself with l = -direction for a directional light.
struct Incident {
    l: vec3f,
    e: vec3f,
};

fn incident(i: u32, x: vec3f) -> Incident {
    let light = lights[i];
    if light.kind == 2u {
        return Incident(-light.axis.xyz, light.intensity.rgb);
    }
    let to_l = light.position.xyz - x;
    let r2 = dot(to_l, to_l);
    let l = to_l / sqrt(r2);
    var e = light.intensity.rgb / r2;
    if light.kind == 1u && !(dot(-l, light.axis.xyz) >= light.cos_cutoff) {
        e = vec3f(0.0);
    }
    return Incident(l, e);
}

// Seed "Blinn-Phong Reflection Model", summed over the lights:
// L = occlusion ka Ia + sum V (kd E max(0, n.l) + ks E max(0, n.h)^p), V = shadow_visibility,
// h = normalize(v + l),
// v = normalize(eye - x); no n.l gate on the specular term unless specular_gate is set
// (OpenGL fixed-function lighting's gate); 0^0 = 1 as NumPy's (WGSL's pow(0, 0) is
// undefined).
fn blinn_phong(x: vec3f, n: vec3f, kd: vec3f, occlusion: f32) -> vec3f {
    var radiance = occlusion * (obj.ka.rgb * g.ambient.rgb);
    let v = normalize(g.cam_pos.xyz - x);
    for (var i = 0u; i < g.n_lights; i++) {
        let inc = incident(i, x);
        let h = normalize(v + inc.l);
        let n_dot_l = dot(n, inc.l);
        let n_dot_h = max(0.0, dot(n, h));
        var s = 0.0;
        if obj.shininess == 0.0 {
            s = 1.0;
        } else if n_dot_h > 0.0 {
            s = pow(n_dot_h, obj.shininess);
        }
        if obj.specular_gate != 0u && !(n_dot_l > 0.0) {
            s = 0.0;
        }
        // oracle.pipeline: (diffuse + specular) times the visibility
        radiance += (kd * inc.e * max(0.0, n_dot_l) + obj.ks.rgb * inc.e * s) * shadow_visibility(i, x);
    }
    return radiance;
}

// oracle.shadow.shadow_map_visibility: the fraction of light i reaching x (1 = lit).
// Project x to the light's window (x_w = (x_ndc + 1) N / 2, y_w likewise, d = (1 - z_ndc)
// / 2); a point behind the light (w <= 0), outside [0, N)^2 or outside 0 <= d <= 1 is
// lit. Otherwise PCF over the k x k texels from floor(x_w - (k - 1) / 2), each index
// clamped to the map: a tap passes iff d <= map + bias, bias = constant + slope_factor *
// m (GL 4.6 eq. 14.13, m the tap's slope; the slope term only with a nonzero factor,
// oracle.shadow.depth_bias).
fn shadow_visibility(i: u32, x: vec3f) -> f32 {
    let light = lights[i];
    if light.shadow_layer < 0 {
        return 1.0;
    }
    let c = light.shadow_vp * vec4f(x, 1.0);
    if !(c.w > 0.0) {
        return 1.0;
    }
    let ndc = c.xyz / c.w;
    let n = light.shadow_size;
    let fn_ = f32(n);
    let xw = (ndc.x + 1.0) * 0.5 * fn_;
    let yw = (ndc.y + 1.0) * 0.5 * fn_;
    let d = (1.0 - ndc.z) * 0.5;
    if !(xw >= 0.0 && xw < fn_ && yw >= 0.0 && yw < fn_ && d >= 0.0 && d <= 1.0) {
        return 1.0;
    }
    let k = light.shadow_pcf;
    let half_k = 0.5 * f32(k - 1);
    let i0 = i32(floor(xw - half_k));
    let j0 = i32(floor(yw - half_k));
    var lit = 0.0;
    for (var dj = 0; dj < k; dj++) {
        for (var di = 0; di < k; di++) {
            let ti = clamp(i0 + di, 0, n - 1);
            let tj = clamp(j0 + dj, 0, n - 1);
            let texel = textureLoad(shadow_maps, vec2i(ti, n - 1 - tj), light.shadow_layer, 0).rg;
            var b = light.bias_constant;
            if light.bias_slope != 0.0 {
                b += light.bias_slope * texel.g;
            }
            if d <= texel.r + b {
                lit += 1.0;
            }
        }
    }
    return lit / f32(k * k);
}

// sum E max(0, n.l): flat shading with a texture lights the face once at its centroid
// and multiplies k_d by the texture per fragment (oracle.pipeline._shade_mesh).
fn diffuse_irradiance(x: vec3f, n: vec3f) -> vec3f {
    var irradiance = vec3f(0.0);
    for (var i = 0u; i < g.n_lights; i++) {
        let inc = incident(i, x);
        irradiance += inc.e * max(0.0, dot(n, inc.l)) * shadow_visibility(i, x);
    }
    return irradiance;
}

// oracle.surface.tangent_frame: T Gram-Schmidt against N, B = w (N x T) with the sign w
// of (N x T) . b.
fn tangent_frame(n: vec3f, t: vec3f, b: vec3f) -> mat3x3f {
    let tt = normalize(t - dot(n, t) * n);
    var bb = cross(n, tt);
    if dot(bb, b) < 0.0 {
        bb = -bb;
    }
    return mat3x3f(tt, bb, n);
}

// oracle.pipeline.detail_normal: a normal map (rgb -> 2 rgb - 1, normalized) or a bump
// map (dp/du = c (h(u + 1/W) - h(u)), one texel forward, bilinear samples).
fn detail_normal(n: vec3f, uv: vec2f, t: vec3f, b: vec3f) -> vec3f {
    let tbn = tangent_frame(n, t, b);
    var local: vec3f;
    if obj.detail == 1u {
        local = normalize(2.0 * textureSampleLevel(detail_tex, detail_samp, uv, 0.0).rgb - 1.0);
    } else {
        let h0 = textureSampleLevel(detail_tex, detail_samp, uv, 0.0).r;
        let hu = textureSampleLevel(detail_tex, detail_samp, uv + vec2f(obj.bump_texel.x, 0.0), 0.0).r;
        let hv = textureSampleLevel(detail_tex, detail_samp, uv + vec2f(0.0, obj.bump_texel.y), 0.0).r;
        local = vec3f(-obj.bump_scale * (hu - h0), -obj.bump_scale * (hv - h0), 1.0);
    }
    return normalize(tbn * local);
}

// oracle.envmap.cube_face_index: GL 4.6 Table 8.19, ties to z, then y, then x. r is float32
// here and float64 in the oracle; components within CUBE_TIE (relative) count as tied and
// take the oracle's tie order (as the pyrender adapter's mesh.frag does).
const CUBE_TIE: f32 = 4e-6;

fn at_least(p: f32, q: f32) -> bool {
    return p >= q * (1.0 - CUBE_TIE);
}

fn cube_coords(r: vec3f) -> vec3f {
    let a = abs(r);
    var sc: f32;
    var tc: f32;
    var ma: f32;
    var face: f32;
    if at_least(a.z, a.y) && at_least(a.z, a.x) {
        ma = r.z;
        face = select(4.0, 5.0, ma < 0.0);
        sc = select(r.x, -r.x, ma < 0.0);
        tc = -r.y;
    } else if at_least(a.y, a.x) {
        ma = r.y;
        face = select(2.0, 3.0, ma < 0.0);
        sc = r.x;
        tc = select(r.z, -r.z, ma < 0.0);
    } else {
        ma = r.x;
        face = select(0.0, 1.0, ma < 0.0);
        sc = select(-r.z, r.z, ma < 0.0);
        tc = -r.y;
    }
    let am = abs(ma);
    return vec3f(clamp(0.5 * (sc / am + 1.0), 0.0, 1.0), clamp(0.5 * (tc / am + 1.0), 0.0, 1.0), face);
}

fn cube_texel(i: vec2i, row0: i32) -> vec3f {
    return textureLoad(cube_tex, vec2i(i.x, row0 + i.y), 0).rgb;
}

// oracle.envmap's fetch on one face, clamp-to-edge (GL 4.6 8.14.2).
fn cube_fetch(stf: vec3f) -> vec3f {
    let n = i32(textureDimensions(cube_tex).x);
    let row0 = i32(stf.z) * n;
    let uv = stf.xy * f32(n);
    if obj.env_linear == 0u {
        return cube_texel(clamp(vec2i(floor(uv)), vec2i(0), vec2i(n - 1)), row0);
    }
    let f0 = floor(uv - 0.5);
    let ab = uv - 0.5 - f0;
    let i0 = clamp(vec2i(f0), vec2i(0), vec2i(n - 1));
    let i1 = clamp(vec2i(f0) + 1, vec2i(0), vec2i(n - 1));
    return (1.0 - ab.x) * (1.0 - ab.y) * cube_texel(i0, row0) + ab.x * (1.0 - ab.y) * cube_texel(vec2i(i1.x, i0.y), row0)
         + (1.0 - ab.x) * ab.y * cube_texel(vec2i(i0.x, i1.y), row0) + ab.x * ab.y * cube_texel(i1, row0);
}

const PI: f32 = 3.14159265358979323846;

// oracle.surface.perlin_noise: Perlin's improved noise (SIGGRAPH 2002), operation by
// operation, in float32.
fn fade(t: f32) -> f32 {
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0);
}

fn grad(hsh: i32, x: f32, y: f32, z: f32) -> f32 {
    let h = hsh & 15;
    let u = select(y, x, h < 8);
    let v = select(select(z, x, h == 12 || h == 14), y, h < 4);
    return select(-u, u, (h & 1) == 0) + select(-v, v, (h & 2) == 0);
}

fn perlin_noise(q: vec3f) -> f32 {
    let fl = floor(q);
    let ci = vec3i(fl) & vec3i(255);
    let f = q - fl;
    let u = fade(f.x);
    let v = fade(f.y);
    let w = fade(f.z);
    let a = perm[ci.x] + ci.y;
    let aa = perm[a] + ci.z;
    let ab = perm[a + 1] + ci.z;
    let b = perm[ci.x + 1] + ci.y;
    let ba = perm[b] + ci.z;
    let bb = perm[b + 1] + ci.z;
    let x = f.x;
    let y = f.y;
    let z = f.z;
    return mix(mix(mix(grad(perm[aa], x, y, z), grad(perm[ba], x - 1.0, y, z), u),
                   mix(grad(perm[ab], x, y - 1.0, z), grad(perm[bb], x - 1.0, y - 1.0, z), u), v),
               mix(mix(grad(perm[aa + 1], x, y, z - 1.0), grad(perm[ba + 1], x - 1.0, y, z - 1.0), u),
                   mix(grad(perm[ab + 1], x, y - 1.0, z - 1.0), grad(perm[bb + 1], x - 1.0, y - 1.0, z - 1.0), u),
                   v),
               w);
}

// oracle.pipeline's solid_kd: marble (1 + sin(4 x + 4 turbulence(p))) / 2 with 4 octaves,
// or wood frac(8 sqrt(x^2 + z^2) + 0.5 noise(p)), at p = x solid_scale, blending the two
// solid colors; it multiplies k_d.
fn solid_kd(x: vec3f) -> vec3f {
    let q = x * obj.solid_scale;
    var t: f32;
    if obj.solid == 1u {
        var turb = 0.0;
        var scale = 1.0;
        for (var i = 0; i < 4; i++) {
            turb += abs(perlin_noise(q * scale)) / scale;
            scale *= 2.0;
        }
        t = 0.5 * (1.0 + sin(4.0 * q.x + 4.0 * turb));
    } else {
        let r = 8.0 * length(q.xz) + 0.5 * perlin_noise(q);
        t = r - floor(r);
    }
    return obj.solid_color0.rgb + t * (obj.solid_color1.rgb - obj.solid_color0.rgb);
}

// oracle.pipeline.reflection: reflectivity * env(reflect(-v, n)).
fn reflection(x: vec3f, n: vec3f) -> vec3f {
    let v = normalize(g.cam_pos.xyz - x);
    let r = reflect(-v, n);
    var e: vec3f;
    if obj.env_kind == 1u {
        e = cube_fetch(cube_coords(r));
    } else if obj.env_kind == 2u {
        // oracle.envmap.latlong_uv: phi = atan2(x, -z), theta = atan2(|xz|, y)
        let phi = atan2(r.x, 0.0 - r.z);
        let theta = atan2(length(r.xz), r.y);
        e = textureSampleLevel(env_tex, env_samp, vec2f(0.5 + phi / (2.0 * PI), 1.0 - theta / PI), 0.0).rgb;
    } else {
        // oracle.envmap.sphere_map_uv on the eye-space r (GL 2.1 2.11.4)
        let view3 = mat3x3f(g.view[0].xyz, g.view[1].xyz, g.view[2].xyz);
        let re = normalize(view3 * r);
        let m = 2.0 * sqrt(re.x * re.x + re.y * re.y + (re.z + 1.0) * (re.z + 1.0));
        e = textureSampleLevel(env_tex, env_samp, vec2f(re.x / m + 0.5, re.y / m + 0.5), 0.0).rgb;
    }
    return obj.reflectivity.rgb * e;
}

@vertex
fn vs_main(in: VertexIn) -> VertexOut {
    var out: VertexOut;
    let wp = obj.model * vec4f(in.position, 1.0);
    out.position = g.view_proj * wp;
    if g.snap > 0.0 && out.position.w > 0.0 {
        // WebGPU's NDC y is up, so this is the oracle's y-up window position
        var win = (out.position.xy / out.position.w + 1.0) * 0.5 * g.viewport;
        win = floor(win / g.snap + 0.5) * g.snap;
        out.position = vec4f((win / (0.5 * g.viewport) - 1.0) * out.position.w, out.position.zw);
    }
    out.world = wp.xyz / wp.w;
    let eye = g.view * wp;
    out.eye_depth = -eye.z / eye.w;  // Frame.depth: linear eye depth along -z
    let n = normalize((obj.normal_matrix * vec4f(in.normal, 0.0)).xyz);
    out.normal = n;
    out.uv = in.uv;
    out.tangent = in.tangent;
    out.bitangent = in.bitangent;
    out.color = vec3f(0.0);
    out.flat_color = vec3f(0.0);
    out.flat_irradiance = vec3f(0.0);
    if obj.mode == MODE_VERTEX_COLOR {
        out.color = in.color;
    } else if obj.mode == MODE_GOURAUD {
        out.color = blinn_phong(out.world, n, obj.kd.rgb, 1.0);
    } else if obj.mode == MODE_FLAT {
        let c = obj.model * in.centroid;
        let x = c.xyz / c.w;
        if obj.textured != 0u {
            out.flat_color = blinn_phong(x, n, vec3f(0.0), 1.0);
            out.flat_irradiance = diffuse_irradiance(x, n);
        } else {
            out.flat_color = blinn_phong(x, n, obj.kd.rgb, 1.0);
        }
    }
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> FragmentOut {
    // implicit derivatives of uv (WebGPU 16.7.12 textureSampleBias), uniform control flow
    let t = textureSampleBias(tex, samp, in.uv, obj.lod_bias).rgb;
    var texel = vec3f(1.0);
    if obj.textured != 0u {
        texel = t;
    }
    var c: vec3f;
    if obj.mode == MODE_UNLIT {
        c = obj.color.rgb * texel;
        if obj.env_kind != 0u {
            c += reflection(in.world, normalize(in.normal));
        }
    } else if obj.mode == MODE_VERTEX_COLOR || obj.mode == MODE_GOURAUD {
        c = in.color;
    } else if obj.mode == MODE_FLAT {
        if obj.textured != 0u {
            c = in.flat_color + (obj.kd.rgb * texel) * in.flat_irradiance;
        } else {
            c = in.flat_color;
        }
    } else {
        var n = normalize(in.normal);
        if obj.detail != 0u {
            n = detail_normal(n, in.uv, in.tangent, in.bitangent);
        }
        var kd = obj.kd.rgb * texel;
        if obj.solid != 0u {
            kd = kd * solid_kd(in.world);  // as the oracle: k_d (times the texture) times the solid
        }
        var occlusion = 1.0;
        if obj.ao != 0u {
            occlusion = textureSampleLevel(ao_tex, ao_samp, in.uv, 0.0).r;
        }
        c = blinn_phong(in.world, n, kd, occlusion);
        if obj.env_kind != 0u {
            c += reflection(in.world, n);
        }
    }
    var out: FragmentOut;
    out.color = vec4f(c, 1.0);
    out.eye_depth = in.eye_depth;
    return out;
}
