#version 330 core
// gfx-oracle vertex stage for pyrender (replaces pyrender's PBR mesh.vert).
//
// Mirrors oracle/pipeline.py: world position x = M p (homogeneous divide kept),
// normals carried by the inverse transpose of the model matrix and normalized per
// vertex, then interpolated perspective-correctly (GL's default "smooth").
// Gouraud and flat shading light here, per vertex; Phong lights in mesh.frag.
//
// pyrender's loader rewrites "#ifdef NAME" lines (nothing may follow NAME) and
// replaces every occurrence of its define names (the *_LOC names, the light-count
// names) in the text, so identifiers below never contain them.

layout(location = 0) in vec3 position;
#ifdef NORMAL_LOC
layout(location = NORMAL_LOC) in vec3 normal;
#endif
#ifdef TANGENT_LOC
// Flat shading: the face centroid in model space (homogeneous), repeated on the three
// unshared vertices of the face. Normal and bump maps: the face's tangent T = dp/du in
// world space (xyz; w = 1), with its bitangent B = dp/dv in color_0 (oracle.surface.
// triangle_tangents from world positions and uvs), on unshared vertices.
layout(location = TANGENT_LOC) in vec4 tangent;
#endif
#ifdef TEXCOORD_0_LOC
layout(location = TEXCOORD_0_LOC) in vec2 texcoord_0;
#endif
#ifdef COLOR_0_LOC
layout(location = COLOR_0_LOC) in vec4 color_0;
#endif
layout(location = INST_M_LOC) in mat4 inst_m;

// Set by pyrender: model pose, view, projection (mirrored in y by the adapter so that
// framebuffer memory row 0 is the image's top row; see Y_FLIP in gl_renderer.py).
uniform mat4 M;
uniform mat4 V;
uniform mat4 P;

// ssaaK (the adapter renders K times larger and box-filters): the oracle snaps vertices to
// 1 / 2^bits of an OUTPUT pixel (oracle.raster.snap, round half up, y up from the bottom),
// llvmpipe to 1 / 256 of a large-image pixel. With oracle_snap = K / 2^bits > 0 the window
// position is rounded here to the oracle's grid (in the oracle's y, the framebuffer being
// mirrored), and llvmpipe's finer grid keeps it; 0: no rounding (point, msaa4).
uniform float oracle_snap;
uniform vec2 oracle_viewport;  // the framebuffer's size in pixels

out vec3 v_world;
out float v_eye_depth;
out vec3 v_normal;
out vec3 v_color;
flat out vec3 v_flat_color;
flat out vec3 v_flat_irradiance;
out vec2 v_texcoord;  // Mesh.uvs, interpolated perspective-correctly
out vec3 v_tangent;  // detail normals: the face's world T (constant per face)
out vec3 v_bitangent;  // and its world B

// BEGIN SHARED BLINN-PHONG (keep byte-identical in mesh.vert and mesh.frag)
struct PointLight {
    vec3 color;
    float intensity;
    vec3 position;
};

uniform PointLight point_lights[MAX_POINT_LIGHTS];
uniform int n_point_lights;
uniform vec3 ambient_light;
uniform vec3 cam_pos;

// Every oracle light travels as a pyrender point light (color = I, intensity 1;
// position: a point or spot light's), completed by these per-light uniforms:
// kind 0 point, 1 spot (axis = unit direction from the light to its target,
// cos_cutoff = cos(cutoff)), 2 directional (axis = the unit direction of travel).
uniform int oracle_light_kind[MAX_POINT_LIGHTS];
uniform vec3 oracle_light_axis[MAX_POINT_LIGHTS];
uniform float oracle_light_cos[MAX_POINT_LIGHTS];

// Set by the adapter (PyrenderRenderer), checked to exist before each draw.
uniform int oracle_mode;  // 0 unlit, 1 vertex_color, 2 phong, 3 gouraud, 4 flat
uniform vec3 oracle_color;
uniform vec3 oracle_ka;
uniform vec3 oracle_kd;
uniform vec3 oracle_ks;
uniform float oracle_shininess;
uniform int oracle_specular_gate;
uniform int oracle_textured;  // 1: Material.texture is bound to oracle_texture

