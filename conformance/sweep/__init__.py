"""Speed against error: quality ladders, each point timed and scored (``conformance sweep``).

One polyline per renderer (or per renderer and bias) over its quality ladder on log-log
axes of time against error, the Pareto front highlighted and the metric floor drawn, plus
equal-time (error at a fixed budget) and equal-quality (time to reach a target) tables.
Definitions and measurements: docs/BENCHMARKS.md, "Speed against error".

The ladders are objects in :data:`~conformance.sweep.registry.REGISTRY`, one module each
in :mod:`conformance.sweep.ladders` (coverage, texture, shadow, precision, sphere tracing,
marching cubes); each scene is changed programmatically with ``dataclasses.replace``.

Timing: every renderer runs in its own worker process (:class:`conformance.runner.Worker`,
one renderer per process, as pyrender needs); a point is one warm-up render (shader and
kernel compilation, caches) then ``repeats`` (>= 5) renders, each timed inside the worker
around ``renderer.render(scene)`` only (no pipe transfer, no file I/O, context creation
done at start-up). ``time_median_s`` is the median, ``time_spread_s`` the interquartile
range. Renders run one at a time, never in parallel with each other. In-process ladders
(precision, sphere tracing) time the measured stage alone in the sweep process.
"""

from conformance.sweep import ladders  # noqa: F401  (registers the ladders)
from conformance.sweep.common import (
    MIN_REPEATS,
    ReferenceOptions,
    SweepError,
    analytic_reference,
    exact_coverage,
    lanczos_downsample,
    screen_triangles,
    supersampled_reference,
)
from conformance.sweep.ladders.coverage import COVERAGE_SETTINGS
from conformance.sweep.ladders.implicit import (
    QUICK,
    REFERENCE_DEPTH_TOL,
    ImplicitReference,
    implicit_surface,
    lipschitz_bound,
    sphere_tracing_points,
)
from conformance.sweep.ladders.precision import (
    RASTER_VARIANTS,
    raster_precision_points,
    raster_visibility,
    visibility_differences,
)
from conformance.sweep.registry import REGISTRY, Family, Ladder, families
from conformance.sweep.run import run_sweep, select_families

#: The ladder names, in the order the sweep runs them.
LADDERS = tuple(REGISTRY)

__all__ = ["COVERAGE_SETTINGS", "LADDERS", "MIN_REPEATS", "QUICK", "RASTER_VARIANTS", "REFERENCE_DEPTH_TOL",
           "REGISTRY", "Family", "ImplicitReference", "Ladder", "ReferenceOptions", "SweepError",
           "analytic_reference", "exact_coverage", "families", "implicit_surface", "lanczos_downsample",
           "lipschitz_bound", "raster_precision_points", "raster_visibility", "run_sweep", "screen_triangles",
           "select_families", "sphere_tracing_points", "supersampled_reference", "visibility_differences"]
