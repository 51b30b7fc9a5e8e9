"""Config system: defaults, YAML, dotted overrides, errors, sweeps, saving."""

import pytest

from mjxrestore.config import (Config, ConfigError, expand_grid, load_config, load_sweep_file,
                               save_config, split_top_level)


def test_defaults_are_typed_dataclasses():
    cfg = load_config()
    assert isinstance(cfg, Config)
    assert cfg.humanoid.contact_mode == "feet" and cfg.env.control_hz == 30.0
    assert type(cfg.humanoid).__name__ == "HumanoidConfig"


def test_yaml_then_overrides_in_order(tmp_path):
    f = tmp_path / "a.yaml"
    f.write_text("humanoid:\n  contact_mode: floor\n  iterations: 6\nenv:\n  num_envs: 64\n")
    cfg = load_config(f, overrides=["humanoid.iterations=2", "env.reward.w_pos=0.7",
                                    "humanoid.kp.legs=900"])
    assert cfg.humanoid.contact_mode == "floor" and cfg.humanoid.iterations == 2
    assert cfg.env.num_envs == 64 and cfg.env.reward.w_pos == 0.7
    assert cfg.humanoid.kp["legs"] == 900.0 and cfg.humanoid.kp["toes"] == 500.0


def test_shipped_yaml_matches_defaults():
    assert load_config("humanoid") == load_config()


def test_unknown_key_suggests_the_right_one():
    with pytest.raises(ConfigError, match=r"unknown key 'humanoid.iteration'.*humanoid.iterations"):
        load_config(overrides=["humanoid.iteration=3"])


def test_unknown_key_in_yaml_names_the_file(tmp_path):
    f = tmp_path / "bad.yaml"
    f.write_text("env:\n  num_env: 3\n")
    with pytest.raises(ConfigError, match=r"bad.yaml.*env.num_env"):
        load_config(f)


def test_wrong_type_and_invalid_value():
    with pytest.raises(ConfigError, match="humanoid.iterations"):
        load_config(overrides=["humanoid.iterations=many"])
    with pytest.raises(ConfigError, match="contact_mode"):
        load_config(overrides=["humanoid.contact_mode=sometimes"])
    with pytest.raises(ConfigError, match="key=value"):
        load_config(overrides=["humanoid.iterations"])
    with pytest.raises(ConfigError, match="sweep"):
        load_config(overrides=["humanoid.iterations=2,4"])


def test_grid_expansion_and_top_level_split():
    assert split_top_level("a,[1,2],'x,y'") == ["a", "[1,2]", "'x,y'"]
    grid = expand_grid(["a.b=1,2", "c=x", "d=[3,4]", "e=5,6"])
    assert len(grid) == 4
    assert grid[0] == ["a.b=1", "c=x", "d=[3,4]", "e=5"]
    assert grid[-1] == ["a.b=2", "c=x", "d=[3,4]", "e=6"]
    # Every grid point is a valid config.
    for point in expand_grid(["humanoid.iterations=2,4", "humanoid.solver=newton,cg"]):
        load_config(overrides=point)


def test_sweep_file(tmp_path):
    f = tmp_path / "sweep.yaml"
    f.write_text("overrides: [env.num_envs=8]\ngrid:\n  humanoid.iterations: [2, 4, 8]\n"
                 "  humanoid.contact_mode: [feet, floor]\n")
    runs = load_sweep_file(f)
    assert len(runs) == 6 and runs[0] == ["env.num_envs=8", "humanoid.iterations=2",
                                          "humanoid.contact_mode=feet"]
    assert load_config(overrides=runs[-1]).humanoid.contact_mode == "floor"
    bad = tmp_path / "bad.yaml"
    bad.write_text("grids: {}\n")
    with pytest.raises(ConfigError, match="unknown top-level keys"):
        load_sweep_file(bad)


def test_resolved_config_saved_and_reloadable(tmp_path):
    cfg = load_config(overrides=["env.num_envs=16", "humanoid.contact_mode=full"])
    path = save_config(cfg, tmp_path / "run1")
    assert load_config(path) == cfg