// Shadow maps (oracle.shadow, seed "Shadow mapping", step 2). Light i casts a mapped
// shadow iff oracle_shadow_index[i] = s >= 0; slot s has the light's GL view-projection
// (clip w > 0 in front of the light, window depth d = (z_ndc + 1) / 2 as glDepthRange(0, 1),
// the oracle's (1 - z_ndc) / 2 in its mirrored z), an N x N map at rows row0 .. row0 + N - 1
// of oracle_shadow_maps (RG32F: r the depth image from the light, cleared to 1, g the
// winning triangle's depth slope m in depth units per texel, cleared to 0), the bias
// (constant, slope factor) and the PCF kernel k. Texel (x, y) is centred at (x + 0.5, y + 0.5),
// y up (the shadow pass is not mirrored).
const int SHADOW_SLOTS = 8;
uniform int oracle_shadow_index[MAX_POINT_LIGHTS];
uniform mat4 oracle_shadow_vp[SHADOW_SLOTS];
uniform int oracle_shadow_row0[SHADOW_SLOTS];
uniform int oracle_shadow_size[SHADOW_SLOTS];
uniform int oracle_shadow_pcf[SHADOW_SLOTS];
uniform vec2 oracle_shadow_bias[SHADOW_SLOTS];
uniform sampler2D oracle_shadow_maps;

const int MODE_UNLIT = 0;
const int MODE_VERTEX_COLOR = 1;
const int MODE_PHONG = 2;
const int MODE_GOURAUD = 3;
const int MODE_FLAT = 4;

const int LIGHT_POINT = 0;
const int LIGHT_SPOT = 1;
const int LIGHT_DIRECTIONAL = 2;

// oracle.lighting.incident: l, the unit vector to the light, and E, the energy
// arriving: I / r^2 for point and spot lights (0 outside a spot's hard cone,
// dot(-l, axis) >= cos(cutoff)), I itself with l = -direction for a directional light.
void incident(int i, vec3 x, out vec3 l, out vec3 e)
{
    vec3 intensity = point_lights[i].color * point_lights[i].intensity;
    if (oracle_light_kind[i] == LIGHT_DIRECTIONAL) {
        l = -oracle_light_axis[i];
        e = intensity;
        return;
    }
    vec3 to_l = point_lights[i].position - x;
    float r2 = dot(to_l, to_l);
    l = to_l / sqrt(r2);
    e = intensity / r2;
    if (oracle_light_kind[i] == LIGHT_SPOT && !(dot(-l, oracle_light_axis[i]) >= oracle_light_cos[i])) {
        e = vec3(0.0);
    }
}

// oracle.shadow.shadow_map_visibility: the fraction of light i reaching x (1 = lit).
// Project x to the light's window (x_w = (x_ndc + 1) N / 2, y_w likewise); a point behind
// the light (w <= 0), outside [0, N)^2 or outside 0 <= d <= 1 is lit. Otherwise PCF over the
// k x k texels from floor(x_w - (k - 1) / 2), each index clamped to the map: a tap passes iff
// d <= map + bias, bias = constant + slope_factor * m (GL 4.6 eq. 14.13, m the tap's
// slope; the slope term only with a nonzero factor, oracle.shadow.depth_bias).
float shadow_visibility(int i, vec3 x)
{
    int s = oracle_shadow_index[i];
    if (s < 0) {
        return 1.0;
    }
    vec4 c = oracle_shadow_vp[s] * vec4(x, 1.0);
    if (!(c.w > 0.0)) {
        return 1.0;
    }
    vec3 ndc = c.xyz / c.w;
    int n = oracle_shadow_size[s];
    float fn = float(n);
    float xw = (ndc.x + 1.0) * 0.5 * fn;
    float yw = (ndc.y + 1.0) * 0.5 * fn;
    float d = (ndc.z + 1.0) * 0.5;
    if (!(xw >= 0.0 && xw < fn && yw >= 0.0 && yw < fn && d >= 0.0 && d <= 1.0)) {
        return 1.0;
    }
    int k = oracle_shadow_pcf[s];
    float half_k = 0.5 * float(k - 1);
    int i0 = int(floor(xw - half_k));
    int j0 = int(floor(yw - half_k));
    vec2 bias = oracle_shadow_bias[s];
    float lit = 0.0;
    for (int dj = 0; dj < k; dj++) {
        for (int di = 0; di < k; di++) {
            ivec2 t = ivec2(clamp(i0 + di, 0, n - 1), clamp(j0 + dj, 0, n - 1) + oracle_shadow_row0[s]);
            vec2 texel = texelFetch(oracle_shadow_maps, t, 0).rg;
            float b = (bias.y != 0.0) ? bias.x + bias.y * texel.g : bias.x;
            if (d <= texel.r + b) {
                lit += 1.0;
            }
        }
    }
    return lit / float(k * k);
}

