"""A store shared by several runs: per-task claims, the stale-claim rule, the heartbeat, what
status shows, and two campaigns started at once on one store computing each task once."""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import xarray as xr

from pipeline import api, cli
from pipeline.campaign import expand, parse_campaign
from pipeline.store import Store
from pipeline.store.claims import Claims
from pipeline.store.machine import machine_tag

ROOT = Path(__file__).resolve().parent.parent


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _plant(claims: Claims, key: str, *, machine: str, pid: int, age: float = 0.0) -> None:
    """A claim of another run, ``age`` seconds since its last heartbeat."""
    claims.dir.mkdir(parents=True, exist_ok=True)
    path = claims.path(key)
    path.write_text(json.dumps({"run_id": "other", "host": "elsewhere", "machine": machine,
                                "pid": pid, "campaign": "c", "since": "t"}))
    t = time.time() - age
    os.utime(path, (t, t))


def test_claims_are_exclusive_and_released(tmp_path):
    a = Claims(tmp_path, run_id="A")
    b = Claims(tmp_path, run_id="B")
    assert a.acquire(["k1", "k2"]) == (["k1", "k2"], {})
    mine, others = b.acquire(["k1", "k2", "k3"])
    assert mine == ["k3"] and set(others) == {"k1", "k2"} and others["k1"]["run_id"] == "A"
    assert a.acquire(["k1"])[0] == ["k1"]          # a run's own claim is its own
    a.release(["k1"])
    assert b.acquire(["k1"])[0] == ["k1"]
    a.release(["k1"])                              # not A's any more: left alone
    assert b.read("k1")[0]["run_id"] == "B"
    b.release_all()
    a.release_all()
    assert not any(p.suffix == ".claim" for p in a.dir.iterdir())
    left = a.dir / f".clock-{machine_tag()}-{_dead_pid()}-0badf00d"   # a killed run's clock
    left.write_text("")
    Claims(tmp_path, run_id="C").acquire(["k9"])
    assert not left.exists()


def test_the_stale_claim_rule(tmp_path):
    b = Claims(tmp_path, run_id="B", timeout=60.0)
    here, there = machine_tag(), "0badf00d"
    _plant(b, "dead-here", machine=here, pid=_dead_pid())             # a run killed here
    _plant(b, "alive-here", machine=here, pid=os.getpid(), age=5)     # alive and beating
    _plant(b, "reused-here", machine=here, pid=os.getpid(), age=61)   # a reused pid: silent
    _plant(b, "fresh-there", machine=there, pid=1, age=5)             # another host, beating
    _plant(b, "silent-there", machine=there, pid=1, age=61)           # another host, silent
    b.path("garbled").write_bytes(b"\xff not json")
    mine, others = b.acquire(["dead-here", "alive-here", "reused-here", "fresh-there",
                              "silent-there", "garbled"])
    assert sorted(mine) == ["dead-here", "garbled", "reused-here", "silent-there"]
    assert sorted(others) == ["alive-here", "fresh-there"]
    assert b.read("dead-here")[0]["run_id"] == "B"


def test_the_heartbeat_keeps_a_long_task_claimed(tmp_path, caplog):
    a = Claims(tmp_path, run_id="A", timeout=0.5)
    a.owner["machine"] = "0badf00d"   # as if on another host: only the heartbeat speaks for it
    b = Claims(tmp_path, run_id="B", timeout=0.5)
    with a.heartbeat():
        assert a.acquire(["k"])[0] == ["k"]
        time.sleep(1.2)                 # more than twice the timeout
        assert b.acquire(["k"]) == ([], {"k": a.read("k")[0]})
    time.sleep(0.7)                     # no heartbeat any more: stale
    assert b.acquire(["k"])[0] == ["k"]
    with caplog.at_level("WARNING", logger="pipeline"):
        a.refresh()                     # A notices it lost the claim
    assert "this run's claim was taken over by run B" in caplog.text and not a.held


