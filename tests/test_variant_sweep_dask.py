"""Sweeps on Dask (issue 16): the same table as a serial run, with the cut's own worker
processes inside the Dask workers.

Daemonic processes cannot fork children, and a Dask worker under its nanny is daemonic
by default: the LocalCluster that ``--executor dask`` starts runs non-daemonic workers
(the cut forks its pool there as in a serial run), and in a daemonic process (an
outside cluster's worker, ``--scheduler``) the cut unions the same runs in-process. Both
are checked here: the fallback directly, and each executor's table against the serial one.
"""
from __future__ import annotations

import csv
import hashlib
import json
import multiprocessing as mp
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
CAP = (REPO / "cases" / "paper-ellipsoid-cap.toml").read_text()
assert "max_surface_tilt_deg = 12.0" in CAP
SMALL = CAP.replace("max_surface_tilt_deg = 12.0", "max_surface_tilt_deg = 7.0")  # a smaller patch: fewer steps, the same checks
SWEEP = """\
[sweep]
base = "base.toml"
formats = ["json", "csv"]
[sweep.grid]
"toolpath.stepover" = [1.0, 1.5]
"""


def cli(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "psk_verify", *map(str, args)], capture_output=True, text=True, env=env, timeout=900)


def table(folder: Path) -> list[dict]:
    with open(folder / "sweep.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        assert float(r.pop("time_s")) > 0
    return rows


def assert_same_outputs(a: Path, b: Path) -> None:
    """Identical tables apart from time_s, identical program.csv per variant, summary.json
    equal apart from its ``run`` field (timings, versions)."""
    ta, tb = table(a), table(b)
    assert ta == tb
    assert (a / "sweep.csv").read_text().splitlines()[0] == (b / "sweep.csv").read_text().splitlines()[0]
    for row in ta:
        va, vb = a / "variants" / row["variant"], b / "variants" / row["variant"]
        assert (va / "program.csv").read_bytes() == (vb / "program.csv").read_bytes()
        sa, sb = (json.loads((v / "summary.json").read_text()) for v in (va, vb))
        sa.pop("run"), sb.pop("run")
        assert sa == sb


@pytest.fixture(scope="module")
def serial(tmp_path_factory):
    d = tmp_path_factory.mktemp("sweep")
    (d / "base.toml").write_text(SMALL)
    (d / "s.toml").write_text(SWEEP)
    r = cli("sweep", d / "s.toml", "--out", d / "serial")
    assert r.returncode in (0, 1), r.stderr
    d.joinpath("status").write_text(str(r.returncode))
    rows = table(d / "serial")
    assert all(row["cut_max_gouge_mm"] != "" and row["worst_leg_leg_mm"] != "" for row in rows)  # the scene and the cut ran
    assert float(rows[0]["cut_scallop_max_mm"]) < float(rows[1]["cut_scallop_max_mm"])  # a wider step-over leaves higher scallops
    return d


def test_the_cut_unions_in_process_inside_a_daemonic_process():
    from psk_verify.cut.polytopes import sphere_polytope
    from psk_verify.cut.stock import Stock, stock_manifold
    from psk_verify.cut.unions import manifold_cut
    from psk_verify.geometry.surface import Plane

    x = np.arange(0.0, 10.01, 0.5)
    cl = np.concatenate([np.stack([x, np.full_like(x, y), np.zeros_like(x)], 1) for y in (0.0, 1.0, 2.0)])
    unit, _, _ = sphere_polytope(2.5, 0.04)
    stock = stock_manifold(Stock(box=np.array([[-4, -4, -3], [14, 6, 0.5]])), Plane(((-40.0, -40.0), (40.0, 40.0)), 10.0), 0.02)

    def digest(mc) -> tuple:
        return (mc.volume_after, hashlib.sha256(mc.vertices.tobytes()).hexdigest(), len(mc.worker_peak_rss_mb))

    here = manifold_cut(stock, cl[:-1], cl[1:], unit, workers=2, batch=7, min_parallel=0)
    assert here.workers == 2 and len(here.worker_peak_rss_mb) >= 1  # forked its pool

    ctx = mp.get_context("fork")
    q = ctx.Queue()

    def child():
        try:
            q.put(("ok", digest(manifold_cut(stock, cl[:-1], cl[1:], unit, workers=2, batch=7, min_parallel=0))))
        except BaseException as exc:  # without the fallback: "daemonic processes are not allowed to have children"
            q.put(("error", repr(exc)))

    p = ctx.Process(target=child, daemon=True)
    p.start()
    status, got = q.get(timeout=300)
    p.join(60)
    assert status == "ok", got
    volume, vertices, pools = got
    assert pools == 0  # no pool forked in the daemonic process
    assert (volume, vertices) == digest(here)[:2]  # the same runs, the same solid, bit for bit


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_dask_local_cluster_gives_the_serial_table(serial):
    r = cli("sweep", serial / "s.toml", "--out", serial / "dask", "--executor", "dask", "--workers", "2")
    assert str(r.returncode) == (serial / "status").read_text(), r.stderr
    assert r.stderr.count("psk-verify sweep: [") == 2  # one progress line per finished variant
    assert_same_outputs(serial / "serial", serial / "dask")


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_the_local_cluster_workers_are_not_daemonic():
    from psk_verify.sweep.run import _Dask

    d = _Dask(None, 2, None)
    try:
        flags = d.client.run(lambda: __import__("multiprocessing").current_process().daemon)
        threads = d.client.nthreads()
    finally:
        d.close()
    assert len(flags) == 2 and not any(flags.values())
    assert sorted(threads.values()) == [1, 1]  # one thread each
    import dask

    assert dask.config.get("distributed.worker.daemon") is True  # the setting ends with the cluster


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_scheduler_runs_on_a_cluster_started_here(serial, monkeypatch):
    from dask.distributed import Client, LocalCluster

    monkeypatch.setenv("PYTHONPATH", str(REPO))  # the workers import this psk_verify
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        with Client(cluster) as client:
            daemonic = client.run(lambda: __import__("multiprocessing").current_process().daemon)
        assert all(daemonic.values())  # Dask's default: the cut's in-process fallback is what runs there
        r = cli("sweep", serial / "s.toml", "--out", serial / "remote", "--scheduler", cluster.scheduler_address)
    assert str(r.returncode) == (serial / "status").read_text(), r.stderr
    assert_same_outputs(serial / "serial", serial / "remote")


def test_an_unreachable_scheduler_is_one_line_exit_2(tmp_path):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text(SWEEP.replace('formats = ["json", "csv"]', 'checks = "none"'))
    r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out", "--scheduler", "tcp://127.0.0.1:9")
    assert r.returncode == 2, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "--scheduler" in r.stderr
    assert not (tmp_path / "out").exists()
