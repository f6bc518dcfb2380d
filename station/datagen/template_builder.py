"""Station templates: render each catalog object alone, label its grasps, store it.

One template per object: the station camera's view of the object in its canonical resting
pose (plus, for a lying cylinder, extra views rolled about its axis: a can settles on any side;
for anything else the object turned over: objects dropped on a pile land either way up;
for a box at least ``SIDE_MIN_HEIGHT`` tall also lying on either long side),
cropped to the object (plus a margin) with the intrinsics shifted to match; its mask from
the label image; grasps from the analytic antipodal labeler or the grasp network. The render's
poses (X_WC, X_WO, crop offset) go into the manifest's ``meta`` so the occlusion benchmark can
compute the true template-to-scene homography.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from core.errors import InputError
from perception.grasp import Grasp
from perception.template_grasps import fit_to_mask
from perception.templates import Template, TemplateLibrary
from station.sim.catalog import get_object, load_catalog

GRASP_SOURCES = ("network", "analytic")  # the first is the default
# network settings for templates: candidates of 12 views (rotations, half-cell shifts) with
# 300 proposals and 4 orientations each, pooled, up to 40 distinct grasps
TEMPLATE_VIEWS = 12
TEMPLATE_NETWORK = {"max_grasps": 40, "min_score": 0.01, "n_proposals": 300, "top_classes": 4}
FIT_PROPOSALS = 150  # network grasps asked for when they are fitted (most do not fit)
CROP_MARGIN = 16  # px around the object's mask
DEPTH_SCALE = 1e-4  # m per unit of the stored 16-bit depth PNG
# Views of a lying cylinder, evenly spaced in roll. Matched against clean renders of the two
# lying cans rolled away from a view, "ours" keeps 25-45 inliers up to 25 deg of roll and
# falls to 0-20 by 35-40 deg (the label curves out of sight), so 8 views (45 deg apart)
# leave every settled roll within 22.5 deg of one.
CYLINDER_ROLLS = 8
# A box at least this tall (m) also gets the views of it lying on either long side: a pile
# knocks such boxes over, and their side faces share no features with the top.
SIDE_MIN_HEIGHT = 0.035
FEW_FEATURES = 100  # a template view with fewer SIFT features is warned about (YCB: 70-90)


def object_names(spec: str, scenario=None) -> list[str]:
    """``"all"`` (the objects of ``scenario``'s object set, default the bundled ones) or a
    comma-separated list of catalog names (validated)."""
    if spec.strip() == "all":
        if scenario is None:
            return sorted(load_catalog())
        from station.sim.object_sets import scenario_objects

        return list(scenario_objects(scenario).names)
    names = [n.strip() for n in spec.split(",") if n.strip()]
    if not names:
        raise InputError("--objects: give 'all' or a comma-separated list of object names")
    for n in names:
        get_object(n)
    return names


def feature_warnings(lib: TemplateLibrary, names: Sequence[str],
                     few: int = FEW_FEATURES) -> list[str]:
    """One line per template of ``names`` whose primary view has fewer than ``few`` SIFT
    features, with the counts of all its views (the matchers then often find too few
    matches on a partly hidden object)."""
    out = []
    for name in names:
        counts = [len(view.features) for view in lib.get(name).all_views]
        if counts[0] < few:
            out.append(f"template {name!r} has only {counts[0]} SIFT features (views: "
                       f"{', '.join(map(str, counts))}; fewer than {few}: a partly hidden "
                       f"{name} may give too few matches)")
    return out


def crop_box(mask: np.ndarray, margin: int = CROP_MARGIN) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) of the mask's bounding box grown by ``margin`` (clipped)."""
    ys, xs = np.nonzero(mask)
    if not len(xs):
        raise InputError("the object is not visible in its template render")
    h, w = mask.shape[:2]
    return (max(0, int(xs.min()) - margin), max(0, int(ys.min()) - margin),
            min(w, int(xs.max()) + margin + 1), min(h, int(ys.max()) + margin + 1))


def centredness_scores(grasps: Sequence[Grasp], mask: np.ndarray) -> list[Grasp]:
    """Analytic grasps ranked by closeness to the mask's centroid (1 at the centroid, 0.5 at
    the farthest grasp), best first: grasps near the centre of mass hold best."""
    ys, xs = np.nonzero(mask)
    c = np.array([xs.mean(), ys.mean()])
    d = np.array([math.hypot(*(g.center - c)) for g in grasps])
    far = max(float(d.max()), 1e-6) if len(d) else 1.0
    scored = [g.with_score(1.0 - 0.5 * di / far) for g, di in zip(grasps, d, strict=True)]
    return sorted(scored, key=lambda g: -g.score)


def analytic_grasps(name: str, X_WO: np.ndarray, K: np.ndarray, X_WC: np.ndarray,
                    image_size: tuple[int, int], seed: int = 0, n: int = 24) -> list[Grasp]:
    """The antipodal labeler's positives for object ``name`` (full-image pixels)."""
    from perception.labeler import AntipodalLabeler

    info = get_object(name)
    positives, _ = AntipodalLabeler().label(info.labeler_shape(), X_WO, K, X_WC,
                                            image_size=image_size, n_samples=800,
                                            n_positive=n, n_negative=0, seed=seed)
    return positives


def network_grasp_fn(weights: str | Path, max_grasps: int | None = None
                     ) -> Callable[[np.ndarray, np.ndarray], list[Grasp]]:
    """``(rgb, depth) -> grasps`` from the grasp network's weights file: the candidates of
    ``TEMPLATE_VIEWS`` views pooled (``TEMPLATE_NETWORK`` settings, ``max_grasps`` if
    given). The function carries ``weights_info`` (file name and sha256) for the
    manifests."""
    from perception.network import GraspNet

    net = GraspNet.load_weights(weights)
    settings = {**TEMPLATE_NETWORK, **({"max_grasps": max_grasps} if max_grasps else {})}

    def predict(rgb: np.ndarray, depth: np.ndarray | None) -> list[Grasp]:
        return net.predict(rgb, depth, views=TEMPLATE_VIEWS, **settings)

    predict.weights_info = weights_info(weights)  # type: ignore[attr-defined]
    return predict


def weights_info(weights: str | Path) -> dict:
    """``{"file": name, "sha256": hex}`` of a weights file (recorded in manifests)."""
    import hashlib

    digest = hashlib.sha256(Path(weights).read_bytes()).hexdigest()
    return {"file": Path(weights).name, "sha256": digest}


def _shift(g: Grasp, dx: float, dy: float) -> Grasp:
    return Grasp(g.x - dx, g.y - dy, g.w, g.h, g.theta, g.score)


def view_rolls(name: str, rolls: int = CYLINDER_ROLLS) -> list[float]:
    """Roll angles (rad, about the body z axis) of ``name``'s template views: ``rolls`` evenly
    spaced ones for a cylinder lying on its side, just 0 for anything else (a box settles on
    its face; an upright can's roll is an in-plane rotation that the homography covers)."""
    info = get_object(name)
    lying = info.shape == "cylinder" and abs(info.resting_rotation()[2, 2]) < 0.5
    return even_rolls(max(1, int(rolls)) if lying else 1)


def even_rolls(n: int) -> list[float]:
    """``n`` roll angles (rad) evenly spaced from 0."""
    return [2.0 * math.pi * k / n for k in range(n)]


FLIP_VIEW = "flip"  # the view of an object turned over (its resting face up)


def extra_views(name: str, rolls: int = CYLINDER_ROLLS) -> list[tuple[str, object, dict]]:
    """(view name, X_OV applied as ``X_WO @ X_OV``, meta) of ``name``'s views beyond the
    canonical one: the rolled views of a lying cylinder (``view_rolls``), else the object
    turned over about its x axis (boxes and upright cylinders are symmetric about their
    centre, so it rests at the same height showing its other face), for a tall box its
    ``side_views`` and, for an upright cylinder, ``rolls`` views of it lying on its side.
    ``rolls`` <= 1: none."""
    from pydrake.math import RigidTransform, RotationMatrix

    rolled = view_rolls(name, rolls)
    if len(rolled) > 1 or rolls <= 1:
        return [(f"roll{round(math.degrees(r)):03d}", RigidTransform(
            RotationMatrix.MakeZRotation(r)), {"roll": r}) for r in rolled[1:]]
    views = [(FLIP_VIEW, RigidTransform(RotationMatrix.MakeXRotation(math.pi)), {"flip": True})]
    info = get_object(name)
    if info.shape == "box":
        views += side_views(info)
    if info.shape == "cylinder":  # an upright can knocked over lies on its side, any roll
        lying = turned_to_rest(info, RotationMatrix.MakeXRotation(0.5 * math.pi),
                               0.5 * info.extents()[0])
        views += [(f"lie{round(math.degrees(r)):03d}",
                   lying @ RigidTransform(RotationMatrix.MakeZRotation(r)),
                   {"roll": r, "lying": True})
                  for r in even_rolls(rolls)]
    return views


def turned_to_rest(info, turn_W, height: float):
    """X_OV (applied as ``X_WO @ X_OV`` to the resting pose) that turns ``info`` by the
    world-frame rotation ``turn_W`` about its centre and moves it up or down so that its
    centre is ``height`` above the table instead of its resting height."""
    from pydrake.math import RigidTransform, RotationMatrix

    R_WO = RotationMatrix(info.resting_rotation())
    drop = R_WO.inverse() @ np.array([0.0, 0.0, height - info.resting_height()])
    return RigidTransform(R_WO.inverse() @ turn_W @ R_WO, drop)


def side_views(info) -> list[tuple[str, object, dict]]:
    """The views of a box lying on either long side (rolled +-90 deg about its long
    horizontal axis, resting on the table), for a box at least ``SIDE_MIN_HEIGHT`` tall."""
    from pydrake.common.eigen_geometry import AngleAxis
    from pydrake.math import RotationMatrix

    R_WO = np.asarray(info.resting_rotation())
    ext = np.asarray(info.extents(), float)
    up = int(np.argmax(np.abs(R_WO[2, :])))
    if ext[up] < SIDE_MIN_HEIGHT:
        return []
    long_axis, across = sorted((i for i in range(3) if i != up), key=lambda i: -ext[i])
    return [(f"side{deg:03d}", turned_to_rest(
                info, RotationMatrix(AngleAxis(math.radians(deg), R_WO[:, long_axis])),
                0.5 * ext[across]), {"side": deg})
            for deg in (90, 270)]


def render_view(renderer, name: str, X_WO, grasps: str = "network",
                network: Callable | None = None, seed: int = 0, fit: bool = False) -> dict:
    """Render ``name`` at ``X_WO`` (a RigidTransform), crop it and label its grasps: the
    keyword arguments of ``TemplateLibrary.add_template`` / ``add_view`` (``grasps`` empty
    where none holds the object in that pose). ``fit``: network grasps are fitted to the
    render's silhouette (``perception.template_grasps``)."""
    from station.sim.single_object import object_mask

    frame, label = renderer.render(name, X_WO)
    mask = object_mask(frame, label) > 0
    x0, y0, x1, y1 = crop_box(mask)
    size = (frame.color.shape[1], frame.color.shape[0])
    if grasps == "analytic":
        found = analytic_grasps(name, X_WO.GetAsMatrix4(), frame.K, frame.X_WC, size, seed)
        found = centredness_scores(found, mask)
    elif grasps == "network":
        if network is None:
            raise InputError("--grasps network needs --weights (the grasp network's file)")
        found = [g for g in network(frame.color, frame.depth)
                 if mask[int(np.clip(round(g.y), 0, size[1] - 1)),
                         int(np.clip(round(g.x), 0, size[0] - 1))]]
        if fit:
            found = fit_to_mask(found, mask, frame.depth, frame.K)
    else:
        raise InputError(f"unknown grasp source {grasps!r}; choose from {GRASP_SOURCES}")
    K = np.array(frame.K, dtype=float)
    K[0, 2] -= x0
    K[1, 2] -= y0
    meta = {"renderer": "station", "X_WC": np.asarray(frame.X_WC).tolist(),
            "X_WO": X_WO.GetAsMatrix4().tolist(), "crop": [x0, y0, x1, y1], "seed": seed}
    if grasps == "network":
        meta["grasp_weights"] = getattr(network, "weights_info", None)
        meta["grasp_fit"] = "mask" if fit else "none"
    return {"image": frame.color[y0:y1, x0:x1], "depth": frame.depth[y0:y1, x0:x1],
            "mask": mask[y0:y1, x0:x1], "K": K, "grasps": [_shift(g, x0, y0) for g in found],
            "grasp_source": grasps, "meta": meta, "depth_scale": DEPTH_SCALE}


def build_template(renderer, lib: TemplateLibrary, name: str, grasps: str = "network",
                   network: Callable | None = None, seed: int = 0,
                   rolls: int = CYLINDER_ROLLS, dropped: list[str] | None = None,
                   fit: bool = False) -> Template:
    """Render ``name`` with ``renderer`` (a ``SingleObjectRenderer``), label and store it:
    the canonical resting pose as the primary view, the ``extra_views`` (rolled ``roll<deg>``
    or turned over ``flip``) beside it; the old template is replaced only once every view is
    written. A view no grasp holds is kept without grasps (the object is recognised in that
    pose and never grasped) and noted in ``dropped``; an extra view without features is left
    out, and why is appended to ``dropped``. InputError when the primary view has too few
    features or no view has a grasp."""
    X_WO = renderer.canonical_pose(name)
    primary = render_view(renderer, name, X_WO, grasps, network, seed, fit)
    check_view(name, primary)
    rendered = {"": primary}
    for view_name, X_OV, meta in extra_views(name, rolls):
        try:
            view = render_view(renderer, name, X_WO @ X_OV, grasps, network, seed, fit)
            check_view(f"{name} view {view_name}", view)
        except InputError as err:
            if dropped is not None:
                dropped.append(f"{name} view {view_name} left out: {err}")
            continue
        view["meta"].update(meta)
        rendered[view_name] = view
    if not any(v["grasps"] for v in rendered.values()):
        raise InputError(f"no {grasps} grasp found on any view of {name!r}")
    for view_name, view in rendered.items():
        if not view["grasps"]:
            view["allow_no_grasps"] = True
            if dropped is not None:
                dropped.append(f"{name} {'view ' + view_name if view_name else 'resting pose'}"
                               f": no {grasps} grasp holds it (kept, never grasped there)")
    primary, views = rendered.pop(""), rendered
    # one atomic replacement of the template with all its views
    return lib.add_template(name, **primary, overwrite=True, views=views)


def scaled_camera(scenario, k: int):
    """``scenario`` (default: the shipped one) with its camera's resolution times ``k``
    and the same field of view (focal lengths and principal point scaled too)."""
    import copy

    from pydrake.systems.sensors import CameraConfig

    from station.sim.scenario import load_scenario

    scenario = scenario or load_scenario()
    if int(k) == 1:
        return scenario
    if int(k) < 1:
        raise InputError(f"--render-scale must be >= 1, got {k}")
    scaled = copy.deepcopy(scenario)
    cam = scaled.camera
    cam.width, cam.height = cam.width * int(k), cam.height * int(k)
    if isinstance(cam.focal, CameraConfig.FocalLength):
        cam.focal = CameraConfig.FocalLength(x=cam.focal.x * k, y=cam.focal.y * k)
    if cam.center_x is not None:
        cam.center_x, cam.center_y = cam.center_x * k, cam.center_y * k
    return scaled


def check_view(what: str, view: dict) -> None:
    """InputError (with the count) when a rendered view has too few SIFT features for a
    template (``perception.templates.MIN_FEATURES``)."""
    from perception.features import extract
    from perception.templates import MIN_FEATURES

    n = len(extract(view["image"], view["mask"]))
    if n < MIN_FEATURES:
        raise InputError(f"template {what}: {n} SIFT features (need >= {MIN_FEATURES})")


def build_library(out: str | Path, names: Sequence[str], grasps: str = "network",
                  weights: str | Path | None = None, scenario=None, seed: int = 0,
                  progress: bool = True, rolls: int = CYLINDER_ROLLS,
                  refused: list[str] | None = None,
                  render_scale: int = 1, fit: bool = False) -> TemplateLibrary:
    """Build (or refresh) the templates of ``names`` in the library folder ``out``; network
    grasps come from ``weights`` (default: the shipped weights). With ``refused`` (a list)
    an object or view that cannot be a template is skipped and why is appended there (so is
    each view kept without grasps, ``build_template``); without it the first such object
    raises its InputError. ``render_scale`` renders the
    templates at that many times the camera's resolution (same field of view): more
    features for sparse artwork; the homography absorbs the scale. ``fit``: network grasps
    are fitted to each render's silhouette (``perception.template_grasps``)."""
    from tqdm import tqdm

    from station.sim.paths import DEFAULT_WEIGHTS
    from station.sim.single_object import SingleObjectRenderer

    if grasps not in GRASP_SOURCES:
        raise InputError(f"unknown grasp source {grasps!r}; choose from {GRASP_SOURCES}")
    network = None
    if grasps == "network":
        weights = DEFAULT_WEIGHTS if weights is None else weights
        if not Path(weights).is_file():
            raise InputError(f"--grasps network needs a weights file; {weights} does not exist")
        network = network_grasp_fn(weights, FIT_PROPOSALS if fit else None)
    lib = TemplateLibrary(out, create=True)
    renderer = SingleObjectRenderer(scaled_camera(scenario, render_scale))
    for name in tqdm(names, desc="templates", unit="obj", disable=not progress):
        try:
            build_template(renderer, lib, name, grasps, network, seed, rolls, refused, fit)
        except InputError as err:
            if refused is None:
                raise
            refused.append(f"{name} refused: {err}")
    return lib
