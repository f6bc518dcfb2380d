"""Meshcat viewing and the self-contained HTML recording of an episode."""

from __future__ import annotations

from pathlib import Path

from pydrake.geometry import Meshcat, MeshcatParams

from core.atomic_io import atomic_write_text


def make_meshcat(headless: bool) -> Meshcat:
    """A Meshcat instance. Headless: bound to localhost on a free port and never announced —
    it exists only to collect the recording, nobody is expected to connect."""
    params = MeshcatParams()
    params.host = "localhost"
    if headless:
        params.port = 0  # any free port
    meshcat = Meshcat(params)
    meshcat.SetCameraPose(camera_in_world=[1.25, -1.05, 0.85], target_in_world=[0.35, -0.2, 0.05])
    return meshcat


def find_visualizer(diagram):
    """The MeshcatVisualizer inside ``diagram`` (searching sub-diagrams), or None."""
    from pydrake.geometry import MeshcatVisualizer
    from pydrake.systems.framework import Diagram

    for system in diagram.GetSystems():
        if isinstance(system, MeshcatVisualizer):
            return system
        if isinstance(system, Diagram):
            found = find_visualizer(system)
            if found is not None:
                return found
    return None


def start_recording(diagram) -> object | None:
    """Start recording frames on the diagram's MeshcatVisualizer (None if it has none)."""
    visualizer = find_visualizer(diagram)
    if visualizer is not None:
        visualizer.StartRecording(set_transforms_while_recording=True)
    return visualizer


def write_recording(meshcat: Meshcat, visualizer, path: str | Path) -> Path:
    """Publish the recorded animation and write Meshcat's static HTML to ``path``."""
    if visualizer is not None:
        visualizer.StopRecording()
        visualizer.PublishRecording()
    return atomic_write_text(path, meshcat.StaticHtml())
