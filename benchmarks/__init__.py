"""``make bench``: dwskin's speed and memory as ratios to references timed side by side.

Not part of the installed package. Run from the repository root (``python -m benchmarks``),
so that ``benchmarks`` and ``samples`` (whose generated arm the bake and tune cases scale up)
import as top-level packages.
"""
