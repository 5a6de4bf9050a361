"""Environment and detail normals: mirror reflections of an environment map, bump and
normal mapping.

Course notes "Environment map": the color the mirror direction ``r = reflect(-v, n)``
sees, times the material's reflectivity, from a cube map (OpenGL 4.6 Table 8.19), a
latitude-longitude map (:func:`oracle.envmap.latlong_uv`) or a GL sphere map indexed by
eye-space reflection vectors (OpenGL 2.1 section 2.11.4). "Bump mapping": the normal
perturbed in the triangle's tangent frame by the height map's forward differences, or
replaced by a normal map's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from oracle import envmap as env
from oracle import texture as tx
from oracle.pipeline.variants import Variants, register
from oracle.scene import Mesh, Scene
from oracle.surface import bump_normal, normal_map, triangle_tangents
from oracle.vector import normalize

#: Cube-face ties of the reflection vector (hard case 14): |r| components within this
#: fraction of the largest count as equal and go to z, then y, then x. ``r = reflect(-v, n)``
#: from unit ``n`` and ``v`` carries a rounding error of a few float64 eps per component,
#: and machines that order the upstream sums differently (BLAS kernels, SIMD widths) differ
#: by a few eps more; 64 eps covers both with margin, so a tie is decided by the rule, not by
#: the machine's rounding. Directions with a true gap this small are rounding-ambiguous anyway.
REFLECTION_TIE_RTOL = 64 * float(np.finfo(np.float64).eps)


@register("environment.cube")
def cube_textbook(faces, r: NDArray, filt: str) -> NDArray:
    """The cube-map lookup of OpenGL 4.6 Table 8.19 (:func:`oracle.envmap.cube_lookup`)."""
    return env.cube_lookup(faces, r, filt, REFLECTION_TIE_RTOL)


@register("environment.cube", "mirrored_face", param=True, default="+x")
def cube_mirrored_face(faces, r: NDArray, filt: str, param: str = "+x") -> NDArray:
    """One face (``param``, default ``+x``) mirrored left to right: its s axis the wrong way
    round (a face image stored flipped, or a wrong sign in Table 8.19's s_c)."""
    arr = np.array(env._faces_array(faces))
    k = env.FACES.index(str(param))
    arr[k] = arr[k][:, ::-1]
    return env.cube_lookup(arr, r, filt, REFLECTION_TIE_RTOL)


@register("environment.latlong")
def latlong_textbook(image: NDArray, r: NDArray, filt: str) -> NDArray:
    """The latitude-longitude lookup (:func:`oracle.envmap.latlong_uv`: azimuth from -z toward +x)."""
    return env.latlong_lookup(image, r, filt)


@register("environment.latlong", "azimuth_shift", param=True, default=90.0)
def latlong_shifted(image: NDArray, r: NDArray, filt: str, param: float = 90.0) -> NDArray:
    """The azimuth origin moved by ``param`` degrees (default 90: measured from +x instead of
    -z), i.e. u shifted by param / 360."""
    a = np.radians(float(param))
    c, s = np.cos(a), np.sin(a)
    rot = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # about +y
    return env.latlong_lookup(image, r @ rot.T, filt)


@register("environment.sphere")
def sphere_eye_space(image: NDArray, r: NDArray, filt: str, view: NDArray) -> NDArray:
    """The GL sphere map, indexed by the eye-space reflection vector (``r`` rotated by the view)."""
    return env.sphere_map_lookup(image, r @ view[:3, :3].T, filt)


@register("environment.sphere", "world_space")
def sphere_world_space(image: NDArray, r: NDArray, filt: str, view: NDArray) -> NDArray:
    """The sphere map indexed by the world-space reflection vector (the view rotation forgotten)."""
    return env.sphere_map_lookup(image, r, filt)


def reflection(scene: Scene, mat, pos: NDArray, n: NDArray, variants: Variants | None = None) -> NDArray:
    """Course notes "Environment map": the color the mirror direction sees, times reflectivity."""
    v_ = variants or Variants()
    v = normalize(scene.camera.eye - pos)
    r = env.reflect(-v, n)
    e = mat.environment
    if e.kind == "cube":
        c = v_.fn("environment.cube")(e.image, r, e.filter)
    elif e.kind == "latlong":
        c = v_.fn("environment.latlong")(e.image, r, e.filter)
    else:  # the GL sphere map is indexed by eye-space reflection vectors
        c = v_.fn("environment.sphere")(e.image, r, e.filter, scene.camera.view())
    return mat.reflectivity * c


def detail_normal(mesh: Mesh, world: NDArray, vidx: NDArray, frag_uv: NDArray, n: NDArray,
                  face: NDArray | None = None) -> NDArray:
    """Course notes "Bump mapping" (3D form, in the triangle's tangent frame) or a normal map.

    ``world`` (N, 3) the mesh's world positions, ``vidx`` (n, 3) each fragment's face,
    ``frag_uv`` (n, 2) its texture coordinates, ``n`` (n, 3) its interpolated unit normal.
    ``face`` (n,), each fragment's face index when known: the tangents (one per triangle)
    are then computed once per face drawn and gathered, the same numbers as per fragment.
    """
    mat = mesh.material
    if face is not None:
        drawn = np.flatnonzero(np.bincount(face, minlength=len(mesh.indices)))
        slot = np.zeros(len(mesh.indices), np.int64)
        slot[drawn] = np.arange(drawn.size)
        which = slot[face]
        p, uv = world[mesh.indices[drawn]], mesh.uvs[mesh.indices[drawn]]
        t, b = triangle_tangents(p[:, 0], p[:, 1], p[:, 2], uv[:, 0], uv[:, 1], uv[:, 2])
        t, b = t[which], b[which]
    else:
        p, uv = world[vidx], mesh.uvs[vidx]
        t, b = triangle_tangents(p[:, 0], p[:, 1], p[:, 2], uv[:, 0], uv[:, 1], uv[:, 2])
    s0, t0 = frag_uv[:, 0], frag_uv[:, 1]
    if mat.bump is not None:
        img = mat.bump.image[..., 0]
        hgt, wid = img.shape
        h0 = tx.sample_bilinear(img, s0, t0, mat.bump.wrap)
        # dp/du = c1 (h(u+1) - h(u)), dp/dv = c2 (h(v+1) - h(v)): one texel forward
        du = mat.bump_scale * (tx.sample_bilinear(img, s0 + 1.0 / wid, t0, mat.bump.wrap) - h0)
        dv = mat.bump_scale * (tx.sample_bilinear(img, s0, t0 + 1.0 / hgt, mat.bump.wrap) - h0)
        return bump_normal(n, t, du, dv, b)
    rgb = tx.sample_bilinear(mat.normal_map.image, s0, t0, mat.normal_map.wrap)
    return normal_map(n, t, rgb, b)
