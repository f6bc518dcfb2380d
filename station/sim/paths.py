"""Where the bundled models live, and how Drake's Parser finds them (package://occgrasp/...)."""

from __future__ import annotations

from pathlib import Path

from core.errors import InputError

REPO_ROOT = Path(__file__).resolve().parents[2]
MODELS_DIR = REPO_ROOT / "models"
PACKAGE_XML = MODELS_DIR / "package.xml"
PACKAGE_NAME = "occgrasp"
SCENARIOS_DIR = Path(__file__).resolve().parents[1] / "scenarios"
DEFAULT_SCENARIO = SCENARIOS_DIR / "default.yaml"


def register_packages(package_map, packages: tuple[tuple[str, str], ...] = ()) -> None:
    """Register ``package://occgrasp`` (models/package.xml) with a Drake ``PackageMap``, and
    each (name, folder) of ``packages`` (replacing Drake's own entry of that name, e.g. the
    downloaded ``drake_models``: ``station.sim.object_sets.scenario_packages``)."""
    if not PACKAGE_XML.exists():
        raise InputError(f"bundled models not found: {PACKAGE_XML} is missing")
    if not package_map.Contains(PACKAGE_NAME):
        package_map.AddPackageXml(str(PACKAGE_XML))
    for name, folder in packages:
        if package_map.Contains(name):
            package_map.Remove(name)  # (never GetPath: a remote package would download)
        package_map.Add(name, str(folder))


def resolve_package_url(url: str) -> Path:
    """Turn ``package://occgrasp/x/y`` into a filesystem path (other schemes: as given)."""
    prefix = f"package://{PACKAGE_NAME}/"
    if url.startswith(prefix):
        return MODELS_DIR / url[len(prefix):]
    return Path(url)
DEFAULT_LIBRARY = MODELS_DIR / "templates"
DEFAULT_WEIGHTS = MODELS_DIR / "weights" / "fcgn_small.pt"
