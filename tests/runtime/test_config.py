"""Configuration models, default.toml mirror, and error messages naming file and key."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from pydantic import BaseModel, ValidationError

from fusion_runtime.config import Config, ConfigError, config_to_dict, load_config

ROOT = Path(__file__).resolve().parents[2]
DEFAULT = ROOT / "config" / "default.toml"


def _paths(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, field in model.model_fields.items():
        ann = field.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out.extend(_paths(ann, f"{prefix}{name}."))
        else:
            out.append(f"{prefix}{name}")
    return out


def test_default_toml_matches_model() -> None:
    assert load_config(DEFAULT) == Config()
    text = DEFAULT.read_text()
    for path in _paths(Config):
        section, _, key = path.rpartition(".")
        assert f"[{section}]" in text, path
        assert re.search(rf"^#? ?{re.escape(key)} = ", text, re.M), path


def test_none_gives_defaults_and_dict_roundtrip() -> None:
    cfg = load_config(None)
    assert cfg == Config()
    d = config_to_dict(cfg)
    assert d["fuzzy"]["singletons"] == [0.01, 0.1, 1.0, 10.0, 100.0]
    assert d["robot"]["subtype"] is None
    assert Config.model_validate(d) == cfg


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


def test_error_names_file_and_key(tmp_path: Path) -> None:
    p = _write(tmp_path, "[controllers.goal]\nk_rho_mm = 0\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert str(ei.value) == f"{p}: controllers.goal.k_rho_mm: Input should be greater than 0"


def test_unknown_key(tmp_path: Path) -> None:
    p = _write(tmp_path, "[fuzzy]\ncolour = 'red'\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    assert str(ei.value) == f"{p}: fuzzy.colour: unknown key"


def test_breakpoints_must_increase(tmp_path: Path) -> None:
    p = _write(tmp_path, "[fuzzy]\nbreakpoints_mm = [250, 500, 400, 1500, 2500]\n")
    with pytest.raises(ConfigError, match=r"fuzzy\.breakpoints_mm: .*strictly increasing"):
        load_config(p)


def test_singletons_positive(tmp_path: Path) -> None:
    p = _write(tmp_path, "[fuzzy]\nsingletons = [0, 0.1, 1, 10, 100]\n")
    with pytest.raises(ConfigError, match=r"fuzzy\.singletons: .*> 0"):
        load_config(p)


def test_priority_must_be_permutation(tmp_path: Path) -> None:
    p = _write(tmp_path, "[fusion]\npriority = ['avoid', 'avoid', 'goal', 'wall']\n")
    with pytest.raises(ConfigError, match=r"fusion\.priority: .*permutation"):
        load_config(p)


def test_bad_literal_and_robot_name(tmp_path: Path) -> None:
    p = _write(tmp_path, "[fusion]\nmethod = 'vote'\n[robot]\nname = 'P2 DX'\n")
    with pytest.raises(ConfigError) as ei:
        load_config(p)
    lines = str(ei.value).splitlines()
    assert len(lines) == 2
    assert lines[0].startswith(f"{p}: robot.name: String should match pattern")
    assert lines[1].startswith(f"{p}: fusion.method: Value error, 'vote' is no built-in (dif, ")


def test_invalid_toml_and_missing_file(tmp_path: Path) -> None:
    p = _write(tmp_path, "[fuzzy\n")
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(p))}: invalid TOML"):
        load_config(p)
    missing = tmp_path / "nope.toml"
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(missing))}: cannot read"):
        load_config(missing)


def test_frozen() -> None:
    cfg = Config()
    with pytest.raises(ValidationError):
        cfg.dif.memory = False  # type: ignore[misc]


def test_avoid_distances_ordered(tmp_path: Path) -> None:
    p = _write(tmp_path, "[controllers.avoid]\nd_stop_mm = 1200\n")
    with pytest.raises(ConfigError, match=r"controllers\.avoid: .*need d_stop_mm < d_slow_mm < influence_mm"):
        load_config(p)
