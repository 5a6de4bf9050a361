#version 330 core
// gfx-oracle fragment stage for pyrender (replaces pyrender's PBR mesh.frag).
//
// Writes LINEAR radiance (no gamma, no clamp: the adapter renders into an RGBA32F
// framebuffer and reads it back as floats) and alpha 1, so that the resolved
// alpha is the coverage mask; and the perspective-correct eye depth at the pixel
// center (the oracle's Frame.depth) into a second, R32F, attachment. Phong shading (per pixel) interpolates the world
// position and the normal, normalizing the normal after interpolation (seed:
// "Barycentric interpolation ... should normalize").
//
// pyrender's loader rewrites "#ifdef NAME" lines and replaces its define names
// everywhere in the text; identifiers below never contain them.

in vec3 v_world;
in float v_eye_depth;
in vec3 v_normal;
in vec3 v_color;
flat in vec3 v_flat_color;
flat in vec3 v_flat_irradiance;
in vec2 v_texcoord;
in vec3 v_tangent;
in vec3 v_bitangent;

// Material.texture (set by the adapter): linear float RGB (RGB32F), the oracle's own mip
// levels, the texture's filters, wrap mode and LOD bias; sampled with the implicit
// derivatives of v_texcoord (GL 4.6 8.14.1). oracle_textured is uniform, so the
// implicit derivatives are taken in uniform control flow.
uniform sampler2D oracle_texture;

// Maps that are not filtered as Material.texture (oracle.texture.sample_bilinear: level 0
// only, bilinear, the map's wrap mode; RGB32F, rows bottom first), each on its own unit.
uniform int oracle_ao;  // 1: Material.ao (red channel) scales ka Ia
uniform sampler2D oracle_ao_texture;
uniform int oracle_detail;  // 0 none, 1 normal map, 2 bump map (height in red)
uniform sampler2D oracle_detail_texture;
uniform float oracle_bump_scale;
uniform vec2 oracle_bump_texel;  // (1 / W, 1 / H) of the height image
// Material.environment: 0 none, 1 cube, 2 latlong (u REPEAT, v CLAMP_TO_EDGE), 3 sphere
// (CLAMP_TO_EDGE, eye-space r); level 0, the map's filter (nearest or linear). The cube's
// six N x N faces are stacked in GL order in one 2-D texture (face f's row j, as stored,
// at texel row f N + j) and filtered here with texelFetch, clamped to the edge inside
// each face: oracle.envmap.cube_lookup exactly (no seamless filtering). A plain sampler2D
// (not a sampler2DArray): pyrender validates the program before any unit is assigned,
// and samplers of different types on one unit (all default to 0) fail validation.
uniform int oracle_env_kind;
uniform int oracle_env_linear;  // cube: 1 bilinear, 0 nearest
uniform sampler2D oracle_env_2d;
uniform sampler2D oracle_env_cube;
uniform vec3 oracle_reflectivity;
uniform mat4 V;

layout(location = 0) out vec4 frag_color;
layout(location = 1) out float frag_eye_depth;  // color attachment 1 (R32F)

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

const float PI = 3.14159265358979323846;

// oracle.surface.tangent_frame: T Gram-Schmidt against N, B = w (N x T) with the sign w
// of (N x T) . b; the face's T, b from oracle.surface.triangle_tangents.
mat3 tangent_frame(vec3 n, vec3 t, vec3 b)
{
    vec3 tt = normalize(t - dot(n, t) * n);
    vec3 bb = cross(n, tt);
    if (dot(bb, b) < 0.0) {
        bb = -bb;
    }
    return mat3(tt, bb, n);
}

// oracle.pipeline._detail_normal: a normal map (rgb -> 2 rgb - 1, normalized) or a bump
// map (dp/du = c (h(u + 1/W) - h(u)), one texel forward, bilinear samples).
vec3 detail_normal(vec3 n)
{
    mat3 tbn = tangent_frame(n, v_tangent, v_bitangent);
    vec3 local;
    if (oracle_detail == 1) {
        local = normalize(2.0 * texture(oracle_detail_texture, v_texcoord).rgb - 1.0);
    } else {
        float h0 = texture(oracle_detail_texture, v_texcoord).r;
        float hu = texture(oracle_detail_texture, v_texcoord + vec2(oracle_bump_texel.x, 0.0)).r;
        float hv = texture(oracle_detail_texture, v_texcoord + vec2(0.0, oracle_bump_texel.y)).r;
        local = vec3(-oracle_bump_scale * (hu - h0), -oracle_bump_scale * (hv - h0), 1.0);
    }
    return normalize(tbn * local);
}

// oracle.envmap.cube_face_index: GL 4.6 Table 8.19, ties to z, then y, then x. r is
// float32 here and float64 in the oracle: where the oracle has an exact tie (a mirror
// sphere's diagonals, |rx| = |ry|) the float32 components differ by a few ulps, and the
// face (whose images disagree at the seam) would be a coin toss. Components within
// CUBE_TIE (relative) count as tied and take the oracle's tie order (measured on
// envmap_cube_reflection: 25 px up to 0.60 off with exact comparisons, none with CUBE_TIE
// since the oracle too counts gaps below 64 float64 eps as ties).
const float CUBE_TIE = 4e-6;

bool at_least(float p, float q)
{
    return p >= q * (1.0 - CUBE_TIE);
}