def test_status_shows_tasks_in_progress(results, capsys, write_campaign):
    path = write_campaign("scene: energy\nname: prog\ngrid:\n  E: [1.0e8, 2.0e8, 3.0e8]\n",
                          name="prog")
    c = parse_campaign(path.read_text(), default_name="prog")
    keys = [t.key for t in expand(c)]
    Store().prepare()
    other = Claims(results, run_id="run-7")
    other.acquire(keys[:2])
    counts = api.status(c)
    assert counts["running"] == 2 and counts["missing"] == 1
    assert cli.main(["status", str(path)]) == 0
    out = capsys.readouterr().out
    assert "running 2" in out and "in progress: 2 task(s) in run run-7" in out
    clocks = [p.name for p in other.dir.iterdir() if p.name.startswith(".clock")]
    assert clocks == [other._clock.name]                    # the claiming run's clock only
    other.release_all()
    assert api.status(c)["running"] == 0
    assert not list(other.dir.iterdir())


CAMPAIGN = """\
scene: energy
name: shared
grid:
  lattice: [sc, bcc]
  E: [1.0e8, 1.5e8, 2.0e8, 2.5e8]
params:
  N: 250
  accuracy: 1.0e-6
"""


def test_two_campaigns_started_at_once_compute_each_task_once(tmp_path, results):
    path = tmp_path / "shared.yaml"
    path.write_text(CAMPAIGN)
    env = dict(os.environ, ELECTROSTRICTION_RESULTS=str(results),
               PYTHONPATH=os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]))
    cmd = [sys.executable, "-m", "pipeline", "campaign", str(path), "--workers", "1",
           "--quiet"]
    runs = [subprocess.Popen(cmd, env=env, cwd=ROOT, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [r.communicate(timeout=600) for r in runs]
    assert [r.returncode for r in runs] == [0, 0], [o[1][-2000:] for o in outs]
    log = Store(results).runs()
    starts = [e for e in log if e["event"] == "start"]
    ends = [e for e in log if e["event"] == "end"]
    assert len(starts) == len(ends) == 2
    # the two runs overlapped: the second started planning before the first had finished
    assert max(e["time"] for e in starts) <= min(e["time"] for e in ends)
    computed = [k for e in ends for k in e["computed"]]
    unique = {t.key for t in expand(parse_campaign(CAMPAIGN))}
    assert len(computed) == len(set(computed)) == len(unique) == 8   # each task once
    assert set(computed) == unique
    waited = [o[1] for o in outs if "being computed by another run" in o[1]]
    assert waited, "neither run waited for the other"
    cube = api.load("shared", results=results, rebuild=False)
    assert (cube["status"].values == "converged").all()
    assert not list((results / "claims").glob("*.claim"))   # every claim released


def test_a_run_takes_over_a_dead_runs_claims_and_leaves_a_live_runs_to_it(results):
    c = parse_campaign("scene: theory\nname: takeover\ngrid:\n  E: [1.0e8, 2.0e8, 3.0e8]\n")
    keys = [t.key for t in expand(c)]
    Store().prepare()
    planted = Claims(results, run_id="planted")
    _plant(planted, keys[0], machine=machine_tag(), pid=_dead_pid())   # killed with -9 here
    _plant(planted, keys[1], machine="0badf00d", pid=1)                # alive on another host
    cube = api.run_campaign(c, workers=1, progress=False, wait=False)
    status = dict(zip(cube["task_key"].values.tolist(), cube["status"].values.tolist()))
    assert status[keys[0]] == "converged" and status[keys[2]] == "converged"
    assert status[keys[1]] == "missing"
    message = cube["message"].values[keys.index(keys[1])]
    assert message.startswith("in progress in run other (elsewhere:1)")
    end = [e for e in Store().runs() if e["event"] == "end"][-1]
    assert sorted(end["computed"]) == sorted([keys[0], keys[2]]) and end["n_left_to_others"] == 1
    assert api.status(c)["running"] == 1                   # the other host's task, in progress
    assert Claims(results, run_id="x").read(keys[1])[0]["run_id"] == "other"
