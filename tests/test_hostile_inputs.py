"""Hostile and unlucky campaign files: each is refused within 5 s and 500 MB, with one message
that names the file and the reason (never the whole input), exit status 2, nothing written."""
from __future__ import annotations

import json
import re
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import pytest

from pipeline import cli

ROOT = Path(__file__).resolve().parent.parent
HEAD = "scene: energy\nname: h\n"


def _list(values) -> str:
    return "[" + ", ".join(values) + "]"


def _bomb(levels=9) -> str:
    """A billion-laughs document: 9 levels of 9 aliases each (9^9 = 387 million leaves) in
    under 500 bytes."""
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for k in range(1, levels):
        lines.append(f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]")
    return "\n".join(lines) + "\n"


BOMB = _bomb()
assert len(BOMB) < 500

# (label, file content (str or bytes), regex the one-line message must match after "FILE: ")
CASES = [
    ("10^7 grid 1000 x 1000 x 10",
     HEAD + "grid:\n  E: " + _list(f"{i}.0e5" for i in range(1000)) + "\n  ell: "
     + _list(f"{0.5 + i / 1000:.4f}" for i in range(1000)) + "\n  eta: "
     + _list(f"{0.001 * (i + 1):.3f}" for i in range(10)) + "\n",
     r"grid: 1,000 \(E\) x 1,000 \(ell\) = 1,000,000 tasks, more than the 100,000 .*"
     r"--max-tasks"),
    ("num: 10^7", HEAD + "grid:\n  E: {start: 0, stop: 1.0e8, num: 10000000}\n",
     r"grid\.E: num: 10,000,000 values, more than the 100,000 tasks .*ELECTROSTRICTION_MAX_TASKS"),
    ("step range of 10^7", HEAD + "grid:\n  ell: {start: 0.5, stop: 1.5, step: 1.0e-7}\n",
     r"grid\.ell: \{start, stop, step\} gives 10,000,001 values, more than the 100,000"),
    ("seeds: 10^7", HEAD + "seeds: 10000000\n", r"seeds: seeds: 10,000,000 values"),
    ("seeds x grid", HEAD + "grid:\n  E: {start: 0, stop: 1.0e8, num: 1000}\nseeds: 1000\n",
     r"grid: 1,000 \(E\) x 1,000 \(seed\) = 1,000,000 tasks"),
    ("N: 1e30", HEAD + "params:\n  lattice: random\n  N: 1.0e+30\n",
     r"params\.N: 1,000,000,000,000,000,019,884,624,838,656 particles in one task \(random\), "
     r"more than the limit of 1,000,000 .*--max-particles"),
    ("n_cells: 10^4", HEAD + "params:\n  n_cells: 10000\n",
     r"params\.n_cells: 2,000,000,000,000 particles in one task \(bcc\)"),
    ("N with 400 digits", HEAD + "params:\n  lattice: random\n  N: " + "9" * 400 + "\n",
     r"params\.N: about 10\^399 particles in one task"),
    ("memory estimate", "scene: convergence\nname: h\nparams:\n  lattice: random\n"
     "  N: 100000\n",
     r"params\.N: 100,000 particles in one convergence task need about 490 GB \(estimated "
     r"from measured runs, docs/campaigns.md\), more than the limit of 8 GB .*--max-memory-gb"),
    ("alias bomb in a value", HEAD + BOMB + "params:\n  E: *a8\n",
     r"line \d+: the document expands to more than 100,000 values"),
    ("alias bomb in the name", BOMB + "name: *a8\nscene: energy\n",
     r"line \d+: the document expands to more than 100,000 values"),
    ("recursive alias", HEAD + "grid:\n  E: &r [1.0, *r]\n",
     r"line 4: alias \*r inside the node it names"),
    ("60 MB file", HEAD + "# " + "x" * (60 * 2**20) + "\n",
     r"62,914,58\d bytes is more than the 65,536 bytes a campaign file may have"),
    ("20,000 nested brackets", HEAD + "grid:\n  E: " + "[" * 20_000 + "]" * 20_000 + "\n",
     r"(not valid YAML: .*nesting depth|nested more than 20 levels)"),
    ("25 nested mappings", HEAD + "".join("  " * k + f"k{k}:\n" for k in range(25)) + "  " * 25
     + "v: 1\n", r"line 23: nested more than 20 levels deep \(a campaign needs 4\)"),
    ("duplicate parameter", HEAD + "params:\n  E: 1.0e8\n  eta: 0.01\n  E: 2.0e8\n",
     r"line 6: duplicate key 'E' \(first at line 4\): YAML would silently keep the last"),
    ("duplicate top-level key", HEAD + "scene: strain\n",
     r"line 3: duplicate key 'scene' \(first at line 1\)"),
    ("two documents", HEAD + "---\n" + HEAD, r"not valid YAML: expected a single document"),
    ("non-UTF-8 text", (HEAD + "description: caf\xe9\n").encode("latin-1"),
     r"not UTF-8 text \(byte 0xe9 at offset 38\): save the file as UTF-8"),
    ("binary file", bytes(range(256)) * 4, r"a binary file \(NUL byte at offset 0\)"),
    ("E: 1e999", HEAD + "params:\n  E: 1e999\n",
     r"params\.E: expected a number zero or more and at most 1e\+11, got '1e999'$"),
    ("E: .inf", HEAD + "params:\n  E: .inf\n", r"params\.E: expected a number .* got inf$"),
    ("eta: .nan", HEAD + "params:\n  eta: .nan\n", r"params\.eta: expected a number .* got nan$"),
    ("E with 400 digits", HEAD + "params:\n  E: " + "9" * 400 + "\n",
     r"params\.E: expected a number zero or more .* got 9{10,}\.\.\.9+$"),
    ("sigma: 1e300", HEAD + "params:\n  sigma: 1.0e+300\n",
     r"params\.sigma: expected a number at least 1e-10 and at most 1, got 1e\+300 \(particles "
     r"from an atom to a metre\)"),
    ("ell: 1e300", HEAD + "params:\n  ell: 1.0e+300\n", r"params\.ell: .* at most 100"),
    ("300-character name", "scene: energy\nname: " + "n" * 300 + "\n",
     r"name: 300 characters is longer than the 100 a name may have"),
    ("name 'all'", "scene: energy\nname: all\n", r"name: 'all' is reserved"),
    ("path in the name", "scene: energy\nname: ../../etc/x\n",
     r"name: expected a file-name-safe string .* got '\.\./\.\./etc/x'"),
    ("1000-character key", HEAD + "params:\n  " + "k" * 1000 + ": 1\n",
     r"params\.k{70,}\.\.\.: unknown key; valid keys are: lattice, E, eta"),
    ("50 kB string value", HEAD + "params:\n  boundary: " + "b" * 50_000 + "\n",
     r"params\.boundary: expected one of tinfoil, .* got 'b+\.\.\.b+'$"),
    ("strain_tol: 1e-15", "scene: strain\nname: h\nparams:\n  n_cells: 3\n  strain_tol: 1.0e-15\n",
     r"params\.strain_tol: expected a number at least 1e-12 .* got 1e-15 \(the relaxation's "
     r"force tolerance"),
    ("accuracy: 1e-300", HEAD + "params:\n  accuracy: 1.0e-300\n",
     r"params\.accuracy: expected a number at least 1e-12 .*\(Ewald sums cannot reach"),
    ("md dt: 1e-20", "scene: strain\nname: h\nparams:\n  n_cells: 3\n  method: md\n"
     "  dt: 1.0e-20\n",
     r"params\.dt: dt = 1e-20 s makes one md cycle .* 4\.18e\+13 steps, more than 1,000,000"),
    ("max_cycles: 1e9", "scene: strain\nname: h\nparams:\n  n_cells: 3\n  max_cycles: 1.0e+9\n",
     r"params\.max_cycles: expected an integer of at least 1 and at most 10,000, got "
     r"1000000000 \(25 times the default"),
    ("max_force_evals: 0", HEAD + "params:\n  max_force_evals: 0\n",
     r"params\.max_force_evals: expected an integer of at least 1, got 0$"),
    ("max_task_seconds: -1", HEAD + "params:\n  max_task_seconds: -1\n",
     r"params\.max_task_seconds: expected a number greater than zero"),
]


