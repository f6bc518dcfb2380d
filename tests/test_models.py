"""Checks of the generated models under models/ with real Drake (fast: ~20 s)."""

from __future__ import annotations

import filecmp
import importlib.util
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from pydrake.common.schema import Transform
from pydrake.geometry import MakeRenderEngineVtk, RenderEngineVtkParams
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import (
    LoadModelDirectives,
    PackageMap,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    AddMultibodyPlantSceneGraph,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import JointActuatorIndex, PrismaticJoint, RevoluteJoint
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.sensors import ApplyCameraConfig, CameraConfig

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "models"
CATALOG = MODELS / "objects" / "catalog.yaml"
HOME_GRASP_XYZ = (0.35, 0.0, 0.45)


def make_parser(plant: MultibodyPlant) -> Parser:
    """Parser with package://occgrasp registered."""
    parser = Parser(plant)
    parser.package_map().AddPackageXml(str(MODELS / "package.xml"))
    return parser


def catalog() -> list[dict]:
    """Catalog entries."""
    return yaml.safe_load(CATALOG.read_text())["objects"]


def resting_height(entry: dict) -> float:
    """Height of an object in its stable pose (identity orientation)."""
    return entry["size"][2] if entry["shape"] == "box" else entry["size"][1]


def station_plant(builder: DiagramBuilder):
    """Plant and scene graph with the station directives processed, finalized."""
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.002)
    ProcessModelDirectives(
        LoadModelDirectives(str(MODELS / "station.dmd.yaml")), plant, make_parser(plant)
    )
    plant.Finalize()
    return plant, sg


def overhead_camera(builder: DiagramBuilder, label: bool = False) -> None:
    """Add the architecture's overhead camera (0.6, 0, 0.8) looking down, named `cam`."""
    cfg = CameraConfig(
        width=640, height=480, focal=CameraConfig.FovDegrees(y=40), renderer_name="vtk",
        name="cam", label=label,
    )
    cfg.X_PB = Transform(RigidTransform(RollPitchYaw(math.pi, 0, 0), [0.6, 0.0, 0.8]))
    ApplyCameraConfig(config=cfg, builder=builder)


def test_package_xml_resolves() -> None:
    """package://occgrasp resolves to models/ through package.xml."""
    pm = PackageMap()
    pm.AddPackageXml(str(MODELS / "package.xml"))
    assert Path(pm.GetPath("occgrasp")).resolve() == MODELS.resolve()
    plant = MultibodyPlant(0.0)
    (arm,) = make_parser(plant).AddModels(url="package://occgrasp/arm/iiwa14.sdf")
    assert plant.GetModelInstanceName(arm) == "iiwa"


def test_catalog_format_and_graspability() -> None:
    """Catalog keys match the architecture; every object fits the 110 mm gripper."""
    entries = catalog()
    assert len(entries) >= 12
    names = [e["name"] for e in entries]
    assert len(set(names)) == len(names)
    for e in entries:
        assert set(e) - {"family"} == {"name", "shape", "size", "mass", "category"}
        assert e.get("family", e["name"]) in names  # a look-alike names its family's object
        assert e["shape"] in ("box", "cylinder")
        assert 0.05 <= e["mass"] <= 0.6
        if e["shape"] == "box":
            assert len(e["size"]) == 3
            horizontal = e["size"][:2]
        else:
            assert len(e["size"]) == 2
            horizontal = [2 * e["size"][0]]
        assert min(horizontal) <= 0.09, e["name"]
        assert resting_height(e) >= 0.02, e["name"]
        # Stable pose: boxes lie on their largest face.
        if e["shape"] == "box":
            assert e["size"][2] == min(e["size"]), e["name"]


@pytest.mark.parametrize("entry", catalog(), ids=lambda e: e["name"])
def test_object_model(entry: dict) -> None:
    """Object SDF parses; mass/inertia match its primitive; mesh and texture are sane."""
    name = entry["name"]
    d = MODELS / "objects" / name
    plant = MultibodyPlant(0.0)
    (mi,) = make_parser(plant).AddModels(url=f"package://occgrasp/objects/{name}/{name}.urdf")
    plant.Finalize()
    assert plant.GetModelInstanceName(mi) == name
    body = plant.GetBodyByName("base_link", mi)
    spatial = body.default_spatial_inertia()
    m = spatial.get_mass()
    assert m == pytest.approx(entry["mass"])
    moments = np.diag(spatial.CalcRotationalInertia().CopyToFullMatrix3())
    if entry["shape"] == "box":
        x, y, z = entry["size"]
        expect = m / 12 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])
    else:
        r, length = entry["size"]
        i_xy = m * (3 * r * r + length * length) / 12
        expect = np.array([i_xy, i_xy, m * r * r / 2])
    np.testing.assert_allclose(moments, expect, rtol=1e-3)
    obj = (d / f"{name}.obj").read_text()
    assert f"mtllib {name}.mtl" in obj and f"usemtl {name}" in obj and "\nvt " in obj
    assert f"map_Kd {name}.png" in (d / f"{name}.mtl").read_text()
    png = d / f"{name}.png"
    assert png.stat().st_size < 300_000
    img = cv2.imread(str(png))
    assert img.shape == (512, 512, 3) and img.std() > 20


