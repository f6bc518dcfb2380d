"""Everything that reads the simulator's state: the oracle grasp source, the judge of an
episode, image ground truth, occlusion and scene measurement.

No perception method's code path imports this package (``tests/test_truth_boundary.py``).
"""