def _write(tmp_path, content) -> Path:
    path = tmp_path / "h.yaml"
    if isinstance(content, str):
        path.write_text(content, encoding="utf-8")
    else:
        path.write_bytes(content)
    return path


@pytest.fixture(scope="module", autouse=True)
def _imports_done():
    # the first CLI call imports the pipeline's modules: not part of any case's budget
    cli.build_parser()


@pytest.mark.parametrize("label,content,match", CASES, ids=[c[0] for c in CASES])
def test_hostile_campaign_is_refused(label, content, match, tmp_path, capsys):
    path = _write(tmp_path, content)
    results = tmp_path / "results"
    tracemalloc.start()
    t0 = time.perf_counter()
    try:
        rc = cli.main(["campaign", str(path), "--results", str(results)])
    finally:
        elapsed = time.perf_counter() - t0
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: "), err[:300]
    assert re.search(match, err.rstrip("\n")), err[:500]
    assert len(err) < 1100  # one short line: never the input echoed back
    assert elapsed < 5.0 and peak < 500e6, (elapsed, peak)
    assert not results.exists()  # nothing written


@pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="needs Linux /proc")
def test_a_bomb_and_a_huge_grid_stay_within_budget_in_a_fresh_process(tmp_path):
    # the whole command in its own process: its peak resident memory, imports included
    # (time from after the imports, which cost the same for any input; memory all of it)
    # VmHWM, the peak of this process's own memory map: ru_maxrss would include the memory
    # of the (large) pytest process it was forked from
    script = ("import json, re, sys, time\n"
              "from pipeline import cli\n"
              "cli.build_parser()\n"
              "t0 = time.perf_counter()\n"
              "rc = cli.main(sys.argv[1:])\n"
              "hwm = re.search(r'VmHWM:\\s+(\\d+) kB', open('/proc/self/status').read())\n"
              "print(json.dumps({'rc': rc, 's': time.perf_counter() - t0, "
              "'rss_kb': int(hwm.group(1))}))\n")
    for label in ("alias bomb in a value", "10^7 grid 1000 x 1000 x 10", "60 MB file"):
        content = next(c for lab, c, _ in CASES if lab == label)
        path = _write(tmp_path, content)
        run = subprocess.run([sys.executable, "-c", script, "campaign", str(path), "--results",
                              str(tmp_path / "results")], capture_output=True, text=True,
                             cwd=ROOT, timeout=60)
        out = json.loads(run.stdout.strip().splitlines()[-1])
        assert out["rc"] == 2 and run.stderr.count("\n") == 1, run.stderr
        assert out["s"] < 5.0 and out["rss_kb"] < 500_000, (label, out)
    assert not (tmp_path / "results").exists()


