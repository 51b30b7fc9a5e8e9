"""rl.checkpoint's training-state files: bounded parts, a manifest that is the commit, and clear
errors for a missing or corrupt part or a state of another structure (small synthetic pytrees; the
resume of a real training is in test_trainer.py)."""

import json
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjxrestore.rl import checkpoint as C


class S(NamedTuple):
    params: dict
    opt: tuple
    env: np.ndarray
    it: np.ndarray


def _state(seed=0, n=300):
    r = np.random.default_rng(seed)
    return S(params={"w": r.normal(size=(n, 3)).astype(np.float32),
                     "b": r.normal(size=(3,)).astype(np.float32)},
             opt=(r.integers(0, 9, size=(5,)).astype(np.int32), np.zeros((4, 0), np.float32),
                  jnp.asarray(r.normal(size=(7,)), jnp.bfloat16)),
             env=r.normal(size=(16, 10)).astype(np.float32), it=np.int32(seed))


def _equal(a, b):
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        assert np.asarray(x).dtype == np.asarray(y).dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_round_trip_is_exact_in_parts_within_the_limit(tmp_path):
    state = _state(1)
    m = C.save_train_state(tmp_path, state, {"iteration": 1}, part_bytes=1000)
    sizes = [p["bytes"] for p in m["parts"]]
    assert len(sizes) == 5 and max(sizes) <= 1000  # 4,290 bytes
    assert sum(sizes) == sum(C.train_state_nbytes(state).values()) == m["total_bytes"]
    for p in m["parts"]:
        assert (tmp_path / p["file"]).stat().st_size <= 1000
    loaded, extra = C.load_train_state(tmp_path, _state(2))
    _equal(loaded, state)
    assert extra == {"iteration": 1} and C.has_train_state(tmp_path)


def test_a_new_save_replaces_the_old_parts_and_omits_what_it_is_told(tmp_path):
    C.save_train_state(tmp_path, _state(1), part_bytes=1000)
    C.save_train_state(tmp_path, _state(3), part_bytes=1000, omit=("env",))
    names = sorted(f.name for f in tmp_path.iterdir())
    assert names == [f"state-b.0{k}" for k in range(4)] + ["state.json"]  # 4,290 - 640 bytes
    like = _state(4)
    loaded, _ = C.load_train_state(tmp_path, like)
    np.testing.assert_array_equal(loaded.env, like.env)  # not saved: the state loaded into's
    _equal(loaded._replace(env=None), _state(3)._replace(env=None))
    with pytest.raises(ValueError, match="omit names"):
        C.save_train_state(tmp_path, _state(3), omit=("envs",))


def test_a_save_killed_before_its_manifest_leaves_the_previous_state(tmp_path, monkeypatch):
    C.save_train_state(tmp_path, _state(1), part_bytes=1000)

    def killed(path, text):
        raise KeyboardInterrupt

    monkeypatch.setattr(C, "atomic_write_text", killed)
    with pytest.raises(KeyboardInterrupt):
        C.save_train_state(tmp_path, _state(5), part_bytes=1000)
    monkeypatch.undo()
    loaded, _ = C.load_train_state(tmp_path, _state(2))
    _equal(loaded, _state(1))
    C.save_train_state(tmp_path, _state(6), part_bytes=1000)  # the orphaned parts are cleared
    assert len(list(tmp_path.iterdir())) == 6


def test_missing_or_corrupt_parts_are_errors_naming_the_file(tmp_path):
    C.save_train_state(tmp_path, _state(1), part_bytes=1000)
    part = tmp_path / "state-a.02"
    blob = bytearray(part.read_bytes())
    blob[10] ^= 1
    part.write_bytes(bytes(blob))
    with pytest.raises(ValueError, match=r"state-a\.02: corrupt part .* expects 1000 bytes"):
        C.load_train_state(tmp_path, _state(2))
    part.unlink()
    with pytest.raises(FileNotFoundError, match=r"state-a\.02: part missing"):
        C.load_train_state(tmp_path, _state(2))
    with pytest.raises(FileNotFoundError, match="no training state here"):
        C.load_train_state(tmp_path / "nothing", _state(2))


def test_a_state_of_another_structure_is_refused_before_reading_parts(tmp_path):
    C.save_train_state(tmp_path, _state(1), part_bytes=1000)
    (tmp_path / "state-a.00").unlink()  # the structure is checked first
    with pytest.raises(ValueError, match=r"leaf \.params\['w'\] is float32\[300, 3\] in the file, "
                                         r"but .* float32\[200, 3\]"):
        C.load_train_state(tmp_path, _state(2, n=200))
    with pytest.raises(ValueError, match="another kind of state"):
        C.load_train_state(tmp_path, {"w": np.zeros(3)})
    manifest = json.loads((tmp_path / "state.json").read_text())
    (tmp_path / "state.json").write_text(json.dumps({**manifest, "format": "x"}))
    with pytest.raises(ValueError, match="not an mjxrestore training-state manifest"):
        C.load_train_state(tmp_path, _state(2))


def test_subtrees_without_the_structure(tmp_path):
    state = _state(1)
    C.save_train_state(tmp_path, state)
    sub = C.train_state_subtree(tmp_path, ".params")
    assert sorted(sub) == ["b", "w"]
    np.testing.assert_array_equal(sub["w"], state.params["w"])
    with pytest.raises(KeyError, match="no stored leaf"):
        C.train_state_subtree(tmp_path, ".nothing")
