"""Objects from model files (issue 32): object sets, catalog entries read by Drake's parser,
templates of any set, refusals that name the file, and a pick of a user's own object."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from ycb_marks import needs_ycb

from core.errors import InputError
from station.cli import main
from station.sim.model_reader import read_model
from station.sim.object_sets import LOCAL_DRAKE_MODELS, load_object_set

SIMPLE_CUBOID = (Path(__import__("pydrake").__file__).parent / "share/drake/examples/"
                 "kuka_iiwa_arm/models/objects/simple_cuboid.urdf")
BOOK = "package://occgrasp/objects/book/book.urdf"
SIZE = (0.09, 0.06, 0.04)  # the written box (m): fits the gripper's 110 mm stroke


def _texture(path: Path, seed: int = 3) -> None:
    """A feature-rich label: coloured blocks and words on a light ground."""
    rng = np.random.default_rng(seed)
    img = np.full((256, 256, 3), 235, np.uint8)
    for _ in range(40):
        x, y = rng.integers(0, 230, 2)
        w, h = rng.integers(8, 40, 2)
        cv2.rectangle(img, (int(x), int(y)), (int(x + w), int(y + h)),
                      tuple(int(c) for c in rng.integers(0, 200, 3)), -1)
    for k in range(8):
        cv2.putText(img, f"OCC{k}G", (int(rng.integers(0, 150)), 30 + 28 * k),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.8, (20, 20, 120), 2)
    cv2.imwrite(str(path), img)


def _box_obj(path: Path, size: tuple[float, float, float], texture: str) -> None:
    """A UV-mapped box OBJ (each face shows the whole texture) with its MTL."""
    h = np.asarray(size) / 2
    lines = [f"mtllib {path.stem}.mtl", "usemtl label"]
    lines += ["vt 0 0", "vt 1 0", "vt 1 1", "vt 0 1"]
    faces = []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = [a for a in range(3) if a != axis]
            if sign < 0:
                u, v = v, u
            corners = []
            for su, sv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                p = np.zeros(3)
                p[axis], p[u], p[v] = sign * h[axis], su * h[u], sv * h[v]
                corners.append(p)
            faces.append(corners)
    for k, corners in enumerate(faces):
        n = np.cross(corners[1] - corners[0], corners[2] - corners[1])
        n /= np.linalg.norm(n)
        if n @ corners[0] < 0:  # wind every face outwards
            corners.reverse()
            n = -n
        lines += [f"v {p[0]:.5f} {p[1]:.5f} {p[2]:.5f}" for p in corners]
        lines.append(f"vn {n[0]:.1f} {n[1]:.1f} {n[2]:.1f}")
        lines.append(" ".join(["f"] + [f"{4 * k + i + 1}/{i + 1}/{k + 1}" for i in range(4)]))
    path.write_text("\n".join(lines) + "\n")
    path.with_suffix(".mtl").write_text(f"newmtl label\nKd 1 1 1\nmap_Kd {texture}\n")


def write_sdf_object(folder: Path, name: str = "my_box", size=SIZE,
                     collision: str | None = None, texture: bool = True,
                     surface: str = "") -> Path:
    """An SDFormat object: a textured box mesh visual and a box collision (or ``collision``,
    the inner XML of a <geometry>)."""
    folder.mkdir(parents=True, exist_ok=True)
    if texture:
        _texture(folder / f"{name}.png")
    _box_obj(folder / f"{name}.obj", size, f"{name}.png")
    x, y, z = size
    mass = 0.15
    geometry = collision or f"<box><size>{x} {y} {z}</size></box>"
    path = folder / f"{name}.sdf"
    path.write_text(f"""<?xml version="1.0"?>
<sdf version="1.7">
  <model name="{name}">
    <link name="body_{name}">
      <inertial><mass>{mass}</mass><inertia>
        <ixx>{mass * (y * y + z * z) / 12}</ixx><iyy>{mass * (x * x + z * z) / 12}</iyy>
        <izz>{mass * (x * x + y * y) / 12}</izz><ixy>0</ixy><ixz>0</ixz><iyz>0</iyz>
      </inertia></inertial>
      <visual name="visual"><geometry><mesh><uri>{name}.obj</uri></mesh></geometry></visual>
      <collision name="collision"><geometry>{geometry}</geometry>{surface}</collision>
    </link>
  </model>
