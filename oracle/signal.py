"""Signals: seed "Sampling", "Fourier transform", "Filtering", "Convolution", "Aliasing".

The seed's chain of ideas, one function each:

* sampling discretizes a function (:func:`sample_function`, :func:`sample_function_2d`);
* the Fourier transform ``F(w) = int f(x) e^{-2 pi i w x} dx`` moves a signal to the
  frequency domain (:func:`fourier_transform`, the DFT with the seed's sign, and
  :func:`fourier_transform_continuous`, the Riemann sum of the seed's integral);
* filtering is convolution with a kernel (:func:`convolve`, :func:`convolve2d`,
  :func:`box_kernel`, :func:`gaussian_kernel`, :func:`lanczos_kernel`), and by the
  convolution theorem equally a product of spectra (:func:`convolve_fft`);
* undersampling makes two frequencies indistinguishable, "aliases"
  (:func:`alias_frequency`, :func:`are_aliases`, :func:`alias_demo`).

Frequencies are in cycles per unit of the sample spacing (cycles per sample when the
spacing is 1). Arrays are float64 (complex128 for spectra). Bad input raises
``ValueError`` naming the argument and the accepted range.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

_MODES = ("valid", "same", "full")


def _finite(x: ArrayLike, name: str, dtype: type = np.float64) -> NDArray:
    a = np.asarray(x, dtype=dtype)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: values must be finite")
    return a


def _positive_int(n: object, name: str, minimum: int = 1) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {n!r}")
    return int(n)


def _positive(x: object, name: str) -> float:
    try:
        v = float(x)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a finite number > 0, got {x!r}") from None
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name}: expected a finite number > 0, got {x!r}")
    return v


def _mode(mode: str) -> str:
    if mode not in _MODES:
        raise ValueError(f"mode: expected one of {', '.join(_MODES)}, got {mode!r}")
    return mode


# --------------------------------------------------------------------------- sampling


def sample_function(
    f: Callable[[Array], ArrayLike], n: int, rate: float = 1.0, start: float = 0.0
) -> tuple[Array, Array]:
    """Sample ``f`` at ``n`` points ``x_k = start + k / rate``: seed "Sampling: discretize
    a function" ("Ex. sampling a sine wave").

    ``f`` is called once with the array of positions (it must be vectorized). Returns
    ``(x, f(x))``. ``rate`` is samples per unit (the sampling frequency ``fs``).

    >>> x, y = sample_function(lambda x: np.sin(2 * np.pi * 0.25 * x), 4)
    >>> x.tolist(), np.round(y, 12).tolist()
    ([0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, -1.0])
    """
    n = _positive_int(n, "n")
    rate = _positive(rate, "rate")
    start = float(_finite(start, "start"))
    x = start + np.arange(n, dtype=np.float64) / rate
    y = np.broadcast_to(np.asarray(f(x), dtype=np.float64), x.shape).copy()
    return x, y


def sample_function_2d(
    f: Callable[[Array, Array], ArrayLike], width: int, height: int
) -> Array:
    """Sample ``f(x, y)`` at pixel centers, seed "2D Sampling":
    ``image[x, y] = f(x + 0.5, y + 0.5)`` for ``0 <= x < width``, ``0 <= y < height``.

    Screen y is up (seed "Screen"); the result is stored image-style, row 0 at the top,
    so sample ``(x, y)`` is ``img[height - 1 - y, x]`` (docs/CONVENTIONS.md, "Viewport, pixels and images").

    >>> sample_function_2d(lambda x, y: 10 * y + x, 3, 2).tolist()
    [[15.5, 16.5, 17.5], [5.5, 6.5, 7.5]]
    """
    width = _positive_int(width, "width")
    height = _positive_int(height, "height")
    xs = np.arange(width, dtype=np.float64) + 0.5
    ys = np.arange(height - 1, -1, -1, dtype=np.float64) + 0.5
    gx, gy = np.meshgrid(xs, ys, indexing="xy")
    return np.broadcast_to(np.asarray(f(gx, gy), dtype=np.float64), gx.shape).copy()


# ------------------------------------------------------------------------ convolution


def convolve(signal: ArrayLike, kernel: ArrayLike, mode: str = "valid") -> Array:
    """Discrete 1-D convolution ``(x * k)[n] = sum_j k[j] x[n - j]``, seed "Convolution".

    ``mode="valid"`` (default) keeps only outputs where the kernel lies inside the
    signal, as in the seed's worked example (length ``len(x) - len(k) + 1``); ``"full"``
    and ``"same"`` (centered, length ``len(x)``) treat the signal as zero outside.
    Convolution flips the kernel; the seed's kernel is symmetric, so each output is also
    the seed's weighted average of a window ("1/4 x 3 + 1/2 x 5 + 1/4 x 3 = 4").
    Computed tap by tap (vectorized over the signal); :func:`convolve_literal` is the
    per-output double loop.

    >>> convolve([1, 3, 5, 3, 7], [1/4, 1/2, 1/4]).tolist()
    [3.0, 4.0, 4.5]
    """
    x = _finite(signal, "signal")
    k = _finite(kernel, "kernel")
    mode = _mode(mode)
    if x.ndim != 1 or x.size == 0:
        raise ValueError(f"signal: expected a non-empty 1-D array, got shape {x.shape}")
    if k.ndim != 1 or k.size == 0:
        raise ValueError(f"kernel: expected a non-empty 1-D array, got shape {k.shape}")
    n, m = x.size, k.size
    if mode == "valid" and m > n:
        raise ValueError(f"kernel: mode 'valid' needs len(kernel) <= len(signal) = {n}, got {m}")
    full = np.zeros(n + m - 1)
    for j in range(m):
        full[j : j + n] += k[j] * x
    return _crop(full, n, m, mode)


def _crop(full: NDArray, n: int, m: int, mode: str, axis: int = 0) -> NDArray:
    if mode == "full":
        return full
    start = m - 1 if mode == "valid" else (m - 1) // 2
    length = n - m + 1 if mode == "valid" else n
    return np.take(full, np.arange(start, start + length), axis=axis)


def convolve_literal(signal: ArrayLike, kernel: ArrayLike) -> Array:
    """The seed's worked example written out: for each position where the whole kernel
    fits, ``y[i] = sum_j k[j] x[i + K - 1 - j]`` (the VALID part, plain Python loops).

    Slow; kept beside :func:`convolve` as the literal form the fast one is tested against.

    >>> convolve_literal([1, 3, 5, 3, 7], [0.25, 0.5, 0.25]).tolist()
    [3.0, 4.0, 4.5]
    """
    x = _finite(signal, "signal").ravel().tolist()
    k = _finite(kernel, "kernel").ravel().tolist()
    if not k or len(k) > len(x):
        raise ValueError("kernel: expected 1 <= len(kernel) <= len(signal)")
    m = len(k)
    out = []
    for i in range(len(x) - m + 1):
        acc = 0.0
        for j in range(m):
            acc += k[j] * x[i + m - 1 - j]
        out.append(acc)
    return np.array(out, dtype=np.float64)


def convolve2d(image: ArrayLike, kernel: ArrayLike, mode: str = "valid") -> Array:
    """2-D convolution ``(I * k)[r, c] = sum_{a,b} k[a, b] I[r - a, c - b]``.

    Seed "Antialiasing by averaging values in pixel area: convolve f(x, y) by a 1-pixel
    box-blur". ``image`` is (H, W) or (H, W, C) (the kernel is applied to each channel);
    ``kernel`` is (kh, kw). Modes as in :func:`convolve`, per axis (zero outside the
    image for ``"same"`` and ``"full"``). Computed tap by tap over the kernel.
    """
    img = _finite(image, "image")
    k = _finite(kernel, "kernel")
    mode = _mode(mode)
    if img.ndim not in (2, 3) or 0 in img.shape:
        raise ValueError(f"image: expected a non-empty (H, W) or (H, W, C) array, got {img.shape}")
    if k.ndim != 2 or k.size == 0:
        raise ValueError(f"kernel: expected a non-empty 2-D array, got shape {k.shape}")
    h, w = img.shape[:2]
    kh, kw = k.shape
    if mode == "valid" and (kh > h or kw > w):
        raise ValueError(f"kernel: mode 'valid' needs a kernel no larger than the image {h}x{w}")
    full = np.zeros((h + kh - 1, w + kw - 1) + img.shape[2:])
    for a in range(kh):
        for b in range(kw):
            if k[a, b] != 0.0:
                full[a : a + h, b : b + w] += k[a, b] * img
    out = _crop(full, h, kh, mode, axis=0)
    return _crop(out, w, kw, mode, axis=1)


def convolve_separable(
    image: ArrayLike, kernel_x: ArrayLike, kernel_y: ArrayLike | None = None, mode: str = "valid"
) -> Array:
    """Separable 2-D convolution: 1-D ``kernel_x`` along rows, then ``kernel_y`` (default:
    the same kernel) along columns; equals :func:`convolve2d` with
    ``np.outer(kernel_y, kernel_x)``.
    """
    kx = _finite(kernel_x, "kernel_x")
    ky = kx if kernel_y is None else _finite(kernel_y, "kernel_y")
    if kx.ndim != 1 or ky.ndim != 1:
        raise ValueError("kernel_x, kernel_y: expected 1-D kernels")
    out = convolve2d(image, kx[None, :], mode)
    return convolve2d(out, ky[:, None], mode)


def convolve_circular(signal: ArrayLike, kernel: ArrayLike) -> Array:
    """Circular (periodic) convolution ``y[n] = sum_m k[m] x[(n - m) mod N]``, per axis.

    The spatial-domain side of the seed's convolution theorem for sampled, periodic
    signals. ``kernel`` has the signal's number of axes and is no larger along any of
    them; its index 0 is the origin (the DFT convention). Tap by tap with ``np.roll``.
    """
    x = _finite(signal, "signal")
    k = _finite(kernel, "kernel")
    if x.ndim == 0 or k.ndim != x.ndim or any(a > b for a, b in zip(k.shape, x.shape, strict=True)):
        raise ValueError(
            f"kernel: expected {x.ndim} axes no longer than the signal's {x.shape}, got {k.shape}"
        )
    out = np.zeros_like(x)
    axes = tuple(range(x.ndim))
    for idx in np.ndindex(*k.shape):
        if k[idx] != 0.0:
            out += k[idx] * np.roll(x, idx, axis=axes)
    return out


def convolve_fft(signal: ArrayLike, kernel: ArrayLike, mode: str = "circular") -> Array:
    """Convolution by the convolution theorem, seed "Option 2: transform to frequency
    domain (FT), multiply by Fourier transform of convolution kernel, and transform back
    (IFT)".

    ``mode="circular"``: ``IDFT(DFT(x) DFT(k))`` with the kernel zero-padded to the
    signal's shape, equal to :func:`convolve_circular`. ``"full"``, ``"same"``,
    ``"valid"``: zero-pad both to ``N + K - 1`` per axis first, which makes the circular
    product a linear convolution, equal to :func:`convolve` / :func:`convolve2d`.
    """
    x = _finite(signal, "signal")
    k = _finite(kernel, "kernel")
    if x.ndim == 0 or k.ndim != x.ndim:
        raise ValueError(f"kernel: expected {x.ndim} axes, got shape {k.shape}")
    if mode == "circular":
        if any(a > b for a, b in zip(k.shape, x.shape, strict=True)):
            raise ValueError(f"kernel: must be no larger than the signal {x.shape}")
        shape = x.shape
    else:
        if mode not in _MODES:
            raise ValueError(
                f"mode: expected 'circular', 'valid', 'same' or 'full', got {mode!r}"
            )
        if mode == "valid" and any(a > b for a, b in zip(k.shape, x.shape, strict=True)):
            raise ValueError(f"kernel: mode 'valid' needs a kernel no larger than {x.shape}")
        shape = tuple(a + b - 1 for a, b in zip(x.shape, k.shape, strict=True))
    axes = tuple(range(x.ndim))
    fx = np.fft.fftn(x, s=shape, axes=axes)
    fk = np.fft.fftn(k, s=shape, axes=axes)
    out = np.real(np.fft.ifftn(fx * fk, axes=axes))
    if mode == "circular":
        return out
    for axis, (n, m) in enumerate(zip(x.shape, k.shape, strict=True)):
        out = _crop(out, n, m, mode, axis=axis)
    return out


# ---------------------------------------------------------------------------- kernels


def _nd(k: Array, ndim: int) -> Array:
    if ndim == 1:
        return k
    if ndim == 2:
        return np.outer(k, k)
    raise ValueError(f"ndim: expected 1 or 2, got {ndim!r}")


def box_kernel(width: int, ndim: int = 1) -> Array:
    """Box filter of ``width`` taps, each ``1 / width`` (seed "Filtering: averaging";
    "more bigger the box filter is, more lower the frequency be filtered").

    ``ndim=2`` gives the separable ``width x width`` box ``outer(k, k)``. Sums to 1.

    >>> box_kernel(4).tolist()
    [0.25, 0.25, 0.25, 0.25]
    """
    width = _positive_int(width, "width")
    return _nd(np.full(width, 1.0 / width), ndim)


def gaussian_kernel(sigma: float, radius: int | None = None, ndim: int = 1) -> Array:
    """Sampled Gaussian ``exp(-k^2 / (2 sigma^2))`` at integer taps ``k = -r..r``,
    normalized to sum 1. ``radius`` defaults to ``ceil(3 sigma)``. ``ndim=2``: separable.
    """
    sigma = _positive(sigma, "sigma")
    r = int(np.ceil(3.0 * sigma)) if radius is None else _positive_int(radius, "radius", 0)
    k = np.arange(-r, r + 1, dtype=np.float64)
    g = np.exp(-(k * k) / (2.0 * sigma * sigma))
    return _nd(g / g.sum(), ndim)


def lanczos(x: ArrayLike, a: int = 3) -> Array:
    """The Lanczos-a window: ``L(x) = sinc(x) sinc(x / a)`` for ``|x| < a``, else 0, with
    the normalized ``sinc(x) = sin(pi x) / (pi x)``, ``sinc(0) = 1``. Exactly 0 at nonzero
    integers (where ``sin(pi x)`` rounds to ~1e-16 instead).

    >>> lanczos([0.0, 1.0, 3.0]).tolist()
    [1.0, 0.0, 0.0]
    """
    a = _positive_int(a, "a")
    xs = _finite(x, "x")
    inside = (np.abs(xs) < a) & ((xs != np.round(xs)) | (xs == 0))
    return np.where(inside, np.sinc(xs) * np.sinc(xs / a), 0.0)


def lanczos_kernel(a: int = 3, scale: float = 1.0, ndim: int = 1) -> Array:
    """Lanczos-a windowed-sinc filter for resampling by ``scale`` (>= 1 to minify):
    taps ``L(k / scale)`` at integers ``|k| < a * scale``, normalized to sum 1.

    At ``scale = 1`` the kernel is the unit impulse, since ``sinc`` vanishes at nonzero
    integers (Lanczos interpolates). ``ndim=2``: separable.
    """
    a = _positive_int(a, "a")
    scale = _positive(scale, "scale")
    r = int(np.ceil(a * scale)) - 1
    k = np.arange(-r, r + 1, dtype=np.float64)
    w = lanczos(k / scale, a)
    return _nd(w / w.sum(), ndim)


# ------------------------------------------------------------------- Fourier transform


def fourier_transform(f: ArrayLike, axes: Sequence[int] | None = None) -> CArray:
    """Discrete Fourier transform with the seed's sign, seed "Fourier transform":
    ``F[k] = sum_n f[n] e^{-2 pi i k n / N}`` over each axis in ``axes`` (default: all).

    The discrete form of ``F(w) = int f(x) e^{-2 pi i w x} dx`` with ``x = n`` and
    ``w = k / N`` (cycles per sample); unnormalized forward, ``1/N`` on the inverse.
    Computed by FFT; :func:`dft_literal` is the O(N^2) sum.

    >>> np.round(fourier_transform([1, 0, -1, 0]).real, 12).tolist()
    [0.0, 2.0, 0.0, 2.0]
    """
    a = _finite(f, "f", np.complex128)
    if a.ndim == 0:
        raise ValueError("f: expected an array with at least one axis")
    return np.fft.fftn(a, axes=axes)


def inverse_fourier_transform(F: ArrayLike, axes: Sequence[int] | None = None) -> CArray:
    """Inverse DFT, seed "Inverse transform": ``f[n] = (1/N) sum_k F[k] e^{+2 pi i k n / N}``."""
    a = _finite(F, "F", np.complex128)
    if a.ndim == 0:
        raise ValueError("F: expected an array with at least one axis")
    return np.fft.ifftn(a, axes=axes)


def dft_matrix(n: int) -> CArray:
    """The DFT matrix ``W[k, m] = e^{-2 pi i k m / n}`` (``F = W @ f``)."""
    n = _positive_int(n, "n")
    k = np.arange(n)
    return np.exp(-2j * np.pi * np.outer(k, k) / n)


def dft_literal(f: ArrayLike) -> CArray:
    """The 1-D DFT as the literal sum ``F[k] = sum_n f[n] e^{-2 pi i k n / N}``
    (``dft_matrix(N) @ f``); kept beside :func:`fourier_transform` to test the FFT."""
    a = _finite(f, "f", np.complex128)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"f: expected a non-empty 1-D array, got shape {a.shape}")
    return dft_matrix(a.size) @ a


def fourier_frequencies(n: int, spacing: float = 1.0) -> Array:
    """Frequencies ``w_k`` (cycles per unit) of the DFT bins of ``n`` samples ``spacing``
    apart: ``k / (n spacing)`` for ``k < n/2``, negative above (numpy's ``fftfreq``)."""
    n = _positive_int(n, "n")
    return np.fft.fftfreq(n, d=_positive(spacing, "spacing"))


def fourier_transform_continuous(
    samples: ArrayLike, spacing: float = 1.0, start: float = 0.0
) -> tuple[Array, CArray]:
    """The seed's integral ``F(w) = int f(x) e^{-2 pi i w x} dx`` by a Riemann sum over
    samples ``f(start + n spacing)``, at the DFT frequencies ``w_k``:

    ``F(w_k) ~ spacing * e^{-2 pi i w_k start} * DFT(f)[k]``. Accurate when ``f`` is
    negligible outside the sampled interval and varies slowly on the scale of
    ``spacing`` (e.g. ``e^{-pi x^2}``, which is its own transform). Returns ``(w, F)``.
    """
    a = _finite(samples, "samples", np.complex128)
    if a.ndim != 1 or a.size == 0:
        raise ValueError(f"samples: expected a non-empty 1-D array, got shape {a.shape}")
    d = _positive(spacing, "spacing")
    x0 = float(_finite(start, "start"))
    w = np.fft.fftfreq(a.size, d=d)
    return w, d * np.exp(-2j * np.pi * w * x0) * np.fft.fft(a)


def magnitude_spectrum(x: ArrayLike, centered: bool = True) -> Array:
    """``|F|`` of a sampled signal or image over all its axes; ``centered`` moves the zero
    frequency to index ``N // 2`` of each axis (``fftshift``), as spectra are drawn in the
    seed's "Sampling = repeating frequency contents" figures."""
    mag = np.abs(fourier_transform(x))
    return np.fft.fftshift(mag) if centered else mag


def radial_profile(spectrum: ArrayLike) -> tuple[Array, Array]:
    """Mean of a centered 2-D spectrum over rings of equal radial frequency.

    ``spectrum`` is (H, W) as returned by :func:`magnitude_spectrum` (``centered=True``).
    Bin ``b`` collects the bins whose frequency ``sqrt(fx^2 + fy^2)`` (cycles per sample)
    rounds to ``b / N``, ``N = min(H, W)``, for ``b = 0 .. N // 2`` (up to Nyquist; the
    corners beyond are dropped). Returns ``(frequency, mean)``; empty rings are 0.
    """
    sp = _finite(spectrum, "spectrum")
    if sp.ndim != 2 or 0 in sp.shape:
        raise ValueError(f"spectrum: expected a non-empty 2-D array, got shape {sp.shape}")
    h, w = sp.shape
    n = min(h, w)
    fy = np.fft.fftshift(np.fft.fftfreq(h))
    fx = np.fft.fftshift(np.fft.fftfreq(w))
    r = np.hypot(fy[:, None], fx[None, :])
    b = np.rint(r * n).astype(np.int64)
    nb = n // 2 + 1
    keep = b < nb
    sums = np.bincount(b[keep], weights=sp[keep], minlength=nb)
    counts = np.bincount(b[keep], minlength=nb)
    mean = np.divide(sums, counts, out=np.zeros(nb), where=counts > 0)
    return np.arange(nb) / n, mean


# --------------------------------------------------------------------------- aliasing


def alias_frequency(f: ArrayLike, fs: ArrayLike) -> Array:
    """The frequency a sinusoid of frequency ``f`` appears at when sampled at rate ``fs``,
    seed "Undersampling creates frequency aliases": ``|f - fs * round(f / fs)|``, in
    ``[0, fs / 2]`` (folding about multiples of the Nyquist frequency ``fs / 2``).

    Sampling replicates the spectrum at multiples of ``fs`` (seed "Sampling = repeating
    frequency contents"), and a real sinusoid's spectrum has lines at ``+-f``; the one
    replica that lands in ``[0, fs/2]`` is what the samples show.

    >>> round(float(alias_frequency(0.9, 1.0)), 12)
    0.1
    """
    fr = _finite(f, "f")
    rate = _finite(fs, "fs")
    if np.any(rate <= 0):
        raise ValueError("fs: sampling rate must be > 0")
    return np.abs(fr - rate * np.round(fr / rate))


def are_aliases(f1: ArrayLike, f2: ArrayLike, fs: ArrayLike, tol: float = 1e-9) -> NDArray:
    """Whether ``f1`` and ``f2`` are aliases at rate ``fs`` (seed: "two frequencies that
    are indistinguishable at a given sampling rate are called aliases"): their folded
    frequencies agree to ``tol * fs``. True exactly when ``f1 = +-f2 (mod fs)``."""
    rate = _finite(fs, "fs")
    return np.abs(alias_frequency(f1, rate) - alias_frequency(f2, rate)) <= tol * rate


class AliasDemo(NamedTuple):
    """Samples of two cosines at the same instants (see :func:`alias_demo`)."""

    t: Array
    a: Array
    b: Array
    max_difference: float


def alias_demo(f1: float, f2: float, fs: float, n: int = 16, phase: float = 0.0) -> AliasDemo:
    """Sample ``cos(2 pi f t + phase)`` for ``f = f1`` and ``f = f2`` at ``t = k / fs``,
    ``k < n``, and report the largest difference between the two sample sequences.

    A demonstration of the seed's "samples erroneously appear to be from a
    low-frequency signal": ``alias_demo(0.9, 0.1, 1.0)`` gives two identical sequences
    (difference ~1e-15). With ``phase = 0`` the difference vanishes exactly when
    :func:`are_aliases` holds; with a sine (``phase = -pi/2``) the ``f2 = fs - f1``
    alias comes out negated (the folded line has the opposite sign).
    """
    fs = _positive(fs, "fs")
    n = _positive_int(n, "n")
    f1v, f2v, ph = (float(_finite(v, name)) for v, name in ((f1, "f1"), (f2, "f2"), (phase, "phase")))
    t = np.arange(n, dtype=np.float64) / fs
    a = np.cos(2 * np.pi * f1v * t + ph)
    b = np.cos(2 * np.pi * f2v * t + ph)
    return AliasDemo(t, a, b, float(np.max(np.abs(a - b))))


def resample_matrix(n_out: int, factor: int, filt: str = "lanczos3", sigma: float = 0.5) -> Array:
    """Weights (n_out, n_out * factor) that filter and downsample one axis by ``factor``.

    Seed "Antialiasing: blurring (pre-filtering) before sampling": sample ``k`` of the fine
    grid sits at ``(k + 1/2) / factor`` output pixels; output pixel ``i`` (center ``i + 1/2``)
    takes ``w(d)`` with ``d`` the distance in output pixels, ``w`` Lanczos-3
    (:func:`lanczos`) or a Gaussian of ``sigma`` output pixels, each row renormalized over
    the samples inside the image (so borders keep their level). Apply as ``R @ img @ R^T``.
    """
    n_out = _positive_int(n_out, "n_out")
    factor = _positive_int(factor, "factor")
    centers = np.arange(n_out) + 0.5
    fine = (np.arange(n_out * factor) + 0.5) / factor
    d = centers[:, None] - fine[None, :]
    if filt == "lanczos3":
        w = lanczos(d, 3)
    elif filt == "gaussian":
        w = np.exp(-(d * d) / (2.0 * _positive(sigma, "sigma") ** 2))
        w[np.abs(d) > 4 * sigma] = 0.0
    elif filt == "box":
        w = (np.abs(d) < 0.5).astype(np.float64)
    else:
        raise ValueError(f"filt: expected lanczos3, gaussian or box, got {filt!r}")
    return w / w.sum(axis=1, keepdims=True)


def downsample_filtered(image: ArrayLike, factor: int, filt: str = "lanczos3", sigma: float = 0.5) -> Array:
    """Filter and downsample an (H f, W f[, C]) image by ``factor`` (:func:`resample_matrix`)."""
    img = _finite(image, "image")
    h, w = img.shape[0] // factor, img.shape[1] // factor
    if img.shape[0] != h * factor or img.shape[1] != w * factor:
        raise ValueError(f"image: sides must be multiples of factor {factor}, got {img.shape[:2]}")
    ry, rx = resample_matrix(h, factor, filt, sigma), resample_matrix(w, factor, filt, sigma)
    # two matrix products, rows then columns (one einsum over both would be O(h w H W))
    tmp = np.tensordot(ry, img, axes=([1], [0]))  # (h, W, ...)
    return np.moveaxis(np.tensordot(rx, tmp, axes=([1], [1])), 0, 1)  # (h, w, ...)
