"""The images of one scene page (run in worker processes by :func:`conformance.report.build`).

Each pair is compared with the reference it was judged against: the scene's golden, or,
when its result names a ``reference_frame`` (a live oracle render for the renderer's
declared conventions, ``frames/<scene>/<renderer>.reference.npz``), that frame.
Per renderer with a saved frame: its image, the error heat map ``|renderer - reference|``,
the FLIP map (:func:`conformance.judging.metrics.flip`, LDR on sRGB), the dEQP-style coverage
error mask (:func:`conformance.judging.metrics.coverage_compare`), a relative depth error map when
the scene checks depth, and for aliasing scenes the aliasing residual; per aliasing scene
the radially averaged spectra with the golden's null-test floor. Nothing here raises for
bad input: what cannot be drawn becomes a note on the page.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from conformance.report import TARGET_PX, frame_names, slug
from conformance.report import images as im

#: Colors of the coverage classes (index = class code, see _coverage_classes).
_COVERAGE_PALETTE = np.array([(0, 0, 0), (89, 89, 89), (255, 255, 0), (0, 0, 255), (255, 0, 0)], np.uint8)
COLORBARS = {"inferno": "cmap_inferno.png", "magma": "cmap_magma.png", "viridis": "cmap_viridis.png"}


def write_colorbars(img_dir: Path) -> None:
    for cmap, name in COLORBARS.items():
        im.write_png(img_dir / name, im.colorbar(cmap, 256, 1))


def _read(path: Path):
    from conformance import golden

    return golden.read_frame(path)


def _frame_path(out: Path, scene: str, file_bases: list[str]) -> Path | None:
    """Where the runner saved a frame (``frames/<scene>/<renderer>.npz``), if it is there
    and inside ``frames/`` (names are not trusted to be safe paths)."""
    base = (out / "frames").resolve()
    for d in dict.fromkeys([*frame_names(scene), slug(scene)]):
        for f in file_bases:
            try:
                p = (out / "frames" / d / f"{f}.npz").resolve()
                if base in p.parents and p.is_file():
                    return p
            except (OSError, ValueError):
                continue
    return None


def own_reference_path(out: Path, rel: Any) -> Path | None:
    """The file a result's ``reference_frame`` names (relative to the output folder), if it
    is a file inside ``frames/`` (results are not trusted to hold safe paths)."""
    if not isinstance(rel, str) or not rel.endswith(".npz"):
        return None
    try:
        base = (out / "frames").resolve()
        p = (out / rel).resolve()
        return p if base in p.parents and p.is_file() else None
    except (OSError, ValueError):
        return None


def _coverage_classes(img: np.ndarray) -> np.ndarray:
    """coverage_compare's error image -> class codes 0 empty, 1 both, 2 edge, 3 unexpected, 4 missing
    (ordered by importance, so max-pooling keeps the worst class of a block)."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    cls = np.zeros(img.shape[:2], np.uint8)
    cls[(r > 0.2) & (r < 0.5)] = 1
    cls[(r > 0.9) & (g > 0.9)] = 2
    cls[(b > 0.9) & (r < 0.1)] = 3
    cls[(r > 0.9) & (g < 0.1)] = 4
    return cls


class _Scene:
    def __init__(self, job: dict) -> None:
        self.job = job
        self.out = Path(job["out"])
        self.dir = Path(job["img_dir"])
        self.src = f"../images/{job['slug']}/"
        self.notes: list[str] = []
        self.warnings: list[str] = []
        self.size: tuple[int, int] | None = None  # (w, h) of the frames
        self.k = 1
        self.residual_max = 0.0

    def fig(self, kind: str, name: str, img: np.ndarray, alt: str, caption: str, **extra) -> dict:
        im.write_png(self.dir / name, img)
        h, w = self.size[1], self.size[0]
        return {"kind": kind, "src": self.src + name, "alt": alt, "caption": caption, "w": w, "h": h, **extra}


def _fmt(x: float) -> str:
    if not math.isfinite(x):
        return "inf" if x > 0 else ("-inf" if x < 0 else "NaN")
    return f"{x:.3g}"


def _db(x: float) -> str:
    return "-inf dB" if x == -math.inf else f"{x:.1f} dB"


