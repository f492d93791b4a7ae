"""Build the Blender extension: ``dist/eigengrad-<version>-<platform>.zip``, one per platform.

Each archive holds the add-on, eigengrad's own wheel and scipy's wheel for Blender's Python
(CPython 3.11 in Blender 4.2 to 5.0), listed in the manifest's ``wheels`` so that Blender
installs them into the extension's private site-packages. numpy is not bundled: Blender ships
it. The archives are assembled by Blender's own extension builder (``blender_ext.py build
--split-platforms``, part of the ``bpy`` package and of every Blender 4.2+), which validates the
manifest and keeps each platform's wheels in its own archive.

Usage::

    python blender_addon/build_extension.py [--platforms linux-x64 ...] [--output-dir dist]

Downloaded wheels are kept in ``build/blender_wheels/`` and reused by later builds.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import tomllib

ADDON_DIR = Path(__file__).resolve().parent
REPO_ROOT = ADDON_DIR.parent
#: The newest scipy whose wheels run on numpy 1.23.5 to 2.x, i.e. on the numpy of every Blender
#: from 4.2 to 5.0, for CPython 3.11.
SCIPY_VERSION = "1.15.3"
PYTHON_VERSION = "3.11"
#: Blender platform -> the pip platform tag that scipy publishes for it. windows-arm64 has no
#: scipy 1.15 wheel.
PLATFORMS = {
    "linux-x64": "manylinux_2_17_x86_64",
    "macos-x64": "macosx_10_13_x86_64",
    "macos-arm64": "macosx_12_0_arm64",
    "windows-x64": "win_amd64",
}
ADDON_FILES = ("__init__.py", "convert.py", "operators.py", "panel.py", "properties.py",
               "blender_manifest.toml")


def blender_ext_script() -> Path:
    """Blender's extension command line (``blender_ext.py``), found inside the bpy package
    without importing it."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise SystemExit("building the extension needs Blender's extension builder, which comes with "
                         "the bpy package: pip install bpy (or run `make blender-extension`)")
    root = Path(list(spec.submodule_search_locations)[0])
    found = sorted(root.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise SystemExit(f"blender_ext.py not found under {root}")
    return found[-1]


def project_version() -> str:
    with open(REPO_ROOT / "pyproject.toml", "rb") as fh:
        return tomllib.load(fh)["project"]["version"]


def _pip(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "pip", *args], check=True)


def _can_build_here() -> bool:
    """Whether this environment's setuptools can build a wheel (then no build environment has to
    be downloaded): setuptools 70.1+ has bdist_wheel built in, older ones need ``wheel``."""
    try:
        import setuptools
    except ImportError:
        return False
    major_minor = tuple(int(x) for x in re.findall(r"\d+", setuptools.__version__)[:2])
    return major_minor >= (70, 1) or importlib.util.find_spec("wheel") is not None


def eigengrad_wheel(out_dir: Path) -> Path:
    """eigengrad's own pure-Python wheel (built from this checkout, no dependencies)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    for old in out_dir.glob("eigengrad-*.whl"):
        old.unlink()
    # setuptools packs whatever its build/lib holds, including modules deleted since.
    for stale in [REPO_ROOT / "build" / "lib", *(REPO_ROOT / "build").glob("bdist.*")]:
        shutil.rmtree(stale, ignore_errors=True)
    isolation = ["--no-build-isolation"] if _can_build_here() else []
    _pip("wheel", "--no-deps", *isolation, "-q", "-w", str(out_dir), str(REPO_ROOT))
    wheels = sorted(out_dir.glob("eigengrad-*.whl"))
    if len(wheels) != 1:
        raise SystemExit(f"expected one eigengrad wheel in {out_dir}, found {wheels}")
    return wheels[0]


def scipy_wheel(cache_dir: Path, platform_tag: str) -> Path:
    """scipy's CPython 3.11 wheel for one platform, downloaded once into ``cache_dir``."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    pattern = f"scipy-{SCIPY_VERSION}-cp311-cp311-*{platform_tag}*.whl"
    found = sorted(cache_dir.glob(pattern))
    if not found:
        _pip("download", f"scipy=={SCIPY_VERSION}", "--no-deps", "--only-binary=:all:",
             "--python-version", PYTHON_VERSION, "--implementation", "cp", "--abi", "cp311",
             "--platform", platform_tag, "-q", "-d", str(cache_dir))
        found = sorted(cache_dir.glob(pattern))
    if not found:
        raise SystemExit(f"no scipy {SCIPY_VERSION} wheel for {platform_tag} in {cache_dir}")
    return found[0]


