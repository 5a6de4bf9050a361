"""The quality ladders, one module each; importing this package registers them in
:data:`conformance.sweep.registry.REGISTRY` (in this order)."""

from conformance.sweep.ladders import coverage, texture, shadow, precision, implicit  # noqa: F401, I001