</sdf>
""")
    return path


def write_set(path: Path, objects: list[str], packages: dict[str, str] | None = None) -> Path:
    lines = []
    if packages:
        lines.append("package_paths:")
        lines += [f"  {k}: {v}" for k, v in packages.items()]
    lines.append("objects:")
    lines += [f"  - {o}" for o in objects]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_written_sdf_object_is_catalog_entry_template_and_picked(tmp_path):
    from station.datagen.template_builder import build_library
    from station.sim.catalog import get_object, load_catalog
    from station.sim.object_sets import scenario_file
    from station.sim.scenario import load_scenario, with_object_set
    from station.tasks.single import EpisodeConfig, run_episode

    write_sdf_object(tmp_path / "models")
    object_set = write_set(tmp_path / "set.yaml", ["models/my_box.sdf", BOOK])
    scenario = with_object_set(load_scenario(), str(object_set))
    assert load_object_set(str(object_set)).names == ("book", "my_box")
    info = get_object("my_box")
    assert (info.shape, info.size, info.mass, info.body) == ("box", SIZE, 0.15, "body_my_box")
    assert info.texture.endswith("my_box.png") and info.contact_defaults
    assert get_object("book") == load_catalog()["book"]  # a bundled model: its entry
    lib = build_library(tmp_path / "lib", ["my_box"], "analytic", scenario=scenario,
                        progress=False, rolls=1)
    template = lib.get("my_box")
    assert len(template.features) >= 40 and template.grasps
    config = EpisodeConfig(method="oracle", visible_fraction=1.0,
                           scenario=str(scenario_file(scenario)), target="my_box",
                           library=str(tmp_path / "lib"))
    record = run_episode(config, seed=1)
    assert record["target"] == "my_box"
    assert record["pick_success"], record["reason"]


@needs_ycb
def test_ycb_model_ignores_point_spheres_and_its_template_has_artwork(tmp_path):
    from station.datagen.template_builder import build_library, feature_warnings
    from station.sim.scenario import load_scenario, with_object_set

    info = read_model("package://drake_models/ycb/004_sugar_box.sdf",
                      (("drake_models", str(LOCAL_DRAKE_MODELS)),))
    assert info.name == "004_sugar_box" and info.shape == "box" and not info.parts
    assert np.allclose(info.size, (0.0867, 0.1703, 0.0391))
    assert info.notes == ("8 point-contact spheres ignored",)
    assert info.texture.endswith(".png") and info.visual.endswith(".gltf")
    scenario = with_object_set(load_scenario(), "ycb")
    lib = build_library(tmp_path / "lib", [info.name], "analytic", scenario=scenario,
                        progress=False, rolls=1)
    template = lib.get(info.name)
    pixels = template.image[template.mask > 0].astype(float)
    assert pixels.std(axis=0).mean() > 15.0  # printed artwork, not a flat colour
    assert len(template.features) >= 60
    assert feature_warnings(lib, [info.name], few=60) == []
    (warning,) = feature_warnings(lib, [info.name], few=1000)
    assert f"has only {len(template.features)} SIFT features" in warning


def _exit_2(capsys, object_set: Path, tmp_path: Path, *words: str) -> None:
    code = main(["templates", "build", "--object-set", str(object_set), "--out",
                 str(tmp_path / "out_lib"), "--grasps", "analytic"])
    err = capsys.readouterr().err
    assert code == 2, err
    for word in (str(object_set), *words):
        assert word in err, err


def test_object_set_errors_exit_2_naming_the_file(tmp_path, capsys):
    missing = write_set(tmp_path / "missing.yaml", ["nowhere/ghost.sdf"])
    _exit_2(capsys, missing, tmp_path, "model file not found", "ghost.sdf")
    unknown = write_set(tmp_path / "unknown.yaml", ["package://no_such_pkg/x.sdf"])
    _exit_2(capsys, unknown, tmp_path, "unknown package 'no_such_pkg'")
    write_sdf_object(tmp_path / "mesh", "mesh_box",
                     collision="<mesh><uri>mesh_box.obj</uri></mesh>")
    mesh = write_set(tmp_path / "mesh.yaml", ["mesh/mesh_box.sdf"])
    _exit_2(capsys, mesh, tmp_path, "mesh_box.sdf", "non-convex collision mesh")
    write_sdf_object(tmp_path / "a", "twin")
    write_sdf_object(tmp_path / "b", "twin")
    twins = write_set(tmp_path / "twins.yaml", ["a/twin.sdf", "b/twin.sdf"])
    _exit_2(capsys, twins, tmp_path, "duplicate object name 'twin'")
    write_sdf_object(tmp_path / "bad", "bad_tex", texture=False)
    (tmp_path / "bad" / "bad_tex.png").write_bytes(b"not an image")
    bad = write_set(tmp_path / "bad.yaml", ["bad/bad_tex.sdf"])
    _exit_2(capsys, bad, tmp_path, "unreadable texture")
    write_sdf_object(tmp_path / "none", "no_collision",
                     collision="<sphere><radius>1e-7</radius></sphere>")
    none = write_set(tmp_path / "none.yaml", ["none/no_collision.sdf"])
    _exit_2(capsys, none, tmp_path, "no collision geometry")


def test_simple_cuboid_and_multi_box_models_load_and_make_scenes(tmp_path):
    from station.scenes import generate_scene
    from station.sim.scenario import load_scenario, with_object_set

    cuboid = read_model(str(SIMPLE_CUBOID))
    assert (cuboid.shape, cuboid.size, cuboid.parts) == ("box", (0.059, 0.059, 0.056), ())
    assert cuboid.contact_defaults  # Drake's model gives no contact properties
    two = tmp_path / "tee.urdf"
    two.write_text("""<?xml version="1.0"?>