def staged_manifest(source: str, version: str, wheels: list[str], platforms: list[str]) -> str:
    """The source manifest with the version checked and ``wheels``/``platforms`` added (before
    the first table, where TOML wants top-level keys)."""
    declared = tomllib.loads(source)["version"]
    if declared != version:
        raise SystemExit(f"blender_manifest.toml has version {declared!r} but pyproject.toml has "
                         f"{version!r}: make them equal")
    lines = [f"platforms = {json.dumps(platforms)}",
             "wheels = [", *[f"  {json.dumps('./wheels/' + name)}," for name in wheels], "]", ""]
    match = re.search(r"^\[", source, flags=re.MULTILINE)
    cut = match.start() if match else len(source)
    return source[:cut] + "\n".join(lines) + "\n" + source[cut:]


def build(platforms: list[str], output_dir: Path, work_dir: Path, cache_dir: Path) -> list[Path]:
    """Build one archive per platform; returns their paths."""
    unknown = [p for p in platforms if p not in PLATFORMS]
    if unknown:
        raise SystemExit(f"unknown platform(s) {unknown}; choose from {sorted(PLATFORMS)}")
    version = project_version()
    stage = work_dir / "eigengrad"
    if stage.exists():
        shutil.rmtree(stage)
    (stage / "wheels").mkdir(parents=True)
    for name in ADDON_FILES[:-1]:
        shutil.copy2(ADDON_DIR / name, stage / name)
    wheels = [eigengrad_wheel(work_dir / "eigengrad_wheel")]
    wheels += [scipy_wheel(cache_dir, PLATFORMS[p]) for p in platforms]
    for wheel in wheels:
        shutil.copy2(wheel, stage / "wheels" / wheel.name)
    manifest = staged_manifest((ADDON_DIR / "blender_manifest.toml").read_text(), version,
                               [w.name for w in wheels], platforms)
    (stage / "blender_manifest.toml").write_text(manifest)
    output_dir.mkdir(parents=True, exist_ok=True)
    subprocess.run([sys.executable, str(blender_ext_script()), "build", "--source-dir", str(stage),
                    "--output-dir", str(output_dir), "--split-platforms"], check=True)
    built = [output_dir / f"eigengrad-{version}-{p.replace('-', '_')}.zip" for p in platforms]
    missing = [str(p) for p in built if not p.is_file()]
    if missing:
        raise SystemExit(f"the builder did not write {missing}")
    return built


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--platforms", nargs="+", default=list(PLATFORMS), metavar="PLATFORM",
                        help=f"Blender platforms to build for (default: all of {', '.join(PLATFORMS)})")
    parser.add_argument("--output-dir", type=Path, default=REPO_ROOT / "dist")
    parser.add_argument("--work-dir", type=Path, default=REPO_ROOT / "build" / "blender_extension")
    parser.add_argument("--wheel-cache", type=Path, default=REPO_ROOT / "build" / "blender_wheels")
    args = parser.parse_args(argv)
    for path in build(args.platforms, args.output_dir.resolve(), args.work_dir.resolve(),
                      args.wheel_cache.resolve()):
        print(f"{path}  ({os.path.getsize(path) / 2**20:.1f} MiB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
