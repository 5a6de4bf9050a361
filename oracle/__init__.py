"""gfx-oracle's ground truth: the course notes' formulas in NumPy.

Conventions: docs/CONVENTIONS.md; every formula and its code: docs/FORMULA_MAP.md.
"""

__version__ = "0.1.0"