def scene_assets(job: dict) -> dict:
    """Write the images of one scene and return what its page shows of them."""
    sc = _Scene(job)
    sc.dir.mkdir(parents=True, exist_ok=True)
    res: dict[str, Any] = {"golden": None, "strip": [], "entries": {}, "spectra": None, "notes": sc.notes,
                           "warnings": sc.warnings, "zoom": 1, "w": None, "h": None, "aliasing": job["aliasing"],
                           "reduced": 1}
    try:
        _scene(sc, job, res)
    except Exception as e:  # noqa: BLE001 - a report with a note beats no report
        sc.notes.append(f"the report could not draw this scene's images: {type(e).__name__}: {e}")
        sc.warnings.append(f"{job['scene']}: images not drawn ({type(e).__name__}: {e})")
    return res


def _scene(sc: _Scene, job: dict, res: dict) -> None:
    from conformance.judging import metrics

    ref = None
    gpath = _frame_path(sc.out, job["scene"], ["golden"])
    if gpath is None:
        sc.notes.append("no reference frame was saved for this scene (frames/<scene>/golden.npz): "
                        "renders are shown without comparisons")
    else:
        try:
            ref = _read(gpath)
        except Exception as e:  # noqa: BLE001
            sc.notes.append(f"the reference frame could not be read: {type(e).__name__}: {e}")
    frames = {}
    for spec, _rs, fbase, _r in job["pairs"]:
        p = _frame_path(sc.out, job["scene"], fbase)
        if p is None:
            continue
        try:
            frames[spec] = _read(p)
        except Exception as e:  # noqa: BLE001
            frames[spec] = e
    shapes = [f.color.shape for f in [ref, *frames.values()] if f is not None and not isinstance(f, Exception)]
    if not shapes:
        return
    h, w = shapes[0][:2]
    sc.size = (w, h)
    sc.k = im.reduction((h, w))
    res.update(w=w, h=h, zoom=max(1, round(TARGET_PX / max(w, h))), reduced=sc.k)
    if sc.k > 1:
        sc.notes.append(f"images are larger than {im.MAX_SIDE} px: they are shown reduced {sc.k}x "
                        "(renders box-averaged, error maps max-pooled so that no wrong pixel is lost)")
    if ref is not None:
        res["golden"] = sc.fig("golden", "golden.png", im.srgb8(im.reduce(ref.color, sc.k)), "golden image",
                               "golden (oracle), sRGB")
        res["strip"].append({**res["golden"], "label": "golden"})

    floor = None
    curves = []
    lum_ref = None
    if job["aliasing"] and ref is not None:
        try:
            lum_ref = metrics.luminance(im.finite(ref.color))
            floor = metrics.aliasing_floor(lum_ref)
        except Exception as e:  # noqa: BLE001 - e.g. a constant or tiny golden
            sc.notes.append(f"no aliasing analysis: {type(e).__name__}: {e}")
            lum_ref = None

    # AE of every renderer against the golden, first: the residual maps share one scale
    # (never below the null test's own residual, so an identical render shows black)
    ae: dict[str, Any] = {}
    if lum_ref is not None:
        for spec, fr in frames.items():
            if isinstance(fr, Exception) or fr.color.shape[:2] != (h, w):
                continue
            try:
                ae[spec] = metrics.aliasing_energy(metrics.luminance(im.finite(fr.color)), lum_ref)
            except Exception as e:  # noqa: BLE001
                ae[spec] = e
        sc.residual_max = max([float(floor.residual.max())] + [float(a.residual.max()) for a in ae.values()
                                                              if not isinstance(a, Exception)])

    for spec, rs, fbase, r in job["pairs"]:
        entry = {"figures": [], "notes": [], "extra": []}
        res["entries"][spec] = entry
        fr = frames.get(spec)
        if fr is None:
            if r.get("verdict") in ("pass", "fail"):
                entry["notes"].append(f"no frame was saved for this pair (frames/<scene>/{fbase[0]}.npz)")
            continue
        if isinstance(fr, Exception):
            entry["notes"].append(f"the frame could not be read: {type(fr).__name__}: {fr}")
            continue
        try:
            pref = _pair_reference(sc, r, ref, entry)
            _pair(sc, spec, rs, r, fr, pref, ae.get(spec), floor, curves, entry, res)
        except Exception as e:  # noqa: BLE001
            entry["notes"].append(f"the report could not draw this pair: {type(e).__name__}: {e}")
            sc.warnings.append(f"{job['scene']} x {spec}: images not drawn ({type(e).__name__}: {e})")

    if floor is not None:
        from conformance.report import spectra

        svg = spectra.plot_svg(curves, (floor.radial_freq, floor.radial_alias, floor.ae_db),
                               (floor.radial_freq, floor.radial_ref))
        (sc.dir / "spectra.svg").write_bytes(svg)
        res["spectra"] = {"src": sc.src + "spectra.svg", "floor_db": _db(floor.ae_db),
                          "rows": [{"spec": c[0], "ae": _db(c[3]), "lsi": _db(c[4]),
                                    "margin": _margin(c[3], floor.ae_db)} for c in curves]}


