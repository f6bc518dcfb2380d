"""The simulated cell: scenario, the one plant-plus-camera builder, paths, the object
catalog, the camera and recordings."""
