"""Checkpoints of the full training state with Orbax, and training states in files of bounded size.

Orbax writes each step into a temporary folder and renames it when complete, so a run killed
mid-save leaves the previous checkpoint as the latest complete one; `latest_step` only ever sees
finished ones. The resolved config is stored beside the checkpoints (`config.yaml`) by the trainer.

Policy exports (the controller alone, small enough to ship) are `rl.export`'s; a saved training
state gives one through `policy_from_train_state`.

Training states in files of bounded size (`save_train_state` / `load_train_state`), for a state that
travels between machines whose calls return at most a few files of at most 16 MiB each: the leaves'
raw bytes, in tree order, split into parts (`state-a.00`, `state-a.01`, ...) with a JSON manifest
(`state.json`: every leaf's path, shape and dtype, each part's size and sha256, and the caller's
`extra`). The manifest is the commit: new parts are written under the other slot's names
(`state-b.*`) before it is replaced, and the old slot's parts are removed after, so a run killed
mid-save leaves the previous complete state. Lossless: the bytes are the arrays'.
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import re
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from mjxrestore.outputs import atomic_write_text
from mjxrestore.rl.export import PolicyExport, PolicyHeader, PolicyParams


class Checkpointer:
    """Save/restore a training-state pytree every `every` iterations, keeping the last `keep`."""

    def __init__(self, directory: str | os.PathLike, every: int = 50, keep: int = 3):
        self.directory = pathlib.Path(directory).absolute()
        self.every = int(every)
        options = ocp.CheckpointManagerOptions(max_to_keep=keep, create=True,
                                               enable_async_checkpointing=False)
        self._manager = ocp.CheckpointManager(self.directory, options=options)

    def latest_step(self) -> int | None:
        return self._manager.latest_step()

    def should_save(self, step: int) -> bool:
        return self.every > 0 and step % self.every == 0

    def save(self, step: int, state: Any, force: bool = False) -> bool:
        if not (force or self.should_save(step)):
            return False
        payload = _payload(jax.device_get(state))
        self._manager.save(step, args=ocp.args.StandardSave(payload), force=True)
        self._manager.wait_until_finished()
        return True

    def restore(self, like: Any, step: int | None = None) -> tuple[int, Any]:
        """Restore `step` (default: latest) into the structure of `like`."""
        step = self.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"{self.directory}: no complete checkpoint to resume from")
        leaves, treedef = jax.tree_util.tree_flatten(jax.device_get(like))
        abstract = _payload(jax.device_get(like))
        restored = self._manager.restore(step, args=ocp.args.StandardRestore(abstract))
        out = [restored[str(i)] if str(i) in restored
               else np.zeros(np.shape(x), np.asarray(x).dtype) for i, x in enumerate(leaves)]
        return step, jax.tree_util.tree_unflatten(treedef, out)

    def close(self):
        self._manager.close()


def _payload(state) -> dict:
    """The state's leaves by position, without empty arrays (Orbax cannot store those; mjx.Data
    has some, e.g. `act` of a model without actuator state). `restore` refills them from the
    structure it is given."""
    leaves = jax.tree_util.tree_leaves(state)
    return {str(i): np.asarray(x) for i, x in enumerate(leaves) if np.size(x) > 0}


TRAIN_STATE_FORMAT = "mjxrestore.train_state"
TRAIN_STATE_MANIFEST = "state.json"
PART_BYTES = 16 * 2**20 - 2**16   # a returned file may have 16 MiB; 64 KiB to spare
_PART = re.compile(r"^state-[ab]\.\d{2,}(\.tmp)?$")


def _leaf_table(state) -> list[tuple[str, str, Any]]:
    """(path, top-level field, leaf) of every leaf, in tree order."""
    out = []
    for path, x in jax.tree_util.tree_flatten_with_path(state)[0]:
        top = path[0] if path else None
        name = getattr(top, "name", getattr(top, "key", getattr(top, "idx", "")))
        out.append((jax.tree_util.keystr(path), str(name), x))
    return out


def train_state_nbytes(state) -> dict[str, int]:
    """Bytes per top-level field of a state (arrays or ShapeDtypeStructs), in tree order: what
    `save_train_state` writes for each."""
    sizes: dict[str, int] = {}
    for _, top, x in _leaf_table(state):
        sizes[top] = sizes.get(top, 0) + int(np.prod(np.shape(x))) * np.dtype(x.dtype).itemsize
    return sizes


def has_train_state(directory) -> bool:
    return (pathlib.Path(directory) / TRAIN_STATE_MANIFEST).is_file()


def _atomic_write_bytes(path: pathlib.Path, blob: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _read_manifest(directory: pathlib.Path) -> dict:
    path = directory / TRAIN_STATE_MANIFEST
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no training state here (expected {TRAIN_STATE_MANIFEST} "
                                f"and its parts, written by save_train_state)")
    try:
        manifest = json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not a readable training-state manifest ({e})") from None
    if manifest.get("format") != TRAIN_STATE_FORMAT or manifest.get("version") != 1:
        raise ValueError(f"{path}: not an mjxrestore training-state manifest (format "
                         f"{manifest.get('format')!r}, version {manifest.get('version')!r}; "
                         f"expected {TRAIN_STATE_FORMAT!r}, 1)")
    return manifest


def save_train_state(directory, state, extra: dict | None = None, *, omit=(),
                     part_bytes: int = PART_BYTES) -> dict:
    """Write every leaf of `state` (a pytree of arrays, e.g. a TrainState) to `directory` as
    parts of at most `part_bytes` bytes plus the manifest; returns the manifest.

    `omit`: top-level fields not written (e.g. a GPU run's env states, a GiB at 8192 envs):
    `load_train_state` takes them from the state it loads into. `extra`: JSON-able data kept in
    the manifest (iteration, clip weights, ...)."""
    directory = pathlib.Path(directory)
    if int(part_bytes) < 1:
        raise ValueError(f"save_train_state: part_bytes must be >= 1, got {part_bytes}")
    table = _leaf_table(state)
    tops = list(dict.fromkeys(top for _, top, _ in table))
    unknown = sorted(set(omit) - set(tops))
    if unknown:
        raise ValueError(f"save_train_state: omit names {unknown}, the state's fields are {tops}")
    directory.mkdir(parents=True, exist_ok=True)
    for f in directory.iterdir():  # leftovers of a save that was killed
        if _PART.match(f.name) and f.name.endswith(".tmp"):
            f.unlink()
    slot = "a"
    if has_train_state(directory):
        try:
            old = _read_manifest(directory)
            slot = "b" if old["parts"] and old["parts"][0]["file"].startswith("state-a") else "a"
        except (ValueError, KeyError, IndexError):
            slot = "a"  # an unreadable earlier manifest: its parts are not a state to keep
    leaves, chunks = [], []
    for path, top, x in table:
        stored = top not in omit
        arr = np.ascontiguousarray(jax.device_get(x)) if stored else None
        shape = list(np.shape(x))
        dtype = np.dtype(x.dtype)
        leaves.append({"path": path, "shape": shape, "dtype": dtype.name, "stored": stored})
        if stored:
            chunks.append(arr.tobytes())
    blob = b"".join(chunks)
    del chunks
    parts = []
    for k, start in enumerate(range(0, max(len(blob), 1), int(part_bytes))):
        piece = blob[start:start + int(part_bytes)]
        name = f"state-{slot}.{k:02d}"
        _atomic_write_bytes(directory / name, piece)
        parts.append({"file": name, "bytes": len(piece),
                      "sha256": hashlib.sha256(piece).hexdigest()})
    manifest = {"format": TRAIN_STATE_FORMAT, "version": 1, "total_bytes": len(blob),
                "omitted": [t for t in tops if t in omit], "parts": parts, "leaves": leaves,
                "extra": extra or {}}
    atomic_write_text(str(directory / TRAIN_STATE_MANIFEST), json.dumps(manifest, indent=1))
    keep = {p["file"] for p in parts}
    for f in directory.iterdir():  # the previous slot's parts, now unreferenced
        if _PART.match(f.name) and f.name not in keep:
            f.unlink()
    return manifest


def write_train_state_extra(directory, extra: dict) -> dict:
    """Replace the `extra` of the state in `directory` (the parts stay); atomic like a save."""
    directory = pathlib.Path(directory)
    manifest = _read_manifest(directory)
    manifest["extra"] = extra
    atomic_write_text(str(directory / TRAIN_STATE_MANIFEST), json.dumps(manifest, indent=1))
    return manifest


def read_train_state_extra(directory) -> dict:
    return _read_manifest(pathlib.Path(directory)).get("extra", {})


def _read_blob(directory: pathlib.Path, manifest: dict) -> bytes:
    """The parts' bytes, each checked for presence, size and sha256."""
    where = directory / TRAIN_STATE_MANIFEST
    blobs = []
    for part in manifest["parts"]:
        f = directory / part["file"]
        if not f.is_file():
            raise FileNotFoundError(f"{f}: part missing ({part['bytes']} bytes expected by "
                                    f"{where})")
        data = f.read_bytes()
        digest = hashlib.sha256(data).hexdigest()
        if len(data) != part["bytes"] or digest != part["sha256"]:
            raise ValueError(f"{f}: corrupt part ({len(data)} bytes, sha256 {digest[:12]}...; "
                             f"{where} expects {part['bytes']} bytes, sha256 "
                             f"{part['sha256'][:12]}...)")
        blobs.append(data)
    blob = b"".join(blobs)
    if len(blob) != manifest["total_bytes"]:
        raise ValueError(f"{where}: the parts hold {len(blob)} bytes, the manifest says "
                         f"{manifest['total_bytes']}")
    return blob


def _stored_arrays(manifest: dict, blob: bytes):
    """(path, array) of every stored leaf, in order."""
    offset = 0
    for leaf in manifest["leaves"]:
        if not leaf["stored"]:
            continue
        dtype = jax.numpy.dtype(leaf["dtype"])  # numpy's, or ml_dtypes' (bfloat16)
        count = int(np.prod(leaf["shape"]))
        yield leaf["path"], (np.frombuffer(blob, dtype, count=count, offset=offset)
                             .reshape(leaf["shape"]).copy())
        offset += count * dtype.itemsize


def load_train_state(directory, like) -> tuple[Any, dict]:
    """(state, extra): the state saved in `directory` in the structure of `like` (arrays or
    ShapeDtypeStructs), whose leaves also fill the fields the save omitted.

    Everything is checked before any array is built: the manifest's leaves (path, shape, dtype)
    against `like`'s, and each part's presence, size and sha256; a mismatch is an error that names
    the file and what was expected."""
    directory = pathlib.Path(directory)
    manifest = _read_manifest(directory)
    where = directory / TRAIN_STATE_MANIFEST
    omitted = set(manifest["omitted"])
    table = _leaf_table(like)
    mine = [(p, x) for p, t, x in table if t not in omitted]
    saved = [leaf for leaf in manifest["leaves"] if leaf["stored"]]
    if len(mine) != len(saved):
        raise ValueError(f"{where}: holds {len(saved)} stored leaves, the state to load into "
                         f"has {len(mine)} in those fields: another kind of state")
    for (path, x), leaf in zip(mine, saved):
        want = (path, list(np.shape(x)), np.dtype(x.dtype).name)
        got = (leaf["path"], leaf["shape"], leaf["dtype"])
        if want != got:
            raise ValueError(f"{where}: leaf {got[0]} is {got[2]}{got[1]} in the file, but the "
                             f"state to load into has {want[0]} as {want[2]}{want[1]} (another "
                             f"network, env count or config?)")
    stored = iter(_stored_arrays(manifest, _read_blob(directory, manifest)))
    out = [x if top in omitted else next(stored)[1] for _, top, x in table]
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(like), out), \
        manifest.get("extra", {})