def test_textures_differ() -> None:
    """No two objects share (nearly) the same texture."""
    imgs = [cv2.imread(str(MODELS / "objects" / n / f"{n}.png")).astype(np.int16)
            for n in (e["name"] for e in catalog())]
    for i in range(len(imgs)):
        for j in range(i + 1, len(imgs)):
            assert np.abs(imgs[i] - imgs[j]).mean() > 10


def test_arm_joints_and_limits() -> None:
    """Seven actuated revolute joints with datasheet limits and iiwa14 kinematics."""
    plant = MultibodyPlant(0.0)
    (arm,) = make_parser(plant).AddModels(url="package://occgrasp/arm/iiwa14.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0", arm))
    plant.Finalize()
    assert plant.num_actuators() == 7 and plant.num_positions() == 7
    pos = [170, 120, 170, 120, 170, 120, 175]
    vel = [85, 85, 100, 75, 130, 135, 135]
    effort = [320, 320, 176, 176, 110, 40, 40]
    for i in range(7):
        j = plant.GetJointByName(f"iiwa_joint_{i + 1}", arm)
        assert isinstance(j, RevoluteJoint)
        assert j.position_upper_limits()[0] == pytest.approx(math.radians(pos[i]), abs=1e-6)
        assert j.position_lower_limits()[0] == pytest.approx(-math.radians(pos[i]), abs=1e-6)
        assert j.velocity_upper_limits()[0] == pytest.approx(math.radians(vel[i]), abs=1e-5)
        act = plant.get_joint_actuator(JointActuatorIndex(i))
        assert act.joint().name() == j.name() and act.effort_limit() == pytest.approx(effort[i])
    ctx = plant.CreateDefaultContext()
    ee = plant.GetFrameByName("iiwa_link_ee", arm).CalcPoseInWorld(ctx).translation()
    np.testing.assert_allclose(ee, [0, 0, 0.36 + 0.42 + 0.40 + 0.126], atol=1e-6)
    # Axes alternate z, +y, z, -y, z, +y, z in the world at q = 0.
    axes = [plant.GetJointByName(f"iiwa_joint_{i + 1}").frame_on_child()
            .CalcPoseInWorld(ctx).rotation().matrix()[:, 2] for i in range(7)]
    expect = [[0, 0, 1], [0, 1, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, 1, 0], [0, 0, 1]]
    np.testing.assert_allclose(axes, expect, atol=1e-6)


def _pad_face_x(plant, query, finger: str) -> float:
    """Inner pad face x of a finger, in the gripper body frame."""
    inspector = query.inspector()
    body = plant.GetBodyByName(finger)
    X_WB = query.GetPoseInWorld(plant.GetBodyFrameIdOrThrow(plant.GetBodyByName("body").index()))
    for gid in plant.GetCollisionGeometriesForBody(body):
        if inspector.GetName(gid).endswith("pad_collision"):
            half = inspector.GetShape(gid).width() / 2
            x = (X_WB.inverse() @ query.GetPoseInWorld(gid)).translation()[0]
            return x + half if finger == "left_finger" else x - half
    raise AssertionError("no pad")


def test_gripper_joints_frames_and_pads() -> None:
    """Prismatic fingers; pad faces sit at +-q so the opening is q_right - q_left."""
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    (wsg,) = make_parser(plant).AddModels(url="package://occgrasp/gripper/wsg50.sdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("body", wsg))
    plant.Finalize()
    diagram = builder.Build()
    assert plant.num_actuators() == 2
    left = plant.GetJointByName("left_finger_sliding_joint")
    right = plant.GetJointByName("right_finger_sliding_joint")
    assert isinstance(left, PrismaticJoint) and isinstance(right, PrismaticJoint)
    np.testing.assert_allclose(left.translation_axis(), [1, 0, 0])
    assert (left.position_lower_limits()[0], left.position_upper_limits()[0]) == (-0.055, 0)
    assert (right.position_lower_limits()[0], right.position_upper_limits()[0]) == (0, 0.055)
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyContextFromRoot(ctx)
    grasp = plant.GetFrameByName("grasp_frame", wsg).CalcPoseInBodyFrame(pctx).translation()
    assert grasp[0] == 0 and grasp[2] == 0 and 0.03 < grasp[1] < 0.09
    for q in (0.0, 0.03, 0.055):
        left.set_translation(pctx, -q)
        right.set_translation(pctx, q)
        query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx))
        xl = _pad_face_x(plant, query, "left_finger")
        xr = _pad_face_x(plant, query, "right_finger")
        assert xl == pytest.approx(-q, abs=1e-9) and xr == pytest.approx(q, abs=1e-9)


