"""Pipeline configuration: TOML stage tables override defaults, bad keys and values are ConfigErrors, the hash
follows every output-affecting field (the polish step included)."""

from __future__ import annotations

from pathlib import Path

import pytest

from gbc_mj.config import PipelineConfig, load_pipeline_config
from gbc_mj.errors import ConfigError
from gbc_mj.retarget.polish import PolishConfig


def test_stage_tables_override_defaults(tmp_path: Path) -> None:
    f = tmp_path / "p.toml"
    f.write_text("fps = 30.0\n[polish]\nsteps = 0\n[replay]\ncontact_tol_m = 0.02\ngeom_margin_m = 0.06\n")
    cfg = load_pipeline_config(f, flipped=True)
    assert cfg.fps == 30.0 and cfg.flipped and cfg.polish == PolishConfig(steps=0)
    assert cfg.replay.contact_tol_m == 0.02 and cfg.replay.geom_margin_m == 0.06
    assert cfg.post == PipelineConfig().post  # untouched tables keep their defaults


def test_polish_changes_the_config_hash() -> None:
    assert PipelineConfig().hash() != PipelineConfig(polish=PolishConfig(steps=0)).hash()
    assert PipelineConfig().hash() == PipelineConfig(polish=PolishConfig()).hash()


@pytest.mark.parametrize("text, words", [
    ("[polish]\nsteps = -1\n", "steps"),
    ("[polish]\nsteps_ = 1\n", "unknown key 'steps_'"),
    ("nonsense = 1\n", "unknown key 'nonsense'"),
    ("[polish\n", "cannot read"),
])
def test_bad_files_name_the_problem(tmp_path: Path, text: str, words: str) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=words) as err:
        load_pipeline_config(f)
    assert "bad.toml" in str(err.value)
