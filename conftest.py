"""pytest configuration at the project root.

The doctest run (``--doctest-modules`` over ``oracle/`` and ``conformance/``) imports every
module. Two modules of the Mitsuba adapter subclass Mitsuba's classes at module level and
can only be imported once a Mitsuba variant is set (the adapter's ``plugins.register``
imports them then), so the doctest run leaves them out; their behaviour is tested through
the adapter in ``tests/conformance/test_mitsuba.py``.
"""

collect_ignore = ["conformance/renderers/mitsuba/bsdf.py", "conformance/renderers/mitsuba/integrator.py"]
