"""``python -m bench`` (``make bench``): the project's speed benchmarks.

Each benchmark prints its figures and, where the issue sets one, the ratio against the
baseline measured in the same run. Results also go to ``out/bench/bench.json``.
"""
