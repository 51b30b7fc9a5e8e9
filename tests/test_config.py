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
    # points change several keys together, each crossed with the grid
    f.write_text("overrides: [env.num_envs=8]\npoints:\n  - []\n"
                 "  - [env.reward.k_pos=33.3, env.reward.k_linvel=0.0333]\n"
                 "grid:\n  seed: [0, 1]\n")
    runs = load_sweep_file(f)
    assert runs == [["env.num_envs=8", "seed=0"], ["env.num_envs=8", "seed=1"],
                    ["env.num_envs=8", "env.reward.k_pos=33.3", "env.reward.k_linvel=0.0333",
                     "seed=0"],
                    ["env.num_envs=8", "env.reward.k_pos=33.3", "env.reward.k_linvel=0.0333",
                     "seed=1"]]
    assert load_config(overrides=runs[2]).env.reward.k_pos == pytest.approx(33.3)
    bad.write_text("points: [env.reward.k_pos=1]\n")
    with pytest.raises(ConfigError, match="list of lists"):
        load_sweep_file(bad)


def test_resolved_config_saved_and_reloadable(tmp_path):
    cfg = load_config(overrides=["env.num_envs=16", "humanoid.contact_mode=full"])
    path = save_config(cfg, tmp_path / "run1")
    assert load_config(path) == cfg


def test_the_shipped_recipe_sweep_is_one_vmapped_program():
    """experiments/sweeps/recipe_vs_phc.yaml: five points that differ only in traced
    hyperparameters (rl.sweep.check_vmap_grid accepts them), PHC's tracking point at a third
    of our k on the summed coordinates."""
    import pathlib

    from mjxrestore.rl.sweep import check_vmap_grid

    path = pathlib.Path(__file__).parents[1] / "experiments" / "sweeps" / "recipe_vs_phc.yaml"
    runs = load_sweep_file(path)
    cfgs = [load_config(overrides=r) for r in runs]
    assert len(cfgs) == 5 and all(c.train.vmap_sweep for c in cfgs)
    check_vmap_grid(cfgs, runs)
    assert cfgs[1].env.reward.k_pos == pytest.approx(cfgs[0].env.reward.k_pos / 3, rel=1e-3)
    assert cfgs[2].amp.reward_weight == 2.0 and cfgs[0].amp.reward_weight == 0.5


def test_pretrain_takes_the_sweep_file(monkeypatch, tmp_path):
    """`mjxrestore pretrain --file F k=v` hands the file and the overrides to pretrain_grid."""
    from mjxrestore import cli
    from mjxrestore.rl import run as R

    seen = {}
    monkeypatch.setattr(R, "pretrain_grid", lambda cfgs, overrides, force=False, sweep_file=None:
                        seen.update(overrides=list(overrides), file=sweep_file) or [])
    assert cli.main(["pretrain", "--file", str(tmp_path / "s.yaml"), "seed=3"]) == 0
    assert seen == {"overrides": ["seed=3"], "file": str(tmp_path / "s.yaml")}
