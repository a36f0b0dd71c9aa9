"""The docs name only what exists: every file path, every ``--option`` of ours and every test
they mention is in the tree. A rename that forgets a document fails here."""

from __future__ import annotations

import re
from functools import cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = sorted([ROOT / "README.md", ROOT / "BENCHMARKS.md", *(ROOT / "docs").glob("*.md")])
_SOURCES = ("fusion_runtime", "p2dx_bridge", "p2dx_maps", "p2dx_records", "p2dx_interface",
            "p2dx_client", "sim_device", "p2dx_benchmarks", "tests", "config", ".ci")

_PATH = re.compile(r"`([A-Za-z0-9_./-]+\.(?:py|c|h|pyi|toml|json5|md|map)|[A-Za-z0-9_./]+-"
                   r"[A-Za-z0-9_.-]+\.(?:service|rules))(?::\d+(?:-\d+)?)?`")
# Files a run writes, or that the user brings: not in the tree.
_PRODUCED = {"report.md", "AMROffice.map", "serve.toml", "metrics.json", "run.json",
             "test_my_client.py", "keep_right.toml"}
# Tests that a document's example defines (docs/testing-your-client.md), not in tests/.
_EXAMPLE_TESTS = {"test_my_client", "test_my_client_drives_forward",
                  "test_my_client_survives_a_bad_link"}
_OPTION = re.compile(r"(?<![\w-])(--[a-z][a-z0-9-]+)")
_TEST = re.compile(r"\b(test_[a-z0-9_]+)\b")

# Options of other programs the docs quote (pip, pytest, git, systemd, the compiler, ...).
_FOREIGN = {
    "--quiet", "--upgrade", "--no-deps", "--no-cache-dir", "--editable", "--user", "--force",
    "--now", "--follow", "--lines", "--tool", "--json", "--strict", "--fix", "--help",
    "--import-mode", "--timeout", "--reload", "--headless", "--no-sandbox", "--disable-gpu",
    "--version", "--system", "--no-create-home", "--home-dir", "--shell", "--append",
    "--groups", "--recursive", "--depth", "--cached", "--all", "--name-only", "--oneline",
    "--no-pager", "--user-data-dir", "--ffp-contract", "--durations", "--maxfail",
    "--collect-only", "--verbose", "--quiet-pull", "--rm", "--network", "--gid", "--uid",
    "--disabled-password", "--gecos", "--ignore", "--deselect", "--lf", "--pdb", "--tb",
    "--cov", "--output", "--print", "--format", "--attribute-walk", "--type", "--action",
    "--property", "--no-block", "--since", "--unit", "--priority", "--boot", "--cat",
    "--frames", "--seconds-per", "--single-branch", "--branch", "--prefix", "--target",
    "--cache-sim", "--host", "--no-dashboard", "--nthreads", "--nworkers", "--user-group",
    "--child-frame-id", "--frame-id", "--trace-config",
}


@cache
def _files() -> tuple[str, ...]:
    out = []
    for top in _SOURCES:
        base = ROOT / top
        if base.exists():
            out += [p.relative_to(ROOT).as_posix() for p in base.rglob("*") if p.is_file()]
    out += [p.name for p in ROOT.glob("*") if p.is_file()]
    out += [p.relative_to(ROOT).as_posix() for p in (ROOT / "docs").glob("*.md")]
    return tuple(out)


@cache
def _our_options() -> frozenset[str]:
    found: set[str] = set()
    for top in ("fusion_runtime", "p2dx_benchmarks", "sim_device", "tests"):
        for path in (ROOT / top).rglob("*.py"):
            found.update(re.findall(r"[\"'](--[a-z][a-z0-9-]+)[\"']", path.read_text("utf-8")))
    return frozenset(found)


@cache
def _test_names() -> frozenset[str]:
    names: set[str] = set()
    for path in (ROOT / "tests").rglob("*.py"):
        names.add(path.stem)
        names.update(re.findall(r"def (test_[a-z0-9_]+)", path.read_text("utf-8")))
    return frozenset(names)


def _exists(path: str) -> bool:
    path = path.lstrip("./")
    return any(f == path or f.endswith("/" + path) for f in _files())


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_path_option_and_test_a_document_names_exists(doc: Path) -> None:
    text = doc.read_text(encoding="utf-8")
    missing = [f"path {p}" for p in _PATH.findall(text)
               if not _exists(p) and not p.startswith(("../", "/")) and "NAME" not in p
               and Path(p).name not in _PRODUCED]
    options = _our_options()
    missing += [f"option {o}" for o in sorted(set(_OPTION.findall(text)))
                if o not in options and o not in _FOREIGN]
    tests = _test_names()
    missing += [f"test {t}" for t in sorted(set(_TEST.findall(text)))
                if t not in tests and t not in _EXAMPLE_TESTS]
    assert not missing, f"{doc.relative_to(ROOT)} names what does not exist: {missing}"
