"""The benchmarks, a package of the checkout (not of the installed wheel): run each from the
repository root as ``python -m benchmarks.<name> ...``; :mod:`benchmarks.common` holds what
they share and ``python -m benchmarks.report`` writes docs/performance.md from their results."""
