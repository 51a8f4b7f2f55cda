"""The Ray backend of the shard runner (`--backend ray`): identical shards to the local pool, every port on
127.0.0.1, kernel threads pinned per actor, a killed worker's shard retried, and clean errors.

The Ray tests start a real local cluster with 2 CPUs through `address="auto"` and shut it down again; they are skipped only where Ray is not installed (the `ray` extra).
The stand-in labeller of test_pipeline and the probe task below must import in the Ray workers: they
get this directory on PYTHONPATH (a locally started cluster inherits the driver's environment).
"""

import importlib.util
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import pytest

from test_pipeline import STUB
from wgp.config import load_run_config
from wgp.dataset import MANIFEST_NAME
from wgp.errors import ConfigError
from wgp.pipeline import run_label
from wgp.parallel import RAY_TEMP_PREFIX, map_shards

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
needs_ray = pytest.mark.skipif(importlib.util.find_spec("ray") is None,
                               reason="ray is not installed (pip install -e '.[ray]')")


@pytest.fixture
def ray_env(monkeypatch):
    """PYTHONPATH for the workers of the cluster `map_shards` starts, 2 CPUs (it takes this process's kernel
    threads, at least `workers`); no cluster left running afterwards."""
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), str(REPO), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.setenv("WARP_KERNELS_THREADS", "2")
    yield
    import ray

    assert not ray.is_initialized(), "map_shards left the Ray cluster it started running"


def _digests(out: Path) -> dict:
    return {s["index"]: (s["rows"], s["sha256"]) for s in json.loads((out / MANIFEST_NAME).read_text())["shards"]}


# ---- a probe task for map_shards, run in the Ray workers ------------------------------------------

def _listen_addresses(port: int) -> set[str]:
    """The local addresses of this machine's TCP sockets listening on `port` (/proc/net/tcp, tcp6; hex)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as f:
            for line in list(f)[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, p = local.rsplit(":", 1)
                if state == "0A" and int(p, 16) == port:  # 0A: LISTEN
                    found.add(addr)
    return found


_LOOPBACK = {"0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000"}  # 127.0.0.1, ::ffff:127.0.0.1, ::1


def probe_setup(marker_dir: str) -> dict:
    return {"marker_dir": Path(marker_dir), "pid": os.getpid()}


def probe_task(state: dict, index: int) -> dict:
    """Shard 1 kills its own worker process the first time it runs (SIGKILL, mid-shard)."""
    import ray

    marker = state["marker_dir"] / f"started-{index}"
    first = not marker.exists()
    if first:
        marker.write_text(str(os.getpid()))
        if index == 1:
            os.kill(os.getpid(), signal.SIGKILL)
    node = next(n for n in ray.nodes() if n["NodeID"] == ray.get_runtime_context().get_node_id())
    gcs_port = int(ray.get_runtime_context().gcs_address.rsplit(":", 1)[1])
    return {"index": index, "pid": os.getpid(), "threads": os.environ.get("WARP_KERNELS_THREADS"),
            "node_ip": node["NodeManagerAddress"], "gcs": ray.get_runtime_context().gcs_address,
            "listen": sorted(_listen_addresses(gcs_port) | _listen_addresses(node["NodeManagerPort"]))}


# ---- tests -----------------------------------------------------------------------------------------

@needs_ray
def test_ray_backend_gives_the_local_shards(tmp_path, ray_env):
    started = time.time() - 1
    cfg = load_run_config(preset="tiny")
    local = run_label(cfg, tmp_path / "local", workers=1, labeller=STUB)
    remote = run_label(cfg, tmp_path / "ray", workers=2, labeller=STUB, backend="ray")
    assert local.shards >= 3 and remote.candidates == local.candidates
    assert _digests(tmp_path / "ray") == _digests(tmp_path / "local")
    assert remote.bins == local.bins
    assert json.loads((tmp_path / "ray" / MANIFEST_NAME).read_text())["complete"]
    left = [f for f in Path(tempfile.gettempdir()).glob(RAY_TEMP_PREFIX + "*") if f.stat().st_mtime >= started]
    assert left == [], f"the local cluster's folder was left behind: {left}"


@needs_ray
def test_ray_binds_loopback_pins_threads_and_retries_a_killed_worker(tmp_path, ray_env):
    results = []
    map_shards([0, 1, 2, 3], lambda i: (i,), setup=probe_setup, setup_args=(str(tmp_path),), task=probe_task,
               workers=2, on_result=results.append, what="probe", backend="ray")
    assert sorted(r["index"] for r in results) == [0, 1, 2, 3], "a shard was lost or ran twice"
    killed = int((tmp_path / "started-1").read_text())
    assert next(r for r in results if r["index"] == 1)["pid"] != killed, "shard 1 was not rerun on a new worker"
    for r in results:
        assert r["node_ip"] == "127.0.0.1" and r["gcs"].startswith("127.0.0.1:"), r
        assert r["listen"] and set(r["listen"]) <= _LOOPBACK, f"a Ray port listens beyond 127.0.0.1: {r}"
        assert r["threads"] == "1", "each of 2 actors on 2 CPUs pins its kernels to 1 thread"
    assert len({r["pid"] for r in results}) >= 2, "the shards did not run on two actors"


def test_bad_backend_and_missing_ray_are_config_errors(tmp_path, monkeypatch):
    cfg = load_run_config(preset="tiny")
    with pytest.raises(ConfigError, match="backend must be one of local, ray"):
        run_label(cfg, tmp_path / "o", labeller=STUB, backend="spark")
    assert not (tmp_path / "o").exists()
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` fails as where the extra is missing
    with pytest.raises(ConfigError, match=r"needs the ray extra: pip install -e '\.\[ray\]'"):
        map_shards([0], lambda i: (i,), setup=probe_setup, setup_args=(str(tmp_path),), task=probe_task,
                   workers=1, on_result=print, what="probe", backend="ray")
