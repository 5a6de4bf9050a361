"""The adapter's Python plugins in Mitsuba: their names, registration and ``opaque``.

Two plugins, each a class at module level in its own module: ``gfx_blinn_phong``
(:class:`~conformance.renderers.mitsuba.bsdf.BlinnPhongBSDF`) in every variant, and
``gfx_unshadowed`` (:class:`~conformance.renderers.mitsuba.integrator.UnshadowedIntegrator`)
outside scalar variants, where Python integrators crash.

Mitsuba's classes (``mi.BSDF``, ``mi.SamplingIntegrator``) exist only once a variant is
set, and a Python subclass belongs to the variant that was set when it was defined. So
:mod:`.bsdf` and :mod:`.integrator` are imported by :func:`register` only, which
:func:`conformance.renderers.mitsuba.variant.import_mitsuba` calls after setting the
process's one variant; they refuse to be imported before a variant is set, and
:func:`register` refuses a second variant in the same process.
"""

from __future__ import annotations

from typing import Any

BSDF_PLUGIN = "gfx_blinn_phong"
INTEGRATOR_PLUGIN = "gfx_unshadowed"

# The variant the plugins were registered in (None: not yet).
_REGISTERED: list[str] = []


def opaque(tp: Any, values: Any) -> Any:
    """``tp(*values)``; in JIT variants built of ``dr.opaque`` floats, so that new material
    values reuse the compiled kernels (else each new material recompiles, ~0.1 s)."""
    import drjit as dr
    import mitsuba as mi

    if not dr.is_jit_v(mi.Float):
        return tp(*values)
    comps = [dr.opaque(mi.Float, float(c)) for c in values]
    return comps[0] if tp is mi.Float else tp(*comps)


def require_variant(module: str) -> str:
    """The current Mitsuba variant; ImportError naming ``module`` if none is set."""
    import mitsuba as mi

    variant = mi.variant()
    if not variant:
        raise ImportError(f"{module} subclasses Mitsuba's classes, which need a variant: "
                          "call conformance.renderers.mitsuba.variant.import_mitsuba() first")
    return variant


def register(mi: Any, variant: str) -> None:
    """Register the BSDF (and, outside scalar variants, the integrator) once per process,
    in ``variant`` (the one set); RuntimeError if the plugins were defined in another."""
    if _REGISTERED:
        if _REGISTERED[0] != variant:
            raise RuntimeError(f"the mitsuba adapter's plugins were defined in variant {_REGISTERED[0]!r}; "
                               f"this process cannot use them in {variant!r} (one variant per process)")
        return
    from conformance.renderers.mitsuba.bsdf import BlinnPhongBSDF

    mi.register_bsdf(BSDF_PLUGIN, lambda props: BlinnPhongBSDF(props))
    if not variant.startswith("scalar"):
        from conformance.renderers.mitsuba.integrator import UnshadowedIntegrator

        mi.register_integrator(INTEGRATOR_PLUGIN, lambda props: UnshadowedIntegrator(props))
    _REGISTERED.append(variant)
