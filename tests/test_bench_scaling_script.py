"""experiments/bench_scaling.py: the scaling efficiency by hand, and the replication check on two
forced CPU host devices (arrays only: MJX stepping on forced host devices deadlocks, see
test_trainer), where a copy that drifted on one device must show."""

import os
import pathlib
import subprocess
import sys
import textwrap

import pytest
from experiment_scripts import load_script

SCRIPT = pathlib.Path(__file__).resolve().parents[1] / "experiments" / "bench_scaling.py"


@pytest.fixture(scope="module")
def bs():
    return load_script("bench_scaling")


def test_efficiency_is_against_the_one_device_row_of_the_same_series(bs):
    rows = [{"series": "weak", "devices": 1, "train_steps_per_s": 100.0},
            {"series": "weak", "devices": 2, "train_steps_per_s": 180.0},
            {"series": "weak", "devices": 4, "error": "out of memory"},
            {"series": "strong", "devices": 2, "train_steps_per_s": 150.0}]
    out = bs.add_efficiency(rows)
    assert [r["efficiency"] for r in out] == [1.0, 0.9, None, None]  # strong: no 1-device row
    assert os.environ.get("NCCL_NVLS_ENABLE") == "0"  # importing the script turned it off


REPLICAS = textwrap.dedent("""
    import os, sys, importlib.util
    os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
    os.environ["JAX_PLATFORMS"] = "cpu"
    import jax, numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
    spec = importlib.util.spec_from_file_location("bench_scaling", sys.argv[1])
    bs = importlib.util.module_from_spec(spec); sys.modules["bench_scaling"] = bs
    spec.loader.exec_module(bs)
    d0, d1 = jax.devices()
    mesh = Mesh(np.array([d0, d1]), ("d",))
    rep, split = NamedSharding(mesh, P()), NamedSharding(mesh, P("d"))
    w = np.arange(6, dtype=np.float32).reshape(2, 3)
    same = {"w": jax.device_put(w, rep), "key": jax.device_put(jax.random.key(0), rep),
            "envs": jax.device_put(np.arange(8.0), split)}  # halves differ: not a replica
    assert bs.replica_spread(same) == 0.0
    drift = w.copy(); drift[1, 2] += 0.25
    bad = jax.make_array_from_single_device_arrays(
        w.shape, rep, [jax.device_put(w, d0), jax.device_put(drift, d1)])
    got = bs.replica_spread({**same, "bad": bad})
    assert abs(got - 0.25) < 1e-6, got
    assert bs.replica_spread(jax.device_put(w, d0)) == 0.0  # one device: nothing to compare
    print("REPLICAS-OK")
""")


def test_replica_spread_finds_a_copy_that_differs(tmp_path):
    script = tmp_path / "replicas.py"
    script.write_text(REPLICAS)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    r = subprocess.run([sys.executable, str(script), str(SCRIPT)], capture_output=True,
                       text=True, timeout=300, env=env)
    assert r.returncode == 0 and "REPLICAS-OK" in r.stdout, r.stdout[-2000:] + r.stderr[-3000:]