vec3 cube_coords(vec3 r)
{
    vec3 a = abs(r);
    float sc;
    float tc;
    float ma;
    int face;
    if (at_least(a.z, a.y) && at_least(a.z, a.x)) {
        ma = r.z;
        face = (ma < 0.0) ? 5 : 4;
        sc = (ma < 0.0) ? -r.x : r.x;
        tc = -r.y;
    } else if (at_least(a.y, a.x)) {
        ma = r.y;
        face = (ma < 0.0) ? 3 : 2;
        sc = r.x;
        tc = (ma < 0.0) ? -r.z : r.z;
    } else {
        ma = r.x;
        face = (ma < 0.0) ? 1 : 0;
        sc = (ma < 0.0) ? r.z : -r.z;
        tc = -r.y;
    }
    float am = abs(ma);
    return vec3(clamp(0.5 * (sc / am + 1.0), 0.0, 1.0), clamp(0.5 * (tc / am + 1.0), 0.0, 1.0),
                float(face));
}

// oracle.envmap._fetch_filter on one face, CLAMP_TO_EDGE (GL 4.6 8.14.2).
vec3 cube_fetch(vec3 stf)
{
    int n = textureSize(oracle_env_cube, 0).x;
    int row0 = int(stf.z) * n;
    float u = stf.x * float(n);
    float v = stf.y * float(n);
    if (oracle_env_linear == 0) {
        ivec2 ij = clamp(ivec2(floor(vec2(u, v))), ivec2(0), ivec2(n - 1));
        return texelFetch(oracle_env_cube, ivec2(ij.x, row0 + ij.y), 0).rgb;
    }
    vec2 f0 = floor(vec2(u, v) - 0.5);
    vec2 ab = vec2(u, v) - 0.5 - f0;
    ivec2 i0 = clamp(ivec2(f0), ivec2(0), ivec2(n - 1));
    ivec2 i1 = clamp(ivec2(f0) + 1, ivec2(0), ivec2(n - 1));
    vec3 t00 = texelFetch(oracle_env_cube, ivec2(i0.x, row0 + i0.y), 0).rgb;
    vec3 t10 = texelFetch(oracle_env_cube, ivec2(i1.x, row0 + i0.y), 0).rgb;
    vec3 t01 = texelFetch(oracle_env_cube, ivec2(i0.x, row0 + i1.y), 0).rgb;
    vec3 t11 = texelFetch(oracle_env_cube, ivec2(i1.x, row0 + i1.y), 0).rgb;
    return (1.0 - ab.x) * (1.0 - ab.y) * t00 + ab.x * (1.0 - ab.y) * t10
         + (1.0 - ab.x) * ab.y * t01 + ab.x * ab.y * t11;
}

// oracle.pipeline._reflection: reflectivity * env(reflect(-v, n)).
vec3 reflection(vec3 x, vec3 n)
{
    vec3 v = normalize(cam_pos - x);
    vec3 r = reflect(-v, n);
    vec3 e;
    if (oracle_env_kind == 1) {
        e = cube_fetch(cube_coords(r));
    } else if (oracle_env_kind == 2) {
        // oracle.envmap.latlong_uv: phi = atan2(x, -z), theta = atan2(|xz|, y)
        float phi = atan(r.x, 0.0 - r.z);
        float theta = atan(length(r.xz), r.y);
        e = textureLod(oracle_env_2d, vec2(0.5 + phi / (2.0 * PI), 1.0 - theta / PI), 0.0).rgb;
    } else {
        // oracle.envmap.sphere_map_uv on the eye-space r (GL 2.1 2.11.4)
        vec3 re = normalize(mat3(V) * r);
        float m = 2.0 * sqrt(re.x * re.x + re.y * re.y + (re.z + 1.0) * (re.z + 1.0));
        e = textureLod(oracle_env_2d, vec2(re.x / m + 0.5, re.y / m + 0.5), 0.0).rgb;
    }
    return oracle_reflectivity * e;
}

void main()
{
    vec3 c;
    // oracle.pipeline._shade_mesh: the texture multiplies color (unlit) or k_d
    vec3 tex = vec3(1.0);
    if (oracle_textured != 0) {
        tex = texture(oracle_texture, v_texcoord).rgb;
    }
    if (oracle_mode == MODE_UNLIT) {
        c = (oracle_textured != 0) ? oracle_color * tex : oracle_color;
        if (oracle_env_kind != 0) {
            c += reflection(v_world, normalize(v_normal));
        }
    } else if (oracle_mode == MODE_VERTEX_COLOR || oracle_mode == MODE_GOURAUD) {
        c = v_color;
    } else if (oracle_mode == MODE_FLAT) {
        // textured: v_flat_color is the centroid's radiance without the diffuse term
        c = (oracle_textured != 0) ? v_flat_color + (oracle_kd * tex) * v_flat_irradiance
                                   : v_flat_color;
    } else {
        vec3 n = normalize(v_normal);
        if (oracle_detail != 0) {
            n = detail_normal(n);
        }
        float occlusion = (oracle_ao != 0) ? texture(oracle_ao_texture, v_texcoord).r : 1.0;
        c = blinn_phong(v_world, n, (oracle_textured != 0) ? oracle_kd * tex : oracle_kd,
                        occlusion);
        if (oracle_env_kind != 0) {
            c += reflection(v_world, n);
        }
    }
    frag_color = vec4(c, 1.0);
    frag_eye_depth = v_eye_depth;
}