_KEY = re.compile(r"\.(\w+)|\['([^']*)'\]|\[(\d+)\]")


def train_state_subtree(directory, prefix: str) -> dict:
    """The stored leaves under `prefix` (a path as `jax.tree_util.keystr` writes it, e.g.
    ".params.policy") as nested dicts, without the state's structure: what a policy export needs
    from a saved training state (`policy_from_train_state`)."""
    directory = pathlib.Path(directory)
    manifest = _read_manifest(directory)
    tree: dict = {}
    for path, x in _stored_arrays(manifest, _read_blob(directory, manifest)):
        if not path.startswith(prefix):
            continue
        keys = [next(g for g in m.groups() if g is not None)
                for m in _KEY.finditer(path[len(prefix):])]
        if not keys:
            raise ValueError(f"train_state_subtree: {prefix!r} is a leaf, not a subtree")
        node = tree
        for k in keys[:-1]:
            node = node.setdefault(k, {})
        node[keys[-1]] = x
    if not tree:
        raise KeyError(f"{directory / TRAIN_STATE_MANIFEST}: no stored leaf under {prefix!r}")
    return tree


def policy_from_train_state(directory) -> PolicyExport:
    """The export of a TrainState saved by `save_train_state` with the policy header in its extra
    (`policy_header`, as `PolicyHeader.to_json` writes it): what `save_policy` writes."""
    where = pathlib.Path(directory) / TRAIN_STATE_MANIFEST
    header = read_train_state_extra(directory).get("policy_header")
    if header is None:
        raise ValueError(f"{where}: no policy_header in its extra (written by pretrain_gpu.py); "
                         f"cannot export a policy")
    params = PolicyParams.from_payload({
        "policy": train_state_subtree(directory, ".params.policy"),
        "value": train_state_subtree(directory, ".params.value"),
        "obs_stats": train_state_subtree(directory, ".obs_stats")})
    return PolicyExport(params, PolicyHeader.from_json(header, f"{where}: policy_header"))
