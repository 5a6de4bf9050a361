"""Image metrics (conformance.judging.metrics) against independent facts.

Expected values come from closed forms (PSNR, relMSE, IoU, the SFR of a perfect step and
of a box filter, the RMS of a cosine), from an independent implementation (Wang et al.'s
SSIM written out here, scikit-image), or from orderings the definitions imply (more
samples per pixel alias less; blur is not aliasing). Bounds on measured magnitudes are
generous and say where they come from (docs/METRICS.md).

Test images are rendered here: box-filtered K x K supersampling with
``oracle.raster.coverage_mask`` / a function sampled on the same grid, and references
filtered with Lanczos-3 from 8 x 8 = 64 samples per pixel (never box: a box reference
hides box aliasing).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter
from scipy.stats import norm
from skimage.metrics import structural_similarity

from conformance.judging import metrics as M
from oracle.raster import analytic_coverage, coverage_mask

N = 128  # image size for the spectral tests (seconds, not minutes)
KREF = 8  # reference: 8 x 8 samples per pixel
PAD = 4  # px rendered beyond the image so the Lanczos-3 support is filled


# ------------------------------------------------------------------------ rendering helpers


def _lanczos(x: np.ndarray, a: int = 3) -> np.ndarray:
    return np.where(np.abs(x) < a, np.sinc(x) * np.sinc(x / a), 0.0)


def _weights(n: int, k: int, pad: int, filt: str) -> np.ndarray:
    """(n, (n + 2 pad) k): pixel j (center j + 0.5) from fine samples u_i = -pad + (i + .5)/k."""
    u = -pad + (np.arange((n + 2 * pad) * k) + 0.5) / k
    d = u[None, :] - (np.arange(n)[:, None] + 0.5)
    w = (np.abs(d) < 0.5).astype(float) if filt == "box" else _lanczos(d, 3)
    return w / w.sum(axis=1, keepdims=True)


def _filter(fine: np.ndarray, n: int, k: int, pad: int, filt: str) -> np.ndarray:
    w = _weights(n, k, pad, filt)  # positions are symmetric in x and in (flipped) y
    return w @ fine @ w.T


def render_fn(f, n: int, k: int, filt: str = "box") -> np.ndarray:
    """Sample f(x, y) (screen coordinates, y up) on a k x k grid per pixel and filter."""
    pad = 0 if filt == "box" else PAD
    u = -pad + (np.arange((n + 2 * pad) * k) + 0.5) / k
    x, y = np.meshgrid(u, n - u)  # row 0 at the top
    return _filter(f(x, y), n, k, pad, filt)


def render_tri(tri, n: int, k: int, filt: str = "box") -> np.ndarray:
    """Coverage of one triangle by a k x k ordered grid (ssaaK), box-averaged or filtered."""
    if filt == "box":
        return coverage_mask(tri, n, n, f"ssaa{k}").mean(axis=-1)
    hp = n + 2 * PAD
    m = coverage_mask(np.asarray(tri, float) + PAD, hp, hp, f"ssaa{k}")
    fine = m.reshape(hp, hp, k, k).transpose(0, 2, 1, 3).reshape(hp * k, hp * k).astype(float)
    return _filter(fine, n, k, PAD, filt)


def zone_fn(n: int):
    k = 1.5 / n
    return lambda x, y: 0.5 + 0.5 * np.cos(np.pi * k * ((x - n / 2) ** 2 + (y - n / 2) ** 2))


def checker_fn(n: int, horizon: float = 10.0, focal: float = 100.0, size: float = 0.25):
    """A ground-plane checkerboard in perspective, rotated 30 degrees; horizon above the top."""
    rot = np.deg2rad(30.0)

    def f(x, y):
        yd = n + horizon - y
        depth, side = focal / yd, (x - n / 2) / yd
        a = side * np.cos(rot) + depth * np.sin(rot)
        b = -side * np.sin(rot) + depth * np.cos(rot)
        return ((np.floor(a / size) + np.floor(b / size)) % 2).astype(float)

    return f


# A near-horizontal triangle edge (slope 12/180, 3.8 degrees) crossing the whole image.
EDGE_TRI = [[-20.0, 50.0], [160.0, 62.0], [-20.0, 300.0]]

SCENES = {
    "edge": (lambda k: render_tri(EDGE_TRI, N, k), lambda: render_tri(EDGE_TRI, N, KREF, "lanczos")),
    "zone_plate": (lambda k: M.zone_plate(N, ss=k), lambda: render_fn(zone_fn(N), N, KREF, "lanczos")),
    "checkerboard": (lambda k: render_fn(checker_fn(N), N, k),
                     lambda: render_fn(checker_fn(N), N, KREF, "lanczos")),
}

LANCZOS = M.lanczos_mtf(3)


@pytest.fixture(scope="module")
def refs() -> dict[str, np.ndarray]:
    return {name: make_ref() for name, (_, make_ref) in SCENES.items()}


# ------------------------------------------------------------------------------ SSIM, PSNR


def _wang_ssim(a: np.ndarray, b: np.ndarray, data_range: float = 1.0) -> float:
    """Wang et al. 2004, eq. 13, written out: Gaussian window sigma 1.5 (11 taps),
    K1 = 0.01, K2 = 0.03, population moments, mean over the map without the 5 px border."""
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2

    def g(x):
        return gaussian_filter(x, 1.5, truncate=3.5)

    ma, mb = g(a), g(b)
    va, vb, cab = g(a * a) - ma**2, g(b * b) - mb**2, g(a * b) - ma * mb
    s = ((2 * ma * mb + c1) * (2 * cab + c2)) / ((ma**2 + mb**2 + c1) * (va + vb + c2))
    return float(s[5:-5, 5:-5].mean())


def test_ssim_matches_skimage_and_wang_gray_and_rgb():
    rng = np.random.default_rng(1)
    a = rng.random((40, 48))
    b = np.clip(a + 0.2 * rng.standard_normal(a.shape), 0, 1)
    sk = structural_similarity(a, b, data_range=1.0, gaussian_weights=True, sigma=1.5,
                               use_sample_covariance=False)
    assert M.ssim(a, b) == pytest.approx(sk, abs=1e-12)
    assert M.ssim(a, b) == pytest.approx(_wang_ssim(a, b), abs=1e-9)

    a3 = rng.random((40, 48, 3))
    b3 = np.clip(a3 + 0.1 * rng.standard_normal(a3.shape), 0, 1)
    sk3 = structural_similarity(a3, b3, data_range=1.0, gaussian_weights=True, sigma=1.5,
                                use_sample_covariance=False, channel_axis=-1)
    wang3 = np.mean([_wang_ssim(a3[..., c], b3[..., c]) for c in range(3)])
    assert M.ssim(a3, b3) == pytest.approx(sk3, abs=1e-12)
    assert M.ssim(a3, b3) == pytest.approx(wang3, abs=1e-9)
    assert M.ssim(a3, a3) == pytest.approx(1.0)


def test_psnr_closed_form():
    a = np.zeros((16, 16))
    assert M.psnr(a, a + 0.1) == pytest.approx(20.0)  # MSE 0.01 -> 10 log10(1 / 0.01)
    assert M.psnr(a, a + 0.1, data_range=2.0) == pytest.approx(20.0 + 20 * np.log10(2.0))
    assert M.psnr(a, a) == float("inf")


def test_luminance_rec709():
    rgb = np.zeros((2, 3, 3))
    rgb[0, 0] = (1, 0, 0)
    rgb[0, 1] = (0, 1, 0)
    rgb[0, 2] = (0, 0, 1)
    rgb[1] = 1.0
    y = M.luminance(rgb)
    assert y.shape == (2, 3)
    np.testing.assert_allclose(y[0], [0.2126, 0.7152, 0.0722])  # BT.709-6 item 3.2
    np.testing.assert_allclose(y[1], 1.0)
    gray = np.arange(6.0).reshape(2, 3)
    np.testing.assert_array_equal(M.luminance(gray), gray)
    with pytest.raises(ValueError, match="luminance"):
        M.luminance(np.zeros((2, 2, 4)))


# ---------------------------------------------------------------------------------- MTFs


@pytest.mark.parametrize("alpha", [0.0, 0.1, 0.25, 0.5, 0.999, 1.0, 1.5])
def test_tukey_window_equals_scipy_bit_for_bit(alpha):
    """The closed-form Tukey window is scipy.signal.windows.tukey (an independent
    implementation) to the last bit, at every length the judge meets and the edge cases
    (0, 1, 2 points; alpha 0 = box, >= 1 = Hann); and its defining values hold."""
    from scipy.signal.windows import tukey as scipy_tukey

    for n in (0, 1, 2, 3, 4, 5, 7, 8, 63, 64, 96, 120, 127, 128, 160, 255, 256, 512):
        ours, ref = M.tukey(n, alpha), scipy_tukey(n, alpha)
        assert ours.dtype == ref.dtype and ours.shape == ref.shape, (n, alpha)
        assert np.array_equal(ours, ref), (n, alpha)
    w = M.tukey(129, 0.25)  # taper of 16 samples each side: 0 at the ends, 1/2 halfway
    assert w[0] == 0.0 and w[-1] == pytest.approx(0.0, abs=1e-15)
    assert w[8] == pytest.approx(0.5) and np.all(w[16:113] == 1.0)
    with pytest.raises(ValueError, match="non-negative integer"):
        M.tukey(-1, 0.25)


def test_filter_mtfs_are_fourier_transforms_of_their_kernels():
    f = np.array([0.0, 0.1, 0.25, 0.5, 0.75, 1.0])
    x = np.linspace(-8, 8, 160001)
    for mtf, kern in [(M.box_mtf, (np.abs(x) <= 0.5).astype(float)),
                      (M.gaussian_mtf(0.5), np.exp(-0.5 * (x / 0.5) ** 2)),
                      (LANCZOS, _lanczos(x, 3))]:
        kern = kern / np.trapezoid(kern, x)
        ft = np.array([np.trapezoid(kern * np.cos(2 * np.pi * fi * x), x) for fi in f])
        np.testing.assert_allclose(mtf(f), np.abs(ft) if mtf is M.box_mtf else ft, atol=2e-4)
    assert M.box_mtf(np.array(0.5)) == pytest.approx(2 / np.pi)


# ---------------------------------------------------------------------------- AE: aliasing


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_ae_falls_monotonically_with_samples_per_pixel(scene, refs):
    """1, 4, 16, 64 samples per pixel (box-filtered ordered grids) against Lanczos-3 at 64 spp."""
    render, _ = SCENES[scene]
    ref = refs[scene]
    ae = [M.aliasing_energy(render(k), ref, ref_mtf=LANCZOS).ae_db for k in (1, 2, 4, 8)]
    floor = M.aliasing_floor(ref, ref_mtf=LANCZOS).ae_db
    assert all(np.isfinite(ae)) and np.isfinite(floor)
    assert ae[0] > ae[1] > ae[2] > ae[3], ae
    # notes: 7-10 dB per decade of spp up to 16 (1.2 decades), then the box-filter limit
    assert ae[0] - ae[2] > 6.0, ae
    assert ae[0] > floor + 10.0, (ae, floor)  # point sampling is far above the null test


def test_ae_ignores_linear_shift_invariant_changes(refs):
    """Gain, offset and a subpixel shift are not aliasing (the LSI fit absorbs them)."""
    ref = refs["edge"]
    # identical images: only bins the 1e-6 regularizer zeroes are left
    assert M.aliasing_energy(ref, ref).ae_db < -60.0
    gain = M.aliasing_energy(1.2 * ref + 0.1, ref, ref_mtf=LANCZOS)
    assert gain.ae_db < -60.0
    assert gain.lsi == pytest.approx(0.04, rel=1e-3)  # |(H - 1) R|^2 / |R|^2 with H = 1.2
    # the cap |H| <= 1.25 / |M M| (step 4) is 1.25 where the reference passes everything:
    # a larger gain is not absorbed and counts as aliasing
    assert M.aliasing_energy(2.0 * ref, ref, ref_mtf=LANCZOS).ae_db > -10.0
    shifted = M.aliasing_energy(np.roll(ref, 1, axis=1), ref, ref_mtf=LANCZOS)
    point = M.aliasing_energy(render_tri(EDGE_TRI, N, 1), ref, ref_mtf=LANCZOS)
    assert shifted.ae_db < point.ae_db - 10.0


def test_ae_result_parts(refs):
    ref = refs["zone_plate"]
    r = M.aliasing_energy(M.zone_plate(N), ref)
    assert r.residual.shape == ref.shape
    assert r.ae_db == pytest.approx(10 * np.log10(r.ae))
    assert np.all(np.diff(r.radial_freq) > 0) and r.radial_freq[0] > 0
    assert r.radial_freq[-1] == pytest.approx(np.sqrt(0.5), abs=1.0 / N)
    assert r.radial_alias.shape == r.radial_ref.shape == r.radial_freq.shape
    rgb = np.repeat(M.zone_plate(N)[..., None], 3, axis=-1)
    assert M.aliasing_energy(rgb, ref).ae_db == pytest.approx(r.ae_db)  # luminance of gray
    with pytest.raises(ValueError, match="constant"):
        M.aliasing_energy(ref, np.ones_like(ref))
    with pytest.raises(ValueError, match="shapes"):
        M.aliasing_energy(ref, ref[:-1])


def test_blur_is_not_aliasing_but_ssim_says_it_is_worse(refs):
    """The notes' motivating fact: a blurred alias-free image scores far lower AE than the
    point-sampled one, while SSIM ranks them the other way."""
    ref = refs["zone_plate"]
    point = M.zone_plate(N)
    blurred = gaussian_filter(ref, 2.0)
    ae_point = M.aliasing_energy(point, ref, ref_mtf=LANCZOS).ae_db
    ae_blur = M.aliasing_energy(blurred, ref, ref_mtf=LANCZOS).ae_db
    assert ae_blur < ae_point - 20.0, (ae_blur, ae_point)
    assert M.ssim(blurred, ref) < M.ssim(point, ref) - 0.2
    # and below every box-supersampled image (notes: 4-70 dB lower)
    for k in (2, 4, 8):
        assert ae_blur < M.aliasing_energy(M.zone_plate(N, ss=k), ref, ref_mtf=LANCZOS).ae_db - 4.0


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_null_test_floor_is_far_below_point_sampling(scene, refs):
    render, _ = SCENES[scene]
    ref = refs[scene]
    floor = M.aliasing_floor(ref, ref_mtf=LANCZOS)
    point = M.aliasing_energy(render(1), ref, ref_mtf=LANCZOS)
    assert np.isfinite(floor.ae_db) and floor.ae_db < -20.0
    assert floor.ae_db < point.ae_db - 10.0  # measured: 14 (edge) to 22 dB (checkerboard)
    # the floor's shift is a pure phase ramp: a larger shift can only raise the floor
    assert M.aliasing_floor(ref, (0.05, 0.05), ref_mtf=LANCZOS).ae_db < floor.ae_db


def test_fourier_shift_matches_integer_roll_and_identity():
    rng = np.random.default_rng(3)
    img = gaussian_filter(rng.random((32, 40)), 2.0)
    np.testing.assert_allclose(M.fourier_shift(img, 0.0, 0.0), img, atol=1e-12)
    s = M.fourier_shift(img, 1.0, 2.0)  # x right by 1 px, rows down by 2 px
    np.testing.assert_allclose(s[2:, 1:], img[:-2, :-1], atol=1e-10)


# ------------------------------------------------------------------------------- zone plate


def test_zone_plate_closed_form_and_supersampling():
    n = 32
    z = M.zone_plate(n)
    k = 1.5 / n
    y, x = 5, 7  # row 5, column 7: center offset (7.5 - 16, 5.5 - 16)
    assert z[y, x] == pytest.approx(0.5 + 0.5 * np.cos(np.pi * k * ((x + 0.5 - 16) ** 2 + (y + 0.5 - 16) ** 2)))
    z2 = M.zone_plate(n, ss=2)
    offs = np.array([0.25, 0.75])
    sub = [0.5 + 0.5 * np.cos(np.pi * k * ((x + ox - 16) ** 2 + (y + oy - 16) ** 2)) for ox in offs for oy in offs]
    assert z2[y, x] == pytest.approx(np.mean(sub))
    assert M.zone_plate(n, k=0.0).min() == 1.0
    with pytest.raises(ValueError, match="n must"):
        M.zone_plate(1)


def test_zone_plate_oob(refs):
    # point sampling keeps full-contrast cosines in the stop band: RMS of a cosine = 1/sqrt 2
    assert M.zone_plate_oob(M.zone_plate(N)) == pytest.approx(1 / np.sqrt(2), abs=0.03)
    # a well-filtered render (Lanczos-3, 64 spp): ~0 (its square passband leaks near 0.7)
    assert M.zone_plate_oob(refs["zone_plate"]) < 0.06
    # the ideal band-limited zone plate: exactly flat 0.5 where k r > 0.5
    c = np.arange(N) + 0.5 - N / 2
    r = np.hypot(c[None, :], c[:, None])
    ideal = np.where(1.5 / N * r < 0.5, M.zone_plate(N), 0.5)
    assert M.zone_plate_oob(ideal) == pytest.approx(0.0, abs=1e-12)
    # box supersampling sits in between and improves with samples
    oob = [M.zone_plate_oob(M.zone_plate(N, ss=k)) for k in (1, 2, 4)]
    assert oob[0] > oob[1] > oob[2] > 0.06


# ---------------------------------------------------------------------------- slanted edge


def _half_plane(n: int, angle_deg: float):
    a = np.deg2rad(angle_deg)
    c = np.array([n / 2, n / 2])
    d = np.array([np.cos(a), np.sin(a)])
    nn = np.array([-np.sin(a), np.cos(a)])
    big = 4 * n
    return [c - big * d, c + big * d, c + big * nn]


def _sfr_hi(sfr: np.ndarray, f: np.ndarray) -> float:
    return float(np.sum(sfr[(f > 0.5) & (f <= 1)] ** 2) / np.sum(sfr[(f > 0) & (f <= 0.5)] ** 2))


def test_slanted_edge_point_vs_supersampled():
    tri = _half_plane(N, 5.0)
    point = M.slanted_edge_sfr(coverage_mask(tri, N, N, "point").mean(-1), 5.0)
    ss4 = M.slanted_edge_sfr(coverage_mask(tri, N, N, "ssaa4").mean(-1), 5.0)
    f = np.arange(1, 33) / 32  # the DFT bins of 128 quarter-pixel bins, up to 1 cycle/px
    # A point-sampled edge bins to a perfect step; the central difference makes the LSF
    # two taps of 1/2, so SFR(f) = cos(pi f / 4): MTF50 = 4/3 and SFR_hi = 0.714.
    assert point.mtf50 == pytest.approx(4 / 3, abs=0.02)
    assert point.sfr_hi == pytest.approx(_sfr_hi(np.cos(np.pi * f / 4), f), abs=0.02)
    # A box pixel filter: SFR = |sinc(f)| cos(pi f / 4): MTF50 0.564, SFR_hi 0.125.
    assert ss4.sfr_hi == pytest.approx(_sfr_hi(np.sinc(f) * np.cos(np.pi * f / 4), f), abs=0.04)
    assert ss4.mtf50 == pytest.approx(0.564, abs=0.05)
    assert point.sfr_hi > 4 * ss4.sfr_hi
    # polarity does not matter
    inv = M.slanted_edge_sfr(1.0 - coverage_mask(tri, N, N, "ssaa4").mean(-1), 5.0)
    assert inv.sfr_hi == pytest.approx(ss4.sfr_hi, rel=1e-9)
    assert point.sfr[0] == pytest.approx(1.0) and point.freq[-1] == pytest.approx(2.0)


def test_slanted_edge_needs_an_edge():
    with pytest.raises(ValueError, match="no edge"):
        M.slanted_edge_sfr(np.ones((64, 64)), 5.0)


# ----------------------------------------------------------------------- relMSE, Z-test, IoU


def test_rel_mse_closed_form():
    rng = np.random.default_rng(4)
    r = rng.random((8, 9))
    v = r + 0.03 * (r + 0.01)  # every pixel off by 3 % of (r + 0.01)
    assert M.rel_mse(v, r) == pytest.approx(0.03**2)
    assert M.rel_mse(r, r) == 0.0
    assert M.rel_mse(np.array([0.01]), np.array([0.0])) == pytest.approx(1.0)


def test_z_test_unbiased_passes_and_biased_fails():
    rng = np.random.default_rng(5)
    spp = 64
    ref = rng.uniform(0.2, 0.8, (48, 48, 3))
    var = rng.uniform(0.01, 0.05, ref.shape)
    mean = ref + rng.standard_normal(ref.shape) * np.sqrt(var / spp)  # the mean of spp draws
    ok = M.z_test(mean, ref, var, spp)
    assert ok.passed and ok.pass_fraction >= 0.9975
    assert ok.significance == pytest.approx(1 - 0.99 ** (1 / ref.size))  # Sidak
    np.testing.assert_allclose(ok.p_value, 2 * norm.sf(np.abs(mean - ref) / np.sqrt(var / spp)), rtol=1e-6, atol=1e-12)

    biased = M.z_test(mean + 0.2, ref, var, spp)  # z >= 0.2 * 8 / sqrt(0.05) = 7.2
    assert not biased.passed and biased.pass_fraction < 0.01
    mild = M.z_test(np.where(np.arange(ref.size).reshape(ref.shape) % 100 == 0, mean + 0.3, mean), ref, var, spp)
    assert not mild.passed  # 1 % of values biased is more than the 0.25 % allowed
    with pytest.raises(ValueError, match="spp"):
        M.z_test(mean, ref, var, 0)


def test_shadow_iou_identities():
    rng = np.random.default_rng(6)
    a = rng.random((20, 20)) < 0.4
    b = rng.random((20, 20)) < 0.4
    assert M.shadow_iou(a, a) == 1.0
    assert M.shadow_iou(a, ~a) == 0.0
    assert M.shadow_iou(a, b) == M.shadow_iou(b, a)
    assert M.shadow_iou(a, b) == pytest.approx((a & b).sum() / (a | b).sum())
    assert M.shadow_iou(np.zeros((3, 3), bool), np.zeros((3, 3), bool)) == 1.0
    sub = a & b
    assert M.shadow_iou(sub, a) == pytest.approx(sub.sum() / a.sum())  # subset: |s| / |a|


# ------------------------------------------------------------------------------------ FLIP


def test_flip_zero_for_identical_more_for_different():
    rng = np.random.default_rng(7)
    img = gaussian_filter(rng.random((48, 48, 3)), (2, 2, 0))
    mean, err = M.flip(img, img)
    assert mean == 0.0 and err.shape == (48, 48) and np.all(err == 0)
    small, _ = M.flip(img * 0.9, img)
    big, err_big = M.flip(1.0 - img, img)
    assert 0.0 < small < big <= 1.0
    assert err_big.max() <= 1.0
    gray_mean, _ = M.flip(img[..., 0], img[..., 0] * 0.5)
    assert gray_mean > 0.0


# ------------------------------------------------------------------------- coverage (dEQP)


@pytest.fixture(scope="module")
def square_pair():
    """Two triangles sharing the diagonal of a quad at non-integer positions."""
    n = 64
    p00, p10, p11, p01 = [10.3, 8.6], [50.7, 9.2], [52.1, 49.8], [11.4, 47.3]
    t1, t2 = [p00, p10, p11], [p00, p11, p01]
    ref = (coverage_mask(t1, n, n) | coverage_mask(t2, n, n))[..., 0]
    a1, a2 = analytic_coverage(t1, n, n), analytic_coverage(t2, n, n)
    return ref, a1, a2


def test_coverage_compare_tolerates_only_partial_pixels(square_pair):
    ref, a1, a2 = square_pair
    partial = M.partial_coverage(a1 + a2)
    same = M.coverage_compare(ref, ref, partial)
    assert same.passed and (same.missing, same.unexpected, same.edge_tolerated) == (0, 0, 0)

    flipped = ref ^ partial  # every partial pixel answered the other way
    r = M.coverage_compare(flipped, ref, partial)
    assert r.passed and r.missing == 0 and r.unexpected == 0
    assert r.edge_tolerated == int(partial.sum()) > 0
    assert np.all(r.error_image[partial] == (1.0, 1.0, 0.0))  # yellow


def test_coverage_compare_flags_interior_shared_edge_and_outside(square_pair):
    ref, a1, a2 = square_pair
    union = a1 + a2
    partial = M.partial_coverage(union)
    interior = np.argwhere((a1 == 1.0) & ~partial)[0]
    on_diagonal = np.argwhere((a1 > 0) & (a1 < 1) & (a2 > 0) & (a2 < 1) & ~partial)[0]
    assert union[tuple(on_diagonal)] == pytest.approx(1.0)

    for pix in (interior, on_diagonal):
        hole = ref.copy()
        hole[tuple(pix)] = False
        r = M.coverage_compare(hole, ref, partial)
        assert not r.passed and r.missing == 1 and r.unexpected == 0
        assert tuple(r.error_image[tuple(pix)]) == (1.0, 0.0, 0.0)  # red

    # classified per triangle, the shared-edge crack would wrongly be tolerated
    crack = ref.copy()
    crack[tuple(on_diagonal)] = False
    per_triangle = M.partial_coverage(a1) | M.partial_coverage(a2)
    assert M.coverage_compare(crack, ref, per_triangle).passed

    extra = ref.copy()
    extra[1, 1] = True
    r = M.coverage_compare(extra, ref, partial)
    assert not r.passed and r.unexpected == 1 and r.missing == 0
    assert tuple(r.error_image[1, 1]) == (0.0, 0.0, 1.0)  # blue
    with pytest.raises(ValueError, match="coverage_compare"):
        M.coverage_compare(ref, ref, partial[:-1])


def test_partial_coverage_from_analytic():
    cov = np.array([[0.0, 1e-12, 0.3], [1.0, 1 - 1e-12, 0.999]])
    np.testing.assert_array_equal(M.partial_coverage(cov), [[False, False, True], [False, False, True]])