<robot name="tee"><link name="base_link">
  <inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0"
    iyz="0"/></inertial>
  <visual><origin xyz="0 0 0.01"/><geometry><box size="0.12 0.03 0.02"/></geometry></visual>
  <visual><origin xyz="0.07 0 0.01"/><geometry><box size="0.02 0.08 0.02"/></geometry></visual>
  <collision><origin xyz="0 0 0.01"/><geometry><box size="0.12 0.03 0.02"/></geometry>
  </collision>
  <collision><origin xyz="0.07 0 0.01"/><geometry><box size="0.02 0.08 0.02"/></geometry>
  </collision>
</link></robot>
""")
    tee = read_model(str(two))
    assert tee.shape == "box" and len(tee.parts) == 2 and tee.category == "compound"
    assert np.allclose(tee.size, (0.14, 0.08, 0.02)) and tee.X_BO is not None
    assert tee.labeler_shape().contains(np.zeros((1, 3)))[0]
    object_set = write_set(tmp_path / "set.yaml", [str(SIMPLE_CUBOID), str(two), BOOK])
    scenario = with_object_set(load_scenario(), str(object_set))
    for target, family in (("simple_cuboid", "pile"), ("tee", "pile")):
        scene = generate_scene(scenario, 2, (0.4, 0.6), target, family)
        assert scene.target == target and 0.35 <= scene.visible_fraction <= 0.65


def test_bundled_set_is_the_catalog_and_unknown_sets_are_refused(tmp_path):
    from station.sim.catalog import load_catalog

    assert load_object_set().names == tuple(sorted(load_catalog()))
    assert load_object_set().key == ""
    with pytest.raises(InputError, match="object set file not found"):
        load_object_set(str(tmp_path / "nope.yaml"))


@pytest.mark.slow
@needs_ycb
@pytest.mark.parametrize("method", ["oracle", "ours"])
def test_real_iiwa_and_wsg_build_and_pick_offline(method):
    """``robot: drake_models`` from the local package copy: the iiwa 14 with its primitive
    collision geometry and the WSG 50 (grasp frame from the directives) pick once."""
    from station.sim.builder import build_station
    from station.sim.object_sets import scenario_file
    from station.sim.scenario import load_scenario
    from station.tasks.single import EpisodeConfig, run_episode

    scenario = load_scenario(overrides="robot: drake_models")
    station = build_station(scenario)
    arm = station.plant.GetModelInstanceByName("iiwa")
    collision = [g for b in station.plant.GetBodyIndices(arm)
                 for g in station.plant.GetCollisionGeometriesForBody(station.plant.get_body(b))]
    assert collision  # the planner checks the arm's own geometry
    config = EpisodeConfig(method=method, visible_fraction=0.5,
                           scenario=str(scenario_file(scenario)))
    record = run_episode(config, seed=2)
    assert record["pick_success"], record["reason"]


@needs_ycb
def test_mixed_set_of_bundled_and_ycb_objects_makes_one_pile(tmp_path):
    from station.scenes import generate_scene
    from station.sim.catalog import load_catalog
    from station.sim.scenario import load_scenario, with_object_set

    mixed = write_set(tmp_path / "mixed.yaml", ["bundled", "ycb"])
    names = load_object_set(str(mixed)).names
    assert len(names) == len(load_catalog()) + 4 and "004_sugar_box" in names
    scenario = with_object_set(load_scenario(), str(mixed))
    scene = generate_scene(scenario, 2, (0.45, 0.65), None, "pile")
    kinds = {o.name in load_catalog() for o in scene.objects}
    assert kinds == {True, False}  # bundled and YCB objects in one pile


def test_sphere_collision_is_a_primitive_the_labeler_grasps(tmp_path):
    from perception.labeler import AntipodalLabeler
    from station.sim.scenario import load_scenario

    path = write_sdf_object(tmp_path / "ball", "ball",
                            collision="<sphere><radius>0.03</radius></sphere>")
    info = read_model(str(path))
    assert (info.shape, info.size) == ("sphere", (0.03,))
    assert np.allclose(info.extents(), 0.06) and info.resting_height() == pytest.approx(0.03)
    camera = load_scenario().camera
    K = camera.MakeCameras()[0].core().intrinsics().intrinsic_matrix()
    X_WC = camera.X_PB.GetDeterministicValue().GetAsMatrix4()
    X_WO = np.eye(4)
    X_WO[:3, 3] = [0.6, 0.0, 0.03]
    positives, _ = AntipodalLabeler().sample(info.labeler_shape(), X_WO, K, X_WC,
                                             image_size=(640, 480), n_samples=200, seed=0)
    assert positives


def test_scenario_object_set_is_relative_to_the_scenario_and_targets_restrict(tmp_path):
    from station.scenes import generate_scene
    from station.sim.scenario import load_scenario

    write_sdf_object(tmp_path / "models", "my_other_box")  # (names are unique per process)
    write_set(tmp_path / "set.yaml", ["models/my_other_box.sdf", BOOK,
                                      "package://occgrasp/objects/spatula/spatula.urdf"])
    (tmp_path / "scenario.yaml").write_text("object_set: set.yaml\nscene:\n"
                                            "  targets: [book]\n")
    scenario = load_scenario(tmp_path / "scenario.yaml")
    assert scenario.object_set == str((tmp_path / "set.yaml").resolve())
    for seed in (1, 2):
        assert generate_scene(scenario, seed, (0.9, 1.0), None, "lean").target == "book"


def test_report_gives_pick_success_per_object():
    from station.evaluation.report import by_object

    records = [{"target": "a", "pick_success": True, "graspable": True},
               {"target": "a", "pick_success": False, "graspable": True},
               {"target": "b", "pick_success": False, "graspable": False}]
    summary = by_object(records)
    assert summary["a"]["n"] == 2 and summary["a"]["pick_success"] == 0.5
    assert summary["b"] == {"n": 1, "pick_success": 0.0, "ci95": summary["b"]["ci95"],
                            "graspable": 0}


def test_a_target_without_template_is_refused_before_any_episode(tmp_path, capsys):
    write_sdf_object(tmp_path / "models", "lonely_box")
    object_set = write_set(tmp_path / "set.yaml", ["models/lonely_box.sdf", BOOK])
    for argv in (["demo", "--headless", "--out", str(tmp_path / "demo")],
                 ["evaluate", "--methods", "oracle,ours", "--episodes", "1",
                  "--out", str(tmp_path / "batch")]):
        code = main([*argv, "--object-set", str(object_set)])
        err = capsys.readouterr().err
        assert code == 2, err
        assert "no template for lonely_box" in err and "occgrasp templates build" in err
    assert not (tmp_path / "batch" / "episodes.jsonl").exists()


def test_a_model_without_contact_properties_gets_the_station_defaults(tmp_path):
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.systems.framework import DiagramBuilder

    from station.sim.model_reader import STATION_CONTACT, add_object

    plain = read_model(str(write_sdf_object(tmp_path / "p", "plain_box")))
    rough = read_model(str(write_sdf_object(
        tmp_path / "r", "rough_box",
        surface="<surface><friction><ode><mu>0.9</mu><mu2>0.8</mu2></ode></friction></surface>")))
    assert plain.contact_defaults and not plain.own_friction and rough.own_friction
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(), DiagramBuilder())
    parser = Parser(plant)
    inspector = scene_graph.model_inspector()
    for info, mu in ((plain, STATION_CONTACT["mu_dynamic"]), (rough, 0.8)):
        (gid,) = plant.GetCollisionGeometriesForBody(add_object(parser, info))
        props = inspector.GetProximityProperties(gid)
        assert props.GetProperty("material", "coulomb_friction").dynamic_friction() == mu
        assert props.HasGroup("hydroelastic")


def test_top_down_graspable_in_the_pose_an_object_rests_in(tmp_path):
    """A box wider than the WSG opens on both horizontal axes (the cracker box lying flat)
    cannot be held top-down; on its side it can; a can's diameter fits in any pose."""
    from pydrake.math import RigidTransform, RollPitchYaw

    from station.sim.catalog import get_object
    from station.sim.scenario import load_scenario, with_object_set
    from station.truth.clear_judge import ungraspable_at_rest
    from station.truth.oracle import top_down_graspable

    write_sdf_object(tmp_path / "models", "wide_box", size=(0.21, 0.16, 0.06))
    with_object_set(load_scenario(), str(write_set(tmp_path / "set.yaml",
                                                   ["models/wide_box.sdf"])))
    flat, on_side = RigidTransform([0.6, 0, 0.03]), RigidTransform(
        RollPitchYaw(np.pi / 2, 0, 0), [0.6, 0, 0.08])
    assert not top_down_graspable(get_object("wide_box"), flat)
    assert top_down_graspable(get_object("wide_box"), on_side)
    rolled = RigidTransform(RollPitchYaw(np.pi / 2, np.pi / 4, 0.3), [0.5, 0, 0.05])
    assert top_down_graspable(get_object("soup_can"), rolled)
    assert ungraspable_at_rest({"wide_box": flat, "soup_can": rolled}) == ["wide_box"]


