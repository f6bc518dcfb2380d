"""Procedural compound objects: geometry, URDF, rendering, compound labels, dataset."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from perception.compound_primitive import CompoundPrimitive
from perception.cornell import read_mapping
from perception.labeler import AntipodalLabeler, Gripper, Primitive, default_camera
from station.sim.procedural_objects import FAMILIES, make_object, parse_object_name

GRIPPER = Gripper()
MIN_GAP = GRIPPER.clearance + GRIPPER.finger_thickness  # a finger fits a wider gap
PARTS = {"mug": {4}, "l_shape": {2}, "tool": {2}, "ring": set(range(10, 17)), "shoe": {4, 5},
         "plain_box": {1}, "plain_cylinder": {1}}


def _resting(obj, yaw: float = 0.4, rest: int = 0) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    X = np.eye(4)
    X[:3, :3] = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ obj.rests[rest][0]
    X[:3, 3] = [0.6, 0.0, obj.resting_height(X[:3, :3])]
    return X


def _inside(obj, X_WO: np.ndarray, p_w: np.ndarray) -> np.ndarray:
    return obj.compound().contains((np.atleast_2d(p_w) - X_WO[:3, 3]) @ X_WO[:3, :3])


def _contacts(g, K: np.ndarray, X_WC: np.ndarray, z: float) -> tuple[np.ndarray, np.ndarray]:
    """World contact points (at height z) of a rectangle projected at z: jaw ends moved in by
    the clearance."""
    d_img = np.array([math.cos(g.theta), math.sin(g.theta)])
    ends = np.array([[g.x, g.y] - g.w / 2 * d_img, [g.x, g.y] + g.w / 2 * d_img])
    rays = np.column_stack([ends, np.ones(2)]) @ np.linalg.inv(K).T @ X_WC[:3, :3].T
    p = X_WC[:3, 3] + rays * ((z - X_WC[2, 3]) / rays[:, 2])[:, None]
    d = (p[1] - p[0]) / np.linalg.norm(p[1] - p[0])
    return p[0] + GRIPPER.clearance * d, p[1] - GRIPPER.clearance * d


@pytest.mark.parametrize("family", FAMILIES)
def test_families_are_seeded_compounds_resting_stably(family):
    obj = make_object(family, np.random.default_rng(11), index=7)
    assert obj == make_object(family, np.random.default_rng(11), index=7)
    assert obj.parts != make_object(family, np.random.default_rng(12)).parts
    assert obj.name == f"proc_{family}_007" and parse_object_name(obj.name) == (family, 7)
    assert len(obj.parts) in PARTS[family] and 0.03 <= obj.mass <= 0.6
    for R, weight in obj.rests:
        assert weight > 0 and np.allclose(R @ R.T, np.eye(3)) and np.linalg.det(R) > 0
        pts = obj.corners() @ R.T
        pts[:, 2] += obj.resting_height(R)
        assert pts[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        # stable: the centre of mass lies over the support (points touching the table)
        support = pts[pts[:, 2] < 1e-3, :2].astype(np.float32)
        com = R @ obj.inertia()[0]
        hull = cv2.convexHull(support)
        assert cv2.pointPolygonTest(hull, (float(com[0]), float(com[1])), True) >= -1e-3


def _inner_radius(ring) -> float:
    """Radius of the circle inscribed in the ring's hole (the parts' inner faces)."""
    centre = ring.centre()[:2]
    return min(float(np.hypot(*(np.asarray(p.xyz[:2]) - centre))) - p.size[0] / 2
               for p in ring.parts)


def test_ring_has_a_hole_a_finger_fits():
    for seed in range(5):
        ring = make_object("ring", np.random.default_rng(seed))
        h = ring.corners()[:, 2].max()
        assert not ring.compound().contains(np.array([[*ring.centre()[:2], h / 2]]))[0]
        assert 2 * _inner_radius(ring) > MIN_GAP + GRIPPER.clearance


@pytest.fixture(scope="module")
def drake_plant_of():
    from pydrake.geometry import Role
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    def build(text: str):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001), builder)
        (instance,) = Parser(plant).AddModelsFromString(text, "urdf")
        plant.Finalize()
        body = plant.GetBodyByName("base_link", instance)
        inspector = scene_graph.model_inspector()
        frame = plant.GetBodyFrameIdOrThrow(body.index())
        n_visual = len(inspector.GetGeometries(frame, Role.kIllustration))
        return plant, body, len(plant.GetCollisionGeometriesForBody(body)), n_visual

    return build


@pytest.mark.parametrize("family", FAMILIES)
def test_urdf_has_one_collision_and_visual_per_part(family, drake_plant_of, tmp_path):
    obj = make_object(family, np.random.default_rng(3))
    path = obj.write_urdf(tmp_path / f"{obj.name}.urdf")
    plant, body, n_collision, n_visual = drake_plant_of(path.read_text())
    assert n_collision == n_visual == len(obj.parts)
    inertia = body.default_spatial_inertia()
    assert inertia.get_mass() == pytest.approx(obj.mass)
    assert inertia.IsPhysicallyValid()
    np.testing.assert_allclose(inertia.get_com(), obj.inertia()[0], atol=1e-9)


def test_each_family_renders_on_the_table():
    from pydrake.math import RigidTransform

    from station.sim.procedural_render import ProceduralRenderer

    renderer = ProceduralRenderer()
    for family in FAMILIES:
        obj = make_object(family, np.random.default_rng(5))
        X = _resting(obj)
        frame, label = renderer.render(obj, RigidTransform(X))
        on = frame.label == label
        assert on.sum() > 800, family
        depth = frame.depth[on]
        cam_z = frame.X_WC[2, 3]
        assert np.isfinite(depth).all() and np.median(depth) < cam_z - 0.01, family
        assert np.median(frame.depth[~on]) == pytest.approx(cam_z, abs=0.01)  # the table
        again, _ = renderer.render(obj, RigidTransform(X))  # cached diagram, same image
        np.testing.assert_array_equal(again.color, frame.color)


def test_jaws_bridge_narrow_gaps_and_stop_at_wide_ones():
    box = Primitive("box", (0.02, 0.03, 0.03))

    def pair(gap: float) -> CompoundPrimitive:
        X1, X2 = np.eye(4), np.eye(4)
        X2[0, 3] = 0.02 + gap
        return CompoundPrimitive([(box, X1), (box, X2)])

    d = np.array([[1.0, 0.0, 0.0]])
    # box 1 spans x in [-0.01, 0.01], box 2 [0.01 + gap, 0.03 + gap]; s = x - centre
    for gap, centre, span in ((0.01, 0.0, (-0.01, 0.04)),  # bridged: no finger fits
                              (0.04, 0.0, (-0.01, 0.01)),  # a finger fits: box 1 only
                              (0.04, 0.06, (0.05, 0.07)),  # centre in box 2
                              (0.04, 0.02, (-0.01, 0.01)),  # centre in the gap: nearest
                              (0.04, 0.04, (0.05, 0.07))):
        lines = np.array([[[centre, y, 0.0]] for y in (-0.01, 0.0, 0.01)])  # (3, 1, 3)
        touched, s_in, s_out, n_in, n_out = pair(gap).jaw_contacts(lines, d, MIN_GAP)
        assert touched[0]
        np.testing.assert_allclose([s_in[0] + centre, s_out[0] + centre], span, atol=1e-12)
        np.testing.assert_allclose(n_in[0], [-1, 0, 0])
        np.testing.assert_allclose(n_out[0], [1, 0, 0])


def test_one_part_compound_labels_like_its_primitive():
    K, X_WC = default_camera()
    X = np.eye(4)
    X[:3, 3] = [0.6, 0.02, 0.03]
    cyl = Primitive("cylinder", (0.03, 0.06))
    lab = AntipodalLabeler()
    pos_p, neg_p = lab.sample(cyl, X, K, X_WC, seed=2)
    pos_c, neg_c = lab.sample(CompoundPrimitive([(cyl, np.eye(4))]), X, K, X_WC, seed=2)
    # same geometry, other interior samples: the same kind of labels
    assert len(pos_c) == pytest.approx(len(pos_p), rel=0.2) and neg_c
    assert np.mean([g.w for g in pos_c]) == pytest.approx(np.mean([g.w for g in pos_p]), rel=0.02)


@pytest.mark.parametrize("family", FAMILIES)
def test_compound_positives_touch_the_surface_from_outside(family):
    K, X_WC = default_camera()  # straight down: rectangles map to the table plane
    for seed in range(2):
        obj = make_object(family, np.random.default_rng(seed))
        X = _resting(obj, yaw=0.7 * seed + 0.2)
        top = float((obj.corners() @ X[:3, :3].T + X[:3, 3])[:, 2].max())
        pos, neg = AntipodalLabeler().sample(obj.compound(), X, K, X_WC, n_samples=300,
                                             seed=seed)
        assert len(pos) >= 20 and neg, family
        zs = np.arange(0.002, top, 0.0005)
        for g in pos[::3]:
            assert g.w <= (GRIPPER.max_opening + 1e-6) * K[0, 0] / (X_WC[2, 3] - top)
            ends = _contacts(g, K, X_WC, top)
            for a, b in (ends, ends[::-1]):
                d = (b - a) / np.linalg.norm(b - a)
                perp = np.array([-d[1], d[0], 0.0])
                offs = np.array([-1, 0, 1])[:, None] * GRIPPER.finger_width / 2 * perp
                band = (offs[None] + np.column_stack([0 * zs, 0 * zs, zs - top])[:, None])
                outside = _inside(obj, X, (a - 0.0015 * d + band).reshape(-1, 3))
                inside = _inside(obj, X, (a + 0.0015 * d + band).reshape(-1, 3))
                # at some pad height: all three pad lines clear outside, one touches inside
                ok = ~outside.reshape(len(zs), 3).any(1) & inside.reshape(len(zs), 3).any(1)
                assert ok.any(), (family, seed, g)


def test_ring_jaws_never_close_across_its_hole():
    K, X_WC = default_camera()
    fingers_in_hole = 0
    for seed in range(4):
        ring = make_object("ring", np.random.default_rng(seed))
        X = _resting(ring, yaw=0.3 * seed)
        h = float(ring.corners()[:, 2].max())
        centre = X[:3, :3] @ ring.centre() + X[:3, 3]
        r_in = _inner_radius(ring)
        pos, _ = AntipodalLabeler().sample(ring.compound(), X, K, X_WC, n_samples=300,
                                           seed=seed)
        assert pos
        for g in pos:
            a, b = _contacts(g, K, X_WC, h)
            span = np.linalg.norm(b - a)
            d = (b - a) / span
            perp = np.array([-d[1], d[0], 0.0])
            s = np.arange(0.0, span, 0.001)
            band = [a + s[:, None] * d + off * perp + [0, 0, -h / 2]
                    for off in (-GRIPPER.finger_width / 2, 0.0, GRIPPER.finger_width / 2)]
            solid = np.any([_inside(ring, X, p) for p in band], axis=0)
            free = np.diff(np.flatnonzero(np.concatenate([[True], solid, [True]]))) - 1
            assert free.max() * 0.001 <= MIN_GAP + 0.001, "jaws closed across the hole"
            finger = [a - (GRIPPER.clearance + GRIPPER.finger_thickness / 2) * d,
                      b + (GRIPPER.clearance + GRIPPER.finger_thickness / 2) * d]
            fingers_in_hole += any(np.hypot(*(f - centre)[:2]) < r_in for f in finger)
    assert fingers_in_hole > 10  # rim grasps with a finger in the hole


def test_dataset_with_procedural_images(tmp_path):
    from station.datagen.synthetic_dataset import generate_dataset

    out = tmp_path / "synth"
    mapping = generate_dataset(out, 4, seed=2, objects=["tuna_can"], progress=False,
                               randomize=True, procedural=0.5)
    assert mapping == {0: "tuna_can", 1: "proc_mug_000", 2: "tuna_can", 3: "proc_l_shape_000"}
    assert read_mapping(out / "z.txt") == mapping
    for image_id in (1, 3):
        assert (out / f"pcd{image_id:04d}r.png").is_file()
        assert (out / f"pcd{image_id:04d}cpos.txt").read_text().strip()
    more = generate_dataset(out, 2, seed=2, progress=False, mode="append", procedural=1.0)
    assert [more[4], more[5]] == ["proc_mug_001", "proc_l_shape_001"]


def test_cli_refuses_a_procedural_fraction_outside_0_1(tmp_path, capsys):
    from station.cli import main

    code = main(["dataset", "synth", "--out", str(tmp_path / "d"), "--images", "1",
                 "--procedural", "1.5", "--no-progress"])
    assert code == 2 and "--procedural" in capsys.readouterr().err
    assert not (tmp_path / "d").exists()