// Seed "Blinn-Phong Reflection Model", summed over the lights:
// L = occlusion ka Ia + sum V (kd E max(0, n.l) + ks E max(0, n.h)^p), E = incident(),
// V = shadow_visibility(),
// with kd passed in: oracle_kd, or oracle_kd times the texture color (seed: the
// texture is the diffuse coefficient k_d); occlusion the AO map's value (or 1);
// h = normalize(v + l), v = normalize(eye - x). No n.l gate on the specular term
// unless oracle_specular_gate is set (OpenGL fixed-function lighting's gate).
vec3 blinn_phong(vec3 x, vec3 n, vec3 kd, float occlusion)
{
    vec3 radiance = occlusion * (oracle_ka * ambient_light);
    vec3 v = normalize(cam_pos - x);
    for (int i = 0; i < n_point_lights; i++) {
        vec3 l;
        vec3 e;
        incident(i, x, l, e);
        vec3 h = normalize(v + l);
        float n_dot_l = dot(n, l);
        float n_dot_h = max(0.0, dot(n, h));
        // GLSL leaves pow(0, y) undefined for y <= 0; NumPy's 0 ** 0 is 1.
        float s = (oracle_shininess == 0.0) ? 1.0
                : ((n_dot_h > 0.0) ? pow(n_dot_h, oracle_shininess) : 0.0);
        if (oracle_specular_gate != 0 && !(n_dot_l > 0.0)) {
            s = 0.0;
        }
        // oracle.pipeline._shade_blinn_phong: (diffuse + specular) times the visibility
        radiance += (kd * e * max(0.0, n_dot_l) + oracle_ks * e * s) * shadow_visibility(i, x);
    }
    return radiance;
}

// The diffuse term per unit k_d, sum E max(0, n.l): flat shading with a texture
// lights the face once at its centroid and multiplies k_d by the texture per fragment.
vec3 diffuse_irradiance(vec3 x, vec3 n)
{
    vec3 irradiance = vec3(0.0);
    for (int i = 0; i < n_point_lights; i++) {
        vec3 l;
        vec3 e;
        incident(i, x, l, e);
        irradiance += (e * max(0.0, dot(n, l))) * shadow_visibility(i, x);
    }
    return irradiance;
}
// END SHARED BLINN-PHONG

void main()
{
    mat4 model = M * inst_m;
    vec4 wp = model * vec4(position, 1.0);
    gl_Position = P * V * wp;
    if (oracle_snap > 0.0 && gl_Position.w > 0.0) {
        vec2 win = (gl_Position.xy / gl_Position.w + 1.0) * 0.5 * oracle_viewport;
        win.y = oracle_viewport.y - win.y;
        win = floor(win / oracle_snap + 0.5) * oracle_snap;
        win.y = oracle_viewport.y - win.y;
        gl_Position.xy = (win / (0.5 * oracle_viewport) - 1.0) * gl_Position.w;
    }
    v_world = wp.xyz / wp.w;
    vec4 eye = V * wp;
    v_eye_depth = -eye.z / eye.w;  // Frame.depth: linear eye depth along -z

    mat3 normal_matrix = transpose(inverse(mat3(model)));
#ifdef NORMAL_LOC
    vec3 n = normalize(normal_matrix * normal);
#else
    vec3 n = vec3(0.0, 0.0, 1.0);
#endif
    v_normal = n;
    v_color = vec3(0.0);
    v_flat_color = vec3(0.0);
    v_flat_irradiance = vec3(0.0);
    v_tangent = vec3(0.0);
    v_bitangent = vec3(0.0);
#ifdef TANGENT_LOC
    v_tangent = tangent.xyz;
#endif
#ifdef COLOR_0_LOC
    v_bitangent = color_0.xyz;
#endif
#ifdef TEXCOORD_0_LOC
    v_texcoord = texcoord_0;
#else
    v_texcoord = vec2(0.0);
#endif

    if (oracle_mode == MODE_VERTEX_COLOR) {
#ifdef COLOR_0_LOC
        v_color = color_0.rgb;
#endif
    } else if (oracle_mode == MODE_GOURAUD) {
        v_color = blinn_phong(v_world, n, oracle_kd, 1.0);
    } else if (oracle_mode == MODE_FLAT) {
#ifdef TANGENT_LOC
        vec4 c = model * tangent;
        if (oracle_textured != 0) {
            // k_d varies per fragment: the diffuse term is completed in mesh.frag
            v_flat_color = blinn_phong(c.xyz / c.w, n, vec3(0.0), 1.0);
            v_flat_irradiance = diffuse_irradiance(c.xyz / c.w, n);
        } else {
            v_flat_color = blinn_phong(c.xyz / c.w, n, oracle_kd, 1.0);
        }
#endif
    }
}
