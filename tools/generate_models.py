"""Generate every file under models/ (seeded, deterministic).

Usage: python tools/generate_models.py [--out models] [--seed 2021]
Re-running with the defaults reproduces the committed files byte-for-byte.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from modelgen import arm, fixtures, gripper, mesh, objects, texture  # noqa: E402

DEFAULT_SEED = 2021
REPO = Path(__file__).resolve().parents[1]


def write_table(out: Path, seed: int) -> None:
    """Table URDF plus its wood-textured OBJ (a box baked at the table's pose)."""
    d = out / "table"
    d.mkdir(parents=True, exist_ok=True)
    size = fixtures.TABLE_SIZE
    centre = (*fixtures.TABLE_CENTRE_XY, -size[2] / 2)
    faces = mesh.box_faces(size)
    rects = [mesh.Rect(8, 8, 496, 496)] * len(faces)  # all faces share the grain
    obj = mesh.box_obj(size, rects, objects.TEXTURE_SIDE, centre)
    (d / "table.urdf").write_text(fixtures.table_urdf())
    (d / "table.obj").write_text(obj.text("table"))
    (d / "table.mtl").write_text(mesh.mtl_text("table"))
    objects.write_png(d / "table.png", texture.wood(objects.TEXTURE_SIDE,
                                                    np.random.default_rng(seed)))


def generate(out: Path, seed: int = DEFAULT_SEED) -> None:
    """Write package.xml, arm, gripper, table, bin, directives, objects and catalog to `out`."""
    for sub in ("arm", "gripper", "bin", "objects"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    (out / "package.xml").write_text(fixtures.package_xml())
    (out / "arm" / "iiwa14.sdf").write_text(arm.iiwa14_sdf())
    (out / "gripper" / "wsg50.sdf").write_text(gripper.wsg50_sdf())
    (out / "bin" / "bin.urdf").write_text(fixtures.bin_urdf())
    write_table(out, seed)
    (out / "station.dmd.yaml").write_text(fixtures.directives(fixtures.HOME))
    (out / "station_real.dmd.yaml").write_text(fixtures.directives(fixtures.HOME, real=True))
    for spec in objects.OBJECTS:
        objects.write_object(out / "objects", spec, seed)
    (out / "objects" / "catalog.yaml").write_text(objects.catalog_yaml(objects.OBJECTS))


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=REPO / "models")
    p.add_argument("--seed", type=int, default=DEFAULT_SEED)
    args = p.parse_args(argv)
    generate(args.out, args.seed)
    print(f"wrote models to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