def test_clear_summary_counts_what_could_not_be_taken_per_object():
    from station.evaluation.clear_summary import summarize_rounds, ungraspable_line

    rounds = [{"objects": ["a", "b", "c", "d"], "n_objects": 4, "in_bin": ["a", "b", "c"],
               "ungraspable": ["d"], "attempts": []},
              {"objects": ["a", "b", "c", "d"], "n_objects": 4, "in_bin": ["a", "c"],
               "ungraspable": ["d"], "attempts": []}]
    m = summarize_rounds(rounds)
    assert m["percent_cleared"] == 62.5 and m["percent_cleared_graspable"] == 83.33
    assert m["ungraspable"] == 2
    assert m["by_object"]["d"] == {"rounds": 2, "in_bin": 0, "ungraspable": 2}
    assert m["by_object"]["b"] == {"rounds": 2, "in_bin": 1, "ungraspable": 0}
    assert "d 2/2" in ungraspable_line(m)


@needs_ycb
def test_a_cracker_box_lying_flat_is_a_template_view_without_grasps(tmp_path):
    """158 x 207 mm lying flat: no grasp fits the 110 mm stroke there, so the resting pose
    and its turned-over view are kept without grasps (recognised, never grasped) and the
    views on its long sides hold the grasps; an object no view of which holds a grasp is
    refused."""
    from station.datagen.template_builder import build_library
    from station.sim.scenario import load_scenario, with_object_set

    scenario = with_object_set(load_scenario(), "ycb")
    notes: list[str] = []
    lib = build_library(tmp_path / "lib", ["003_cracker_box"], "analytic", scenario=scenario,
                        progress=False, refused=notes)
    template = lib.get("003_cracker_box")
    grasps = {"": len(template.grasps)} | {v.folder.name: len(v.grasps) for v in template.views}
    assert grasps[""] == 0 and grasps["flip"] == 0, grasps
    assert grasps["side090"] > 0 and grasps["side270"] > 0, grasps
    assert sum("resting pose: no analytic grasp holds it" in n for n in notes) == 1, notes


@needs_ycb
def test_a_lean_scene_never_targets_an_object_without_a_free_end():
    """The gelatin box's footprint (89 x 73 mm) is near square: no end of it can be covered
    while the other stays free, so `lean` scenes draw another of the named targets, and
    `never_drawn` names it for the warning `evaluate` prints."""
    from station.scenes import get_family
    from station.scenes.lean import never_drawn
    from station.sim.scenario import load_scenario, replace_scene, with_object_set

    names = ["004_sugar_box", "005_tomato_soup_can", "009_gelatin_box"]
    scenario = replace_scene(with_object_set(load_scenario(), "ycb"), targets=names)
    assert never_drawn(scenario) == ["009_gelatin_box"]
    assert never_drawn(replace_scene(scenario, targets=names[:2])) == []
    family = get_family("lean")
    drawn = {family.compose(scenario, seed, 0, None).target.name for seed in range(24)}
    assert drawn == set(names[:2]), drawn
