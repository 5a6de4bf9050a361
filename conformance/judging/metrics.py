"""Image metrics used by scene checks (definitions and measurements: docs/METRICS.md).

Every metric takes float arrays in image order (row 0 at the top). Colors are linear
unless a metric says otherwise: SSIM runs on sRGB-encoded values clipped to [0, 1]
(docs/CONVENTIONS.md, "Shading": FLIP-LDR and SSIM take sRGB-encoded [0, 1]).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from oracle.scene import Frame

#: What :func:`compare` measures (depth and coverage metrics only when both frames have them).
COMPARE_METRICS = ("ssim", "psnr", "max_abs", "color_p99_abs", "coverage_diff_px", "depth_rel_err",
                   "depth_max_abs")
#: What a textured scene adds (conformance.judging.texture_band, ``BandResult.metrics``).
TEXTURE_BAND_METRICS = ("texture_band_outside_px", "texture_band_outside_frac", "texture_band_checked_px",
                        "texture_band_max_excess", "texture_band_mean_width", "texture_aniso_outside_iso_px")
#: What a scene with a band-limited reference adds (aliasing energy and its null-test floor).
ALIASING_METRICS = ("ae_db", "ae_floor_db")
#: What the judge adds itself: pixels the declared vertex precision leaves ambiguous
#: (conformance.judging.judge) and the most negative color.
JUDGE_METRICS = ("coverage_either_way_px", "min_color")
#: Every metric a scene's ``[[checks]]`` may name: the judge measures exactly these
#: (``min_color`` is always checked). A check naming anything else is refused at load.
CHECK_METRICS = (*COMPARE_METRICS, *TEXTURE_BAND_METRICS, *ALIASING_METRICS, *JUDGE_METRICS)
#: SSIM's smallest image side (skimage's 7 px window): smaller frames are judged without SSIM.
SSIM_MIN_SIDE = 7

#: A pixel counts as covered when at least half its samples are (for 1 sample: covered).
COVERAGE_THRESHOLD = 0.5


def srgb_encode(linear: NDArray) -> NDArray[np.float64]:
    """IEC 61966-2-1 sRGB transfer function on values clipped to [0, 1]."""
    c = np.clip(np.asarray(linear, dtype=np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1.0 / 2.4) - 0.055)


def ssim(a: NDArray, b: NDArray, data_range: float = 1.0) -> float:
    """SSIM with Wang et al. 2004's parameters, on the arrays as given (H x W or H x W x 3).

    Gaussian window sigma 1.5 (11 px), K1 = 0.01, K2 = 0.03, population covariance: exactly
    ``skimage.metrics.structural_similarity(..., gaussian_weights=True, sigma=1.5,
    use_sample_covariance=False)``. Images must be at least 7 px per side.
    """
    from skimage.metrics import structural_similarity

    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"ssim: shapes differ: {a.shape} vs {b.shape}")
    if min(a.shape[:2]) < SSIM_MIN_SIDE:
        raise ValueError(f"ssim: images must be at least 7 px per side, got {a.shape[:2]}")
    return float(structural_similarity(
        a, b, data_range=data_range, gaussian_weights=True, sigma=1.5,
        use_sample_covariance=False, channel_axis=-1 if a.ndim == 3 else None))


def psnr(a: NDArray, b: NDArray, data_range: float = 1.0) -> float:
    """Peak signal-to-noise ratio ``10 log10(R^2 / MSE)`` in dB (inf for identical images)."""
    mse = float(np.mean((np.asarray(a, np.float64) - np.asarray(b, np.float64)) ** 2))
    return float("inf") if mse == 0 else 10.0 * np.log10(data_range**2 / mse)


def coverage(frame: Frame) -> NDArray[np.bool_]:
    """Which pixels a renderer drew: its ``mask`` AOV, else where depth is finite."""
    if "mask" in frame.aovs:
        return np.asarray(frame.aovs["mask"]) >= COVERAGE_THRESHOLD
    if frame.depth is not None:
        return np.isfinite(frame.depth)
    raise ValueError("coverage: the frame has neither a mask AOV nor depth")


def depth_rel_err(depth: NDArray, ref: NDArray) -> float:
    """Max of ``|d - d_ref| / d_ref`` over pixels where both depths are finite."""
    both = np.isfinite(depth) & np.isfinite(ref)
    if not both.any():
        return 0.0
    d, r = depth[both].astype(np.float64), ref[both].astype(np.float64)
    return float(np.max(np.abs(d - r) / np.maximum(r, 1e-30)))


def compare(test: Frame, ref: Frame) -> tuple[dict[str, float], dict[str, NDArray]]:
    """The slice's metrics of a frame against its reference, and per-pixel error images.

    ``ssim`` (sRGB, clipped), ``psnr`` (linear, clipped), ``max_abs`` and ``color_p99_abs``
    (linear, over pixels both cover: silhouettes are scored by coverage), ``coverage_diff_px``
    (pixels covered by exactly one of the two), ``depth_rel_err`` and ``depth_max_abs``.
    """
    a, b = test.color.astype(np.float64), ref.color.astype(np.float64)
    m: dict[str, float] = {}
    err = np.abs(a - b).max(axis=-1)
    if min(a.shape[:2]) >= SSIM_MIN_SIDE:  # smaller images have no SSIM (scenes checking it are refused)
        m["ssim"] = ssim(srgb_encode(a), srgb_encode(b))
    m["psnr"] = psnr(np.clip(a, 0, 1), np.clip(b, 0, 1))
    m["max_abs"] = float(err.max())
    images = {"abs_error": err}
    try:
        cov_t = coverage(test)
    except ValueError:  # a color-only frame: coverage metrics are not measurable (checks on them fail)
        cov_t = None
    if cov_t is not None:
        cov_r = coverage(ref)
        both = cov_t & cov_r
        m["color_p99_abs"] = float(np.percentile(err[both], 99)) if both.any() else 0.0
        m["coverage_diff_px"] = float(np.count_nonzero(cov_t != cov_r))
        images["coverage_diff"] = cov_t != cov_r
    if test.depth is not None and ref.depth is not None:
        m["depth_rel_err"] = depth_rel_err(test.depth, ref.depth)
        fin = np.isfinite(test.depth) & np.isfinite(ref.depth)
        m["depth_max_abs"] = float(np.max(np.abs(test.depth[fin] - ref.depth[fin]))) if fin.any() else 0.0
    return m, images


# =========================================================================== spectral metrics
# Definitions: docs/METRICS.md ("AE", "ZP-OOB", "SFR"). Frequencies are in cycles
# per pixel throughout.

#: Rec. 709 / sRGB luma weights for linear RGB (ITU-R BT.709-6, item 3.2).
REC709 = (0.2126, 0.7152, 0.0722)


def luminance(rgb: NDArray) -> NDArray[np.float64]:
    """Relative luminance ``Y = 0.2126 R + 0.7152 G + 0.0722 B`` of linear RGB.

    Weights: ITU-R BT.709-6, item 3.2 (the sRGB primaries, IEC 61966-2-1). ``rgb`` is
    (H, W, 3) linear; an (H, W) array is taken to be luminance already and returned as
    float64. This turns color images into the single channel the spectral metrics use.

    >>> float(luminance(np.ones((1, 1, 3)))[0, 0])
    1.0
    """
    a = np.asarray(rgb, dtype=np.float64)
    if a.ndim == 2:
        return a
    if a.ndim == 3 and a.shape[-1] == 3:
        return a @ np.asarray(REC709)
    if a.ndim == 3 and a.shape[-1] == 1:
        return a[..., 0]
    raise ValueError(f"luminance: expected (H, W) or (H, W, 3), got shape {a.shape}")


def box_mtf(f: NDArray) -> NDArray[np.float64]:
    """MTF of the 1-pixel box pixel filter: ``|sinc(f)| = |sin(pi f) / (pi f)|``.

    The Fourier transform of a unit box (seed "Antialiasing by averaging values in pixel
    area"; Bracewell, "The Fourier Transform and its Applications", rect <-> sinc).
    """
    return np.abs(np.sinc(np.asarray(f, dtype=np.float64)))


def gaussian_mtf(sigma: float):
    """MTF of a Gaussian pixel filter of standard deviation ``sigma`` px:
    ``M(f) = exp(-2 pi^2 sigma^2 f^2)`` (the Fourier pair of the Gaussian). Returns a
    callable for ``aliasing_energy(..., ref_mtf=...)``."""
    if not sigma > 0:
        raise ValueError(f"gaussian_mtf: sigma must be > 0 px, got {sigma!r}")

    def mtf(f: NDArray) -> NDArray[np.float64]:
        f = np.asarray(f, dtype=np.float64)
        return np.exp(-2.0 * np.pi**2 * sigma**2 * f**2)

    return mtf


def lanczos_mtf(a: int = 3):
    """MTF of the Lanczos-a pixel filter ``L(x) = sinc(x) sinc(x / a)`` for ``|x| < a``:
    ``M(f) = int L(x) cos(2 pi f x) dx / int L(x) dx`` (Duchon 1979; the kernel is even, so
    its Fourier transform is this cosine integral), by the trapezoid rule on 4001 points.
    Returns a callable for ``aliasing_energy(..., ref_mtf=...)``. M(0.5) is about 0.50 for a = 3.
    """
    if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or a < 1:
        raise ValueError(f"lanczos_mtf: a must be an integer >= 1, got {a!r}")
    x = np.linspace(-a, a, 4001)
    kern = np.sinc(x) * np.sinc(x / a)
    kern /= np.trapezoid(kern, x)

    def mtf(f: NDArray) -> NDArray[np.float64]:
        f = np.asarray(f, dtype=np.float64)
        out = np.trapezoid(kern * np.cos(2.0 * np.pi * f.reshape(-1, 1) * x), x, axis=-1)
        return out.reshape(f.shape)

    return mtf


@dataclass(frozen=True)
class AliasingResult:
    """Result of :func:`aliasing_energy`.

    ``ae`` / ``ae_db``: aliasing energy ratio and ``10 log10`` of it; ``lsi`` / ``lsi_db``:
    the linear shift-invariant (blur / shift) part; ``radial_freq``: bin centers in cycles
    per pixel (bins 1/N wide); ``radial_alias`` and ``radial_ref``: mean ``|A_k|^2`` and
    ``|R_k|^2`` per radial bin (k != 0, windowed DFT units); ``residual``: ``|IFFT2(A)|``,
    (H, W), where the aliasing sits (windowed image units); ``transfer``: the capped fit H.
    """

    ae: float
    ae_db: float
    lsi: float
    lsi_db: float
    radial_freq: NDArray[np.float64]
    radial_alias: NDArray[np.float64]
    radial_ref: NDArray[np.float64]
    residual: NDArray[np.float64]
    transfer: NDArray[np.complex128] = field(repr=False)


def _db(x: float) -> float:
    return float("-inf") if x <= 0 else float(10.0 * np.log10(x))


def _spectral_pair(test: NDArray, ref: NDArray, name: str) -> tuple[NDArray, NDArray]:
    t, r = luminance(test), luminance(ref)
    if t.shape != r.shape:
        raise ValueError(f"{name}: test and ref shapes differ: {t.shape} vs {r.shape}")
    if min(t.shape) < 8:
        raise ValueError(f"{name}: images must be at least 8 px per side, got {t.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r))):
        raise ValueError(f"{name}: images must be finite")
    return t, r


def _radial_mean(power: NDArray) -> tuple[NDArray, NDArray]:
    n0, n1 = power.shape
    fy = np.fft.fftfreq(n0)[:, None]
    fx = np.fft.fftfreq(n1)[None, :]
    rad = np.hypot(fx, fy)
    step = 1.0 / min(n0, n1)
    idx = np.floor(rad / step + 0.5).astype(np.int64)
    nb = int(idx.max()) + 1
    keep = idx > 0  # drop k = 0 (and the bin around it)
    cnt = np.bincount(idx[keep], minlength=nb)
    tot = np.bincount(idx[keep], weights=power[keep], minlength=nb)
    sel = cnt > 0
    return (np.arange(nb) * step)[sel], tot[sel] / cnt[sel]


def tukey(n: int, alpha: float) -> NDArray[np.float64]:
    """The symmetric Tukey (tapered cosine) window of ``n`` points, in closed form.

    With ``m = n - 1`` and ``k = floor(alpha m / 2)``:
    ``w[i] = (1 + cos(pi (2 i / (alpha m) - 1))) / 2`` for ``i <= k``, 1 in the middle, and
    ``w[i] = (1 + cos(pi (2 i / (alpha m) - 2 / alpha + 1))) / 2`` for ``i >= n - 1 - k``
    (Harris, "On the use of windows for harmonic analysis with the discrete Fourier
    transform", Proc. IEEE 66(1), 1978, section 5.6); ``n <= 1`` or ``alpha <= 0`` give
    ones, ``alpha >= 1`` the Hann window. The same operations in the same order as
    ``scipy.signal.windows.tukey(n, alpha)``, so equal to it bit for bit (tested), without
    importing scipy.signal (about 0.8 s of CPU per process).
    """
    if int(n) != n or n < 0:
        raise ValueError(f"tukey: window length must be a non-negative integer, got {n!r}")
    if n <= 1 or alpha <= 0:
        return np.ones(n, dtype=np.float64)
    if alpha >= 1.0:
        fac = np.linspace(-np.pi, np.pi, n)  # the Hann window as scipy's general cosine
        w = np.zeros(n)
        for k, a in enumerate((0.5, 0.5)):
            w += a * np.cos(k * fac)
        return w
    i = np.arange(0, n, dtype=np.float64)
    width = int(np.floor(alpha * (n - 1) / 2.0))
    n1, n2, n3 = i[0:width + 1], i[width + 1:n - width - 1], i[n - width - 1:]
    w1 = 0.5 * (1 + np.cos(np.pi * (-1 + 2.0 * n1 / alpha / (n - 1))))
    w3 = 0.5 * (1 + np.cos(np.pi * (-2.0 / alpha + 1 + 2.0 * n3 / alpha / (n - 1))))
    return np.concatenate((w1, np.ones(n2.shape), w3))


def aliasing_energy(test: NDArray, ref: NDArray, ref_mtf=None) -> AliasingResult:
    """Blur-compensated aliasing energy AE of ``test`` against a well-filtered ``ref``.

    Definition (docs/METRICS.md, "AE"), on linear luminance (:func:`luminance`):

    1. ``w = tukey(N0, 0.25) (x) tukey(N1, 0.25)`` (separable Tukey window, alpha 0.25);
    2. ``x~ = (x - sum(w x) / sum(w)) w`` for x in {t, r}; ``T = FFT2(t~)``, ``R = FFT2(r~)``;
    3. ``H = B5[T conj(R)] / (B5[|R|^2] + 1e-6 mean(B5[|R|^2]))``, B5 = 5 x 5 circular moving
       average over frequency bins (the LSI part of test as a function of ref);
    4. ``|H| <= min(4, 1.25 / |M(fx) M(fy)|)``, M = 1-D MTF of the reference's pixel filter
       (``ref_mtf``: a callable of cycles/px; default :func:`box_mtf`; pass e.g.
       ``gaussian_mtf(0.5)`` for a Gaussian-filtered reference). The phase of H is kept;
    5. ``A = T - H R``; ``AE = sum_{k!=0} |A_k|^2 / sum_{k!=0} |R_k|^2``;
       ``LSI = sum |(H - 1) R|^2 / sum |R|^2``; both also in dB (``10 log10``).

    The cap is 1.25 where the reference's filter passes everything, so a gain above 1.25
    (an exposure error, say) is not absorbed and counts as aliasing (2x gain: about -2.5 dB).
    The reference must not be box-filtered (a box reference hides box aliasing): use
    >= 64 samples per pixel with a Gaussian or Lanczos-3 filter. Report AE beside
    :func:`aliasing_floor` of the same reference.
    """
    from scipy.ndimage import uniform_filter

    t, r = _spectral_pair(test, ref, "aliasing_energy")
    n0, n1 = t.shape
    w = np.outer(tukey(n0, 0.25), tukey(n1, 0.25))
    sw = w.sum()
    T = np.fft.fft2((t - (w * t).sum() / sw) * w)
    R = np.fft.fft2((r - (w * r).sum() / sw) * w)

    def b5(x: NDArray) -> NDArray:
        if np.iscomplexobj(x):
            return uniform_filter(x.real, 5, mode="wrap") + 1j * uniform_filter(x.imag, 5, mode="wrap")
        return uniform_filter(x, 5, mode="wrap")

    pr = np.abs(R) ** 2
    den = b5(pr)
    den_mean = float(den.mean())
    if den_mean <= 0:
        raise ValueError("aliasing_energy: the reference is constant (no spectrum to compare)")
    H = b5(T * np.conj(R)) / (den + 1e-6 * den_mean)

    mtf = box_mtf if ref_mtf is None else ref_mtf
    m = np.abs(np.outer(mtf(np.fft.fftfreq(n0)), mtf(np.fft.fftfreq(n1))))
    with np.errstate(divide="ignore"):
        cap = np.minimum(4.0, np.where(m > 0, 1.25 / np.where(m > 0, m, 1.0), np.inf))
    mag = np.abs(H)
    H = np.where(mag > cap, H * (cap / np.where(mag > 0, mag, 1.0)), H)

    A = T - H * R
    nz = np.ones((n0, n1), dtype=bool)
    nz[0, 0] = False
    ref_energy = float(pr[nz].sum())
    ae = float((np.abs(A[nz]) ** 2).sum()) / ref_energy
    lsi = float((np.abs((H - 1.0) * R)[nz] ** 2).sum()) / ref_energy
    freq, prof_a = _radial_mean(np.abs(A) ** 2)
    _, prof_r = _radial_mean(pr)
    return AliasingResult(ae=ae, ae_db=_db(ae), lsi=lsi, lsi_db=_db(lsi), radial_freq=freq,
                          radial_alias=prof_a, radial_ref=prof_r,
                          residual=np.abs(np.fft.ifft2(A)), transfer=H)


def fourier_shift(img: NDArray, dx: float, dy: float) -> NDArray[np.float64]:
    """Shift an (H, W) image by (dx, dy) px (x right, y down in array order) by the Fourier
    shift theorem ``f(x - s) <-> F(w) exp(-2 pi i w s)``, on its even (mirror) extension so
    that the borders do not wrap around."""
    a = np.asarray(img, dtype=np.float64)
    n0, n1 = a.shape
    e = np.concatenate([a, a[::-1]], axis=0)
    e = np.concatenate([e, e[:, ::-1]], axis=1)
    fy = np.fft.fftfreq(2 * n0)[:, None]
    fx = np.fft.fftfreq(2 * n1)[None, :]
    s = np.fft.ifft2(np.fft.fft2(e) * np.exp(-2j * np.pi * (fx * dx + fy * dy))).real
    return s[:n0, :n1]


def aliasing_floor(ref: NDArray, shift: tuple[float, float] = (0.25, 0.25), ref_mtf=None) -> AliasingResult:
    """The null test for :func:`aliasing_energy`: the reference against itself shifted by a
    fraction of a pixel (:func:`fourier_shift`, default 1/4 px in x and in y).

    An alias-free image differs from the reference only by a shift, which the LSI fit
    should absorb; what is left is the metric's own floor. Report it beside every AE and
    treat AE within 3 dB of the floor as alias-free (docs/METRICS.md, "Null test"). The window
    is applied after the shift, so the floor grows with the shift as ``|shift|^2`` (about
    6 dB per doubling) and with the image content under the window's taper (measured at
    128^2 with a Lanczos-3 reference: edge -39 dB, checkerboard -33 dB, zone plate -24 dB).
    """
    r = luminance(ref)
    return aliasing_energy(fourier_shift(r, shift[0], shift[1]), r, ref_mtf=ref_mtf)


# ------------------------------------------------------------------------------ zone plate


def _zone_r2(n: int, ss: int) -> NDArray[np.float64]:
    c = np.arange(n)[:, None] + (np.arange(ss)[None, :] + 0.5) / ss - n / 2.0  # (n, ss)
    return (c[:, None, :, None] ** 2 + c[None, :, None, :] ** 2)  # (n, n, ss, ss)


def zone_plate(n: int, k: float | None = None, ss: int = 1) -> NDArray[np.float64]:
    """Zone plate ``I = 0.5 + 0.5 cos(pi k r^2)``, n x n, r in px from the image center,
    ``k = 1.5 / n`` by default, so the local frequency ``f = k r`` (cycles/px) reaches the
    Nyquist limit 0.5 at ``r = n / 3`` and 1.06 in the corners (docs/METRICS.md,
    "ZP-OOB"). ``ss = 1`` samples pixel centers (point sampling); ``ss = K`` averages a
    K x K ordered grid per pixel (box-filtered supersampling, K^2 samples per pixel).
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ValueError(f"zone_plate: n must be an integer >= 2, got {n!r}")
    if isinstance(ss, bool) or not isinstance(ss, (int, np.integer)) or ss < 1:
        raise ValueError(f"zone_plate: ss must be an integer >= 1, got {ss!r}")
    k = 1.5 / n if k is None else float(k)
    return (0.5 + 0.5 * np.cos(np.pi * k * _zone_r2(int(n), int(ss)))).mean(axis=(2, 3))


def zone_plate_oob(test: NDArray, k: float | None = None) -> float:
    """ZP-OOB, the zone plate stop-band residual: ``RMS over {k r > 0.7} of (t - 0.5) / 0.5``.

    ``test`` is a rendering of :func:`zone_plate` (n x n, luminance or RGB). Where the
    local frequency ``k r`` exceeds 0.7 cycles/px an ideally filtered image is flat 0.5
    (ZP-OOB 0); point sampling keeps the full-contrast aliases (about 0.71 = 1/sqrt 2).
    Source: docs/METRICS.md, "ZP-OOB".
    """
    t = luminance(test)
    if t.shape[0] != t.shape[1]:
        raise ValueError(f"zone_plate_oob: expected a square image, got {t.shape}")
    n = t.shape[0]
    k = 1.5 / n if k is None else float(k)
    r = np.sqrt(_zone_r2(n, 1)[..., 0, 0])
    band = k * r > 0.7
    if not band.any():
        raise ValueError("zone_plate_oob: no pixel has k r > 0.7 (k too small for this size)")
    return float(np.sqrt(np.mean(((t[band] - 0.5) / 0.5) ** 2)))


# ---------------------------------------------------------------------------- slanted edge


@dataclass(frozen=True)
class SFRResult:
    """Result of :func:`slanted_edge_sfr`: ``freq`` (cycles/px) and ``sfr`` (normalized to
    1 at DC), ``mtf50`` (first frequency where SFR falls to 0.5, linearly interpolated; NaN
    if it never does below 2 cycles/px), ``sfr_hi`` (energy above Nyquist over energy below),
    and the binned ``esf`` / windowed ``lsf`` on ``distance`` (bin centers, px)."""

    freq: NDArray[np.float64]
    sfr: NDArray[np.float64]
    mtf50: float
    sfr_hi: float
    distance: NDArray[np.float64]
    esf: NDArray[np.float64]
    lsf: NDArray[np.float64]


def slanted_edge_sfr(img: NDArray, angle_deg: float, center: tuple[float, float] | None = None,
                     half_width: float = 16.0, bin_width: float = 0.25) -> SFRResult:
    """Spatial frequency response of a straight edge at a known angle, ISO 12233 style.

    Geometry (docs/CONVENTIONS.md screen convention, y up, pixel (x, y) centered at (x+0.5, y+0.5),
    stored at ``img[H-1-y, x]``): the edge is the line through ``center`` (default the
    image center (W/2, H/2)) with direction ``(cos a, sin a)``, ``a = angle_deg`` from the
    +x axis; the signed distance of a pixel center is ``d = -(x-cx) sin a + (y-cy) cos a``.
    Known analytically here, so no edge fit (ISO 12233 estimates it by a line fit).

    1. ESF: mean pixel value (luminance) in ``bin_width`` (1/4 px) bins of d over
       ``|d| < half_width`` (empty bins interpolated);
    2. LSF = central-difference derivative of the ESF x Hamming window centered on the edge;
    3. ``SFR(f) = |FFT(LSF)| / |FFT(LSF)(0)|``, f = k / (M bin_width) cycles/px;
    4. ``MTF50``: first f with SFR <= 0.5; ``SFR_hi = sum_{0.5 < f <= 1} SFR^2 /
       sum_{0 < f <= 0.5} SFR^2`` (docs/METRICS.md, "SFR": point ~0.71, 2x2 ~0.16).
    The SFR is the magnitude, so the edge's polarity does not matter. The derivative's own
    response, ``cos(pi f bin_width)``, is not divided out (it is why a perfect step has
    SFR_hi ~0.72 rather than 1).
    """
    y_img = luminance(img)
    h, w = y_img.shape
    cx, cy = (w / 2.0, h / 2.0) if center is None else (float(center[0]), float(center[1]))
    a = np.deg2rad(float(angle_deg))
    px = np.arange(w)[None, :] + 0.5
    py = (h - 1 - np.arange(h))[:, None] + 0.5
    d = -(px - cx) * np.sin(a) + (py - cy) * np.cos(a)
    nb = int(round(2 * half_width / bin_width))
    if nb < 8:
        raise ValueError("slanted_edge_sfr: half_width must span at least 8 bins")
    sel = np.abs(d) < half_width
    idx = np.floor((d[sel] + half_width) / bin_width).astype(np.int64).clip(0, nb - 1)
    cnt = np.bincount(idx, minlength=nb)
    tot = np.bincount(idx, weights=y_img[sel], minlength=nb)
    dist = -half_width + (np.arange(nb) + 0.5) * bin_width
    if np.count_nonzero(cnt) < nb // 2:
        raise ValueError("slanted_edge_sfr: too few pixels near the edge (check angle and center)")
    have = cnt > 0
    esf = np.interp(dist, dist[have], tot[have] / cnt[have])
    lsf = np.gradient(esf) * np.hamming(nb)
    spec = np.abs(np.fft.rfft(lsf))
    if spec[0] <= 0:
        raise ValueError("slanted_edge_sfr: no edge found (the ESF has no step)")
    sfr = spec / spec[0]
    freq = np.fft.rfftfreq(nb, d=bin_width)
    below = np.nonzero(sfr <= 0.5)[0]
    if len(below) == 0:
        mtf50 = float("nan")
    else:
        i = int(below[0])
        f0, f1, s0, s1 = freq[i - 1], freq[i], sfr[i - 1], sfr[i]
        mtf50 = float(f0 + (s0 - 0.5) * (f1 - f0) / (s0 - s1)) if s0 != s1 else float(f1)
    lo = (freq > 0) & (freq <= 0.5 + 1e-12)
    hi = (freq > 0.5 + 1e-12) & (freq <= 1.0 + 1e-12)
    sfr_hi = float(np.sum(sfr[hi] ** 2) / np.sum(sfr[lo] ** 2))
    return SFRResult(freq=freq, sfr=sfr, mtf50=mtf50, sfr_hi=sfr_hi, distance=dist, esf=esf, lsf=lsf)


# ------------------------------------------------------------------------------ Monte Carlo


def rel_mse(v: NDArray, r: NDArray) -> float:
    """Relative MSE ``mean((v - r)^2 / (r + 0.01)^2)`` (docs/METRICS.md, "Monte Carlo
    renders"; the 0.01 keeps dark pixels from dominating).

    >>> round(rel_mse(np.array([1.01]), np.array([0.99])), 12)
    0.0004
    """
    v = np.asarray(v, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    if v.shape != r.shape:
        raise ValueError(f"rel_mse: shapes differ: {v.shape} vs {r.shape}")
    return float(np.mean((v - r) ** 2 / (r + 0.01) ** 2))


@dataclass(frozen=True)
class ZTestResult:
    """Result of :func:`z_test`: ``pass_fraction`` of pixel tests passed, ``passed`` (the
    verdict, pass_fraction >= ``required``), the per-pixel ``z`` and ``p_value`` images and
    the Sidak-corrected per-pixel ``significance``."""

    pass_fraction: float
    passed: bool
    required: float
    significance: float
    z: NDArray[np.float64]
    p_value: NDArray[np.float64]


def z_test(mean: NDArray, ref: NDArray, var: NDArray, spp: int, alpha: float = 0.01,
           required: float = 0.9975, var_floor: float = 1e-4) -> ZTestResult:
    """Per-pixel two-sided Z-test of a Monte Carlo estimate against a reference (Mitsuba 3's
    render tests; docs/METRICS.md).

    ``z = |mean - ref| sqrt(spp / max(var, var_floor))`` with ``var`` the per-sample variance
    (the estimator's variance is var / spp; Mitsuba floors it at 1e-4), ``p = 2 (1 - Phi(z))``.
    Sidak correction over the n values tested: a value passes if
    ``p > 1 - (1 - alpha)^(1/n)``; the image passes if at least ``required`` (99.75 %) of
    them do. Arrays of any shape (H x W or H x W x 3: every channel is a test).
    """
    from scipy.special import ndtr

    m = np.asarray(mean, dtype=np.float64)
    r = np.asarray(ref, dtype=np.float64)
    v = np.asarray(var, dtype=np.float64)
    if m.shape != r.shape or m.shape != v.shape:
        raise ValueError(f"z_test: mean, ref, var shapes differ: {m.shape}, {r.shape}, {v.shape}")
    if m.size == 0:
        raise ValueError("z_test: empty images")
    if not (isinstance(spp, (int, np.integer)) and spp >= 1):
        raise ValueError(f"z_test: spp must be an integer >= 1, got {spp!r}")
    if not 0 < alpha < 1:
        raise ValueError(f"z_test: alpha must be in (0, 1), got {alpha!r}")
    z = np.abs(m - r) * np.sqrt(spp / np.maximum(v, var_floor))
    p = 2.0 * (1.0 - ndtr(z))
    sig = 1.0 - (1.0 - alpha) ** (1.0 / m.size)
    frac = float(np.mean(p > sig))
    return ZTestResult(pass_fraction=frac, passed=frac >= required, required=required,
                       significance=float(sig), z=z, p_value=p)


# ------------------------------------------------------------------------- masks, FLIP


def shadow_iou(a: NDArray, b: NDArray) -> float:
    """Intersection over union ``|a & b| / |a | b|`` of two boolean masks (1.0 when both
    are empty: they agree). Jaccard (1901) index, used for shadow masks.

    >>> shadow_iou(np.array([1, 1, 0], bool), np.array([0, 1, 1], bool))
    0.3333333333333333
    """
    a = np.asarray(a, dtype=bool)
    b = np.asarray(b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"shadow_iou: shapes differ: {a.shape} vs {b.shape}")
    union = int(np.count_nonzero(a | b))
    return 1.0 if union == 0 else int(np.count_nonzero(a & b)) / union


def flip(test: NDArray, ref: NDArray, ppd: float = 67.0) -> tuple[float, NDArray[np.float32]]:
    """NVIDIA FLIP (Andersson et al. 2020), LDR, on sRGB-encoded values: ``(mean, error map)``.

    Linear inputs (H x W x 3, or H x W gray) are encoded with :func:`srgb_encode` (clipped
    to [0, 1]) and passed as ``flip_evaluator.evaluate(reference, test, "LDR",
    inputsRGB=True, applyMagma=False, parameters={"ppd": ppd})`` (reference first, per the
    package's docstring). The error map is (H, W) in [0, 1]; 0 means identical.
    """
    import flip_evaluator

    def prep(x: NDArray) -> NDArray[np.float32]:
        x = np.asarray(x, dtype=np.float64)
        if x.ndim == 2:
            x = np.repeat(x[..., None], 3, axis=-1)
        if x.ndim != 3 or x.shape[-1] != 3:
            raise ValueError(f"flip: expected (H, W) or (H, W, 3), got shape {x.shape}")
        return np.ascontiguousarray(srgb_encode(x), dtype=np.float32)

    t, r = prep(test), prep(ref)
    if t.shape != r.shape:
        raise ValueError(f"flip: shapes differ: {t.shape} vs {r.shape}")
    err, mean, _ = flip_evaluator.evaluate(r, t, "LDR", inputsRGB=True, applyMagma=False,
                                           computeMeanError=True, parameters={"ppd": float(ppd)})
    return float(mean), np.asarray(err, dtype=np.float32).reshape(t.shape[:2])


@dataclass(frozen=True)
class CoverageComparison:
    """Result of :func:`coverage_compare`: pixel counts ``missing`` (reference fully
    covered, test not), ``unexpected`` (reference empty, test covered), ``edge_tolerated``
    (partial pixels where test and reference disagree), ``passed`` (no errors) and the
    RGB ``error_image`` (H, W, 3): missing red, unexpected blue, tolerated edge yellow,
    agreeing covered pixels gray, agreeing empty pixels black."""

    missing: int
    unexpected: int
    edge_tolerated: int
    passed: bool
    error_image: NDArray[np.float64]


def partial_coverage(analytic: NDArray, eps: float = 1e-9) -> NDArray[np.bool_]:
    """Pixels a primitive covers only partially: ``eps < area < 1 - eps``, from an exact
    per-pixel area image (``oracle.raster.analytic_coverage``, summed over the triangles
    of a mesh so that pixels on a shared interior edge count as fully covered)."""
    c = np.asarray(analytic, dtype=np.float64)
    return (c > eps) & (c < 1.0 - eps)


def coverage_compare(test_mask: NDArray, ref_mask: NDArray, ref_partial: NDArray) -> CoverageComparison:
    """dEQP-style coverage check (VK-GL-CTS tcuRasterizationVerifier).

    Each pixel is classified by the true primitive: full (``ref_mask`` and not partial),
    none (not ``ref_mask`` and not partial) or partial (``ref_partial``, e.g.
    :func:`partial_coverage` of ``analytic_coverage``). On partial pixels either answer is
    accepted (counted in ``edge_tolerated`` when it differs from ``ref_mask``); a test
    pixel off on a full pixel is ``missing``, on on an empty one ``unexpected``, and either
    is an error. Pixels on an edge shared by two triangles are full in the union, so a
    crack or a double-hit there is an error.
    """
    t = np.asarray(test_mask, dtype=bool)
    r = np.asarray(ref_mask, dtype=bool)
    p = np.asarray(ref_partial, dtype=bool)
    if not (t.shape == r.shape == p.shape) or t.ndim != 2:
        raise ValueError(f"coverage_compare: expected three (H, W) masks, got {t.shape}, {r.shape}, {p.shape}")
    full = r & ~p
    none = ~r & ~p
    missing = full & ~t
    unexpected = none & t
    tolerated = p & (t != r)
    img = np.zeros(t.shape + (3,))
    img[t & r] = 0.35
    img[tolerated] = (1.0, 1.0, 0.0)
    img[missing] = (1.0, 0.0, 0.0)
    img[unexpected] = (0.0, 0.0, 1.0)
    nm, nu = int(np.count_nonzero(missing)), int(np.count_nonzero(unexpected))
    return CoverageComparison(missing=nm, unexpected=nu, edge_tolerated=int(np.count_nonzero(tolerated)),
                              passed=nm == 0 and nu == 0, error_image=img)