def _pair_reference(sc: _Scene, r: dict, golden_frame, entry: dict) -> tuple[Any, bool]:
    """(the frame a pair's images compare with, whether it is the pair's own reference)."""
    rel = r.get("reference_frame")
    if not rel:
        return golden_frame, False
    p = own_reference_path(sc.out, rel)
    why = "is not a file inside frames/"
    if p is not None:
        try:
            return _read(p), True
        except Exception as e:  # noqa: BLE001
            why = f"could not be read ({type(e).__name__}: {e})"
    entry["notes"].append(f"the reference this pair was judged against ({rel}) {why}: its images compare with "
                          "the golden instead")
    return golden_frame, False


def _margin(ae_db: float, floor_db: float) -> str:
    if ae_db == -math.inf:
        return "no residual (identical up to a linear filter)"
    d = ae_db - floor_db
    return f"{d:+.1f} dB vs floor: " + ("alias-free (within 3 dB)" if d <= 3.0 else "aliasing above the floor")


def _reference_figure(sc: _Scene, spec: str, rs: str, r: dict, fr, ref, own: bool, entry: dict,
                      res: dict) -> tuple[Any, str, dict | None]:
    """(the frame to compare with or None, its name in captions, its figure) of one pair:
    the golden's, or the pair's own reference drawn beside its render."""
    if not own:
        return ref, "golden", res["golden"]
    if ref.color.shape[:2] != fr.color.shape[:2]:
        entry["notes"].append("the pair's own reference has another size than its frame: not compared")
        return None, "its reference", res["golden"]
    fig = sc.fig("golden", f"{rs}_reference.png", im.srgb8(im.reduce(ref.color, sc.k)), f"reference of {spec}",
                 f"the reference {spec} was judged against: {r.get('reference') or 'a live oracle render'}, sRGB")
    return ref, "its reference", fig


