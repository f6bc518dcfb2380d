"""Occlusion-aware grasp perception: grasp rectangles, the FCGN-style network, SIFT matching.

Plain numpy/OpenCV/torch: nothing here imports pydrake except ``detector_system``.
"""