def test_a_list_longer_than_the_task_limit_is_refused_before_its_values_are_checked():
    from pipeline.campaign import parse_campaign
    from pipeline.errors import CampaignError
    from pipeline.campaign.limits import Limits
    text = HEAD + "grid:\n  E: [" + ", ".join(["strong"] * 1001) + "]\n"  # invalid values
    with pytest.raises(CampaignError, match=r"grid\.E: a list of 1,001 values, more than the "
                                            r"1,000 tasks"):
        parse_campaign(text, limits=Limits(tasks=1000))


def test_limits_can_be_raised_for_one_run(tmp_path, monkeypatch, capsys):
    path = _write(tmp_path, HEAD + "grid:\n  E: {start: 0, stop: 1.0e8, num: 200}\n"
                  "  ell: {start: 0.5, stop: 1.5, num: 1000}\n")
    assert cli.main(["status", str(path)]) == 2  # 200,000 tasks
    assert "--max-tasks" in capsys.readouterr().err
    from pipeline.campaign import load_campaign
    from pipeline.campaign.limits import Limits
    assert load_campaign(path, limits=Limits(tasks=200_000)).size == 200_000
    monkeypatch.setenv("ELECTROSTRICTION_MAX_TASKS", "2e5")
    assert load_campaign(path).size == 200_000
    monkeypatch.setenv("ELECTROSTRICTION_MAX_TASKS", "lots")
    assert cli.main(["status", str(path)]) == 2
    assert "ELECTROSTRICTION_MAX_TASKS: expected a number, got 'lots'" in capsys.readouterr().err


def test_memory_limit_and_estimate(tmp_path):
    from pipeline.campaign.limits import task_memory
    # the estimate bounds every measured run of the table in pipeline.campaign.limits from above
    measured = [("energy", 4000, 11e6), ("energy", 32000, 91e6), ("energy", 128000, 323e6),
                ("convergence", 4394, 804e6), ("convergence", 8192, 2.31e9),
                ("strain", 4000, 103e6), ("strain", 16000, 428e6)]
    for scene, n, peak in measured:
        assert task_memory(scene, n) > peak
        assert task_memory(scene, n) < 3 * peak + 0.5e9  # and is not absurdly pessimistic
    path = _write(tmp_path, "scene: convergence\nname: h\nparams:\n  lattice: random\n"
                            "  N: 10000\n")
    from pipeline.campaign import load_campaign
    from pipeline.errors import CampaignError
    from pipeline.campaign.limits import Limits
    with pytest.raises(CampaignError, match=r"10,000 particles in one convergence task need "
                                            r"about 6\.1 GB .* limit of 4 GB"):
        load_campaign(path, limits=Limits(memory_gb=4))
    assert load_campaign(path).fixed["N"] == 10000  # under the default 8 GB


def test_dt_auto_is_accepted_and_not_step_checked():
    from pipeline.campaign import parse_campaign
    c = parse_campaign("scene: strain\nname: d\nparams:\n  n_cells: 3\n  method: md\n"
                       "  dt: auto\n")
    assert c.fixed["dt"] == "auto"


def test_budget_parameters_stay_out_of_keys_at_their_defaults():
    from pipeline.campaign import PARAMS, parse_campaign
    from pipeline.campaign.expand import expand
    assert PARAMS["max_force_evals"].default == 1_000_000
    assert PARAMS["max_task_seconds"].default == 3600.0 and PARAMS["max_task_seconds"].units == "s"
    base = expand(parse_campaign(HEAD))[0]
    same = expand(parse_campaign(HEAD + "params:\n  max_force_evals: 1000000\n"
                                 "  max_task_seconds: 3600\n"))[0]
    other = expand(parse_campaign(HEAD + "params:\n  max_task_seconds: 60\n"))[0]
    assert base.key == same.key != other.key
    assert base.params["max_force_evals"] == 1_000_000  # the scene still gets the budget