def test_directives_load_and_home_pose() -> None:
    """Directives load; home points the gripper down, collision-free, out of view."""
    real = LoadModelDirectives(str(MODELS / "station_real.dmd.yaml"))
    assert any("drake_models/iiwa_description" in str(d.add_model.file)
               for d in real.directives if d.add_model)
    builder = DiagramBuilder()
    plant, sg = station_plant(builder)
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    overhead_camera(builder, label=True)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    pctx = plant.GetMyContextFromRoot(ctx)
    X_WG = plant.GetFrameByName("grasp_frame").CalcPoseInWorld(pctx)
    np.testing.assert_allclose(X_WG.translation(), HOME_GRASP_XYZ, atol=0.01)
    # Pointing down: body +y (approach) along world -z.
    assert X_WG.rotation().matrix()[:, 1] @ [0, 0, -1] > 0.999
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(ctx))
    assert not query.HasCollisions()
    # Robot entirely out of the overhead camera's view at home.
    cam = diagram.GetSubsystemByName("rgbd_sensor_cam")
    label = np.asarray(cam.label_image_output_port().Eval(cam.GetMyContextFromRoot(ctx)).data)
    robot = [int(b) for m in ("iiwa", "wsg")
             for b in plant.GetBodyIndices(plant.GetModelInstanceByName(m))]
    assert not np.isin(label, robot).any()


def test_objects_rest_stable_on_table() -> None:
    """All objects dropped from 1 cm settle within 1 s (default plant config)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), builder)
    parser = make_parser(plant)
    (table,) = parser.AddModels(url="package://occgrasp/table/table.urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_link", table))
    bodies = []
    for k, e in enumerate(catalog()):
        (mi,) = parser.AddModels(url=f"package://occgrasp/objects/{e['name']}/{e['name']}.urdf")
        body = plant.GetBodyByName("base_link", mi)
        xyz = [-0.3 + 0.3 * (k % 5), -0.45 + 0.3 * (k // 5), resting_height(e) / 2 + 0.01]
        plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform(xyz))
        bodies.append((e["name"], body, np.array(xyz)))
    plant.Finalize()
    sim = Simulator(builder.Build())
    sim.AdvanceTo(1.0)
    pctx = plant.GetMyContextFromRoot(sim.get_context())
    for name, body, xyz in bodies:
        p = body.EvalPoseInWorld(pctx).translation()
        v = body.EvalSpatialVelocityInWorld(pctx).translational()
        assert np.linalg.norm(v) < 0.01, name
        assert np.linalg.norm(p - xyz) < 0.02, name


def test_an_object_off_the_table_comes_to_rest_on_the_floor() -> None:
    """A can dropped beside the table lands on the floor 75 cm down and stays there (with no
    floor it fell for ever, spinning up until the simulation diverged)."""
    builder = DiagramBuilder()
    plant, _ = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.005), builder)
    parser = make_parser(plant)
    (table,) = parser.AddModels(url="package://occgrasp/table/table.urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("table_link", table))
    (mi,) = parser.AddModels(url="package://occgrasp/objects/soda_can/soda_can.urdf")
    body = plant.GetBodyByName("base_link", mi)
    plant.SetDefaultFloatingBaseBodyPose(body, RigidTransform([0.35, -0.9, 0.1]))
    plant.Finalize()
    sim = Simulator(builder.Build())
    sim.AdvanceTo(5.0)
    pctx = plant.GetMyContextFromRoot(sim.get_context())
    p = body.EvalPoseInWorld(pctx).translation()
    assert -0.75 < p[2] < -0.6 and np.all(np.isfinite(plant.GetPositions(pctx)))
    assert np.linalg.norm(body.EvalSpatialVelocityInWorld(pctx).translational()) < 0.01


def test_rendered_texture_is_sift_rich() -> None:
    """RenderEngineVtk shows the texture: plenty of SIFT keypoints from 0.8 m."""
    builder = DiagramBuilder()
    plant, sg = AddMultibodyPlantSceneGraph(builder, 0.0)
    sg.AddRenderer("vtk", MakeRenderEngineVtk(RenderEngineVtkParams()))
    (mi,) = make_parser(plant).AddModels(
        url="package://occgrasp/objects/cracker_box/cracker_box.urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base_link", mi),
                     RigidTransform([0.6, 0.0, 0.0275]))
    plant.Finalize()
    overhead_camera(builder)
    diagram = builder.Build()
    ctx = diagram.CreateDefaultContext()
    cam = diagram.GetSubsystemByName("rgbd_sensor_cam")
    rgb = np.asarray(cam.color_image_output_port().Eval(cam.GetMyContextFromRoot(ctx)).data)
    grey = cv2.cvtColor(rgb[:, :, :3], cv2.COLOR_RGB2GRAY)
    assert len(cv2.SIFT_create().detect(grey, None)) > 150


def test_generator_reproduces_committed_files(tmp_path: Path) -> None:
    """Re-running the generator reproduces models/ byte-for-byte."""
    spec = importlib.util.spec_from_file_location("generate_models",
                                                  REPO / "tools" / "generate_models.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    gen.generate(tmp_path)
    produced = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert produced
    for rel in produced:
        assert filecmp.cmp(tmp_path / rel, MODELS / rel, shallow=False), rel
