"""What `pip install .` puts into site-packages: only the project's own top-level names (no
generic `benchmarks` or `tests` beside other projects' packages)."""

from __future__ import annotations

import tomllib

from setuptools import find_packages

from tests.support.imports import ROOT

OURS = {"p2dx_records", "p2dx_interface", "p2dx_client", "p2dx_bridge", "p2dx_maps",
        "p2dx_benchmarks", "sim_device", "fusion_runtime"}


def test_only_the_projects_own_top_level_packages_are_installed() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    include = cfg["tool"]["setuptools"]["packages"]["find"]["include"]
    packages = find_packages(str(ROOT), include=include)
    top = {name.split(".")[0] for name in packages}
    assert top == OURS, f"installed top-level packages: {sorted(top)}"
    ext_top = {ext["name"].split(".")[0] for ext in cfg["tool"]["setuptools"]["ext-modules"]}
    assert ext_top <= OURS
    scripts = cfg["project"]["scripts"]
    assert set(scripts) == {"p2dx"}
