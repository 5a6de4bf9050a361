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
    pad0: u32,
    pad1: u32,
    pad2: u32,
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
    shininess: f32,
    mode: u32,
    specular_gate: u32,
    textured: u32,
    lod_bias: f32,
    pad0: f32,
    pad1: f32,
    pad2: f32,
};

struct Light {
    position: vec4f,
    intensity: vec4f,
    axis: vec4f,
    kind: u32,
    cos_cutoff: f32,
    pad0: f32,
    pad1: f32,
};

@group(0) @binding(0) var<uniform> g: Globals;
@group(0) @binding(1) var<storage, read> lights: array<Light>;
@group(1) @binding(0) var<uniform> obj: Object;
// Material.texture: rgba32float, the oracle's own mip levels, rows uploaded bottom first
// (uv (0, 0) is the image's bottom-left), the texture's filters and wrap mode; a 1 x 1
// texture when the mesh has none (sampled anyway: textureSampleBias needs uniform flow).
@group(1) @binding(1) var tex: texture_2d<f32>;
@group(1) @binding(2) var samp: sampler;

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
// L = ka Ia + sum (kd E max(0, n.l) + ks E max(0, n.h)^p), h = normalize(v + l),
// v = normalize(eye - x); no n.l gate on the specular term unless specular_gate is set
// (OpenGL fixed-function lighting's gate); 0^0 = 1 as NumPy's (WGSL's pow(0, 0) is
// undefined).
fn blinn_phong(x: vec3f, n: vec3f, kd: vec3f) -> vec3f {
    var radiance = obj.ka.rgb * g.ambient.rgb;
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
        radiance += kd * inc.e * max(0.0, n_dot_l) + obj.ks.rgb * inc.e * s;
    }
    return radiance;
}

// sum E max(0, n.l): flat shading with a texture lights the face once at its centroid
// and multiplies k_d by the texture per fragment (oracle.pipeline._shade_mesh).
fn diffuse_irradiance(x: vec3f, n: vec3f) -> vec3f {
    var irradiance = vec3f(0.0);
    for (var i = 0u; i < g.n_lights; i++) {
        let inc = incident(i, x);
        irradiance += inc.e * max(0.0, dot(n, inc.l));
    }
    return irradiance;
}

@vertex
fn vs_main(in: VertexIn) -> VertexOut {
    var out: VertexOut;
    let wp = obj.model * vec4f(in.position, 1.0);
    out.position = g.view_proj * wp;
    out.world = wp.xyz / wp.w;
    let eye = g.view * wp;
    out.eye_depth = -eye.z / eye.w;  // Frame.depth: linear eye depth along -z
    let n = normalize((obj.normal_matrix * vec4f(in.normal, 0.0)).xyz);
    out.normal = n;
    out.uv = in.uv;
    out.color = vec3f(0.0);
    out.flat_color = vec3f(0.0);
    out.flat_irradiance = vec3f(0.0);
    if obj.mode == MODE_VERTEX_COLOR {
        out.color = in.color;
    } else if obj.mode == MODE_GOURAUD {
        out.color = blinn_phong(out.world, n, obj.kd.rgb);
    } else if obj.mode == MODE_FLAT {
        let c = obj.model * in.centroid;
        let x = c.xyz / c.w;
        if obj.textured != 0u {
            out.flat_color = blinn_phong(x, n, vec3f(0.0));
            out.flat_irradiance = diffuse_irradiance(x, n);
        } else {
            out.flat_color = blinn_phong(x, n, obj.kd.rgb);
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
    } else if obj.mode == MODE_VERTEX_COLOR || obj.mode == MODE_GOURAUD {
        c = in.color;
    } else if obj.mode == MODE_FLAT {
        if obj.textured != 0u {
            c = in.flat_color + (obj.kd.rgb * texel) * in.flat_irradiance;
        } else {
            c = in.flat_color;
        }
    } else {
        c = blinn_phong(in.world, normalize(in.normal), obj.kd.rgb * texel);
    }
    var out: FragmentOut;
    out.color = vec4f(c, 1.0);
    out.eye_depth = in.eye_depth;
    return out;
}