def _pair(sc: _Scene, spec: str, rs: str, r: dict, fr, pref: tuple[Any, bool], a, floor, curves, entry: dict,
          res: dict) -> None:
    """The figures of one pair, each against ``pref``: (its reference frame, whether that is
    the pair's own reference rather than the golden)."""
    from conformance.judging import metrics

    k = sc.k
    ref, own = pref
    if (fr.color.shape[1], fr.color.shape[0]) != sc.size:
        entry["notes"].append(f"frame is {fr.color.shape[1]}x{fr.color.shape[0]}, the scene is "
                              f"{sc.size[0]}x{sc.size[1]}: not compared")
        return
    ref, against, ref_fig = _reference_figure(sc, spec, rs, r, fr, ref, own, entry, res)
    render = sc.fig("render", f"{rs}.png", im.srgb8(im.reduce(fr.color, k)), f"{spec} image", f"{spec}, sRGB",
                    swap=ref_fig["src"] if ref_fig else None)
    res["strip"].append({**render, "label": spec})
    figs = {"render": render}
    if ref is None:
        entry["figures"] = [render]
        return
    figs["golden"] = {**ref_fig, "swap": render["src"]}

    # error heat map: max over channels of |renderer - reference|, linear
    diff = np.abs(fr.color.astype(np.float64) - ref.color.astype(np.float64)).max(axis=-1)
    diff = np.where(np.isfinite(diff), diff, np.inf)
    fin = diff[np.isfinite(diff)]
    vmax = float(fin.max()) if fin.size else 0.0
    n_bad = int(np.count_nonzero(diff > 0))
    cap = (f"|{spec} \u2212 {against}|, max over R, G, B (linear): black 0 \u2192 yellow {_fmt(vmax)}; "
           f"{n_bad} of {diff.size} pixels differ" if vmax > 0
           else f"identical to the {against.split()[-1]} (all zero)")
    figs["heat"] = sc.fig("heat", f"{rs}_err.png", im.false_color(im.reduce(diff, k, "max"), vmax, "inferno"),
                          "error heat map", cap,
                          bar={"cmap": "inferno", "lo": "0", "hi": _fmt(vmax)} if vmax > 0 else None)

    # coverage error mask (dEQP colors); partial pixels: the reference's fractional sample coverage
    try:
        ref_mask = np.asarray(ref.aovs.get("mask"), dtype=np.float64)
        partial = (ref_mask > 0) & (ref_mask < 1)
        cc = metrics.coverage_compare(metrics.coverage(fr), metrics.coverage(ref), partial)
        cls = im.reduce(_coverage_classes(cc.error_image), k, "max")
        figs["mask"] = sc.fig("mask", f"{rs}_mask.png", _COVERAGE_PALETTE[cls], "coverage error mask",
                              f"coverage vs {against}: {cc.missing} missing, {cc.unexpected} unexpected, "
                              f"{cc.edge_tolerated} edge", legend=im.COVERAGE_LEGEND,
                              bad=cc.missing + cc.unexpected + cc.edge_tolerated)
    except Exception as e:  # noqa: BLE001
        entry["notes"].append(f"no coverage mask: {type(e).__name__}: {e}")

    # FLIP (LDR, sRGB-encoded inputs)
    try:
        if vmax == 0 and n_bad == 0:  # identical images: FLIP is 0 everywhere, by definition
            mean, fmap = 0.0, np.zeros(diff.shape, np.float32)
        else:
            mean, fmap = metrics.flip(im.finite(fr.color), im.finite(ref.color))
        figs["flip"] = sc.fig("flip", f"{rs}_flip.png", im.false_color(im.reduce(fmap, k, "max"), 1.0, "magma"),
                              "FLIP error map", f"FLIP (LDR, sRGB-encoded, 67 px/degree): mean {mean:.4f}; "
                              "black 0 \u2192 white 1", bar={"cmap": "magma", "lo": "0", "hi": "1"})
        entry["extra"].append(("FLIP mean (LDR)", f"{mean:.5f}", "computed by the report, not a check"))
    except Exception as e:  # noqa: BLE001 - e.g. flip-evaluator not installed
        entry["notes"].append(f"no FLIP map: {type(e).__name__}: {e}")

    # relative depth error, when the scene checks depth
    if any(str(t).startswith("depth") for t in (r.get("thresholds") or {})) and fr.depth is not None:
        both = np.isfinite(fr.depth) & np.isfinite(ref.depth)
        rel = np.zeros(both.shape)
        d, dr = fr.depth.astype(np.float64), ref.depth.astype(np.float64)
        rel[both] = np.abs(d[both] - dr[both]) / np.maximum(np.abs(dr[both]), 1e-30)
        dmax = float(rel.max()) if rel.size else 0.0
        figs["depth"] = sc.fig("depth", f"{rs}_depth.png", im.false_color(im.reduce(rel, k, "max"), dmax, "inferno"),
                               "relative depth error", f"|d \u2212 d_ref| / d_ref ({against}) where both cover: "
                               f"black 0 \u2192 yellow {_fmt(dmax)}",
                               bar={"cmap": "inferno", "lo": "0", "hi": _fmt(dmax)})

    # aliasing residual (AE of this renderer against the golden)
    if isinstance(a, Exception):
        entry["notes"].append(f"no aliasing residual: {type(a).__name__}: {a}")
    elif a is not None:
        rmax = sc.residual_max
        figs["residual"] = sc.fig("residual", f"{rs}_residual.png",
                                  im.false_color(im.reduce(a.residual, k, "max"), rmax, "viridis"),
                                  "aliasing residual", f"aliasing residual |IFFT2(A)| against the golden: "
                                  f"AE {_db(a.ae_db)}; dark 0 \u2192 yellow {_fmt(rmax)} (one scale for "
                                  "every renderer of this scene)", bar={"cmap": "viridis", "lo": "0", "hi": _fmt(rmax)})
        curves.append((spec, a.radial_freq, a.radial_alias, a.ae_db, a.lsi_db))
        entry["extra"].append(("AE vs golden", _db(a.ae_db), _margin(a.ae_db, floor.ae_db)))
        entry["extra"].append(("LSI part vs golden", _db(a.lsi_db), "blur / shift absorbed by the fit"))

    # order: for a failing pair the wrong pixels come first
    order = ["render", "golden", "heat", "mask", "flip", "depth", "residual"]
    if r.get("verdict") == "fail" or (r.get("verdict") == "expected-fail" and r.get("judged") == "fail"):
        cov_bad = figs.get("mask", {}).get("bad", 0) > 0
        msg = str(r.get("message") or "")
        depth_bad = "depth" in msg and "depth" in figs
        first = (["mask"] if cov_bad else []) + (["depth"] if depth_bad else []) + ["heat"]
        order = first + [x for x in order if x not in first]
    entry["figures"] = [figs[x] for x in order if x in figs]
    entry["first"] = entry["figures"][0]["kind"] if entry["figures"] else None
