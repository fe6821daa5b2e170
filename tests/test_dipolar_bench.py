"""The force-field benchmark script (benchmarks/bench_forcefield.py): it loads without side effects
and builds the systems its tables claim."""
import os
import runpy
from pathlib import Path

import numpy as np
from numpy.testing import assert_allclose

BENCH = Path(__file__).resolve().parent.parent / "benchmarks" / "bench_forcefield.py"


def test_loading_the_benchmark_changes_nothing(monkeypatch):
    """No process settings at import (thread wait policy, glibc heap): only when it runs."""
    monkeypatch.delenv("OMP_WAIT_POLICY", raising=False)
    calls = []
    import ctypes
    monkeypatch.setattr(ctypes, "CDLL", lambda *a, **k: calls.append(a))
    runpy.run_path(str(BENCH))
    assert "OMP_WAIT_POLICY" not in os.environ and not calls


def test_bench_systems_have_the_issue_geometry():
    """BCC with a^2 c = 1 (volume 1/2 per site), each site moved by 0.05."""
    bench = runpy.run_path(str(BENCH))
    for ca in (1.0, 2.0):
        pos, mu, box = bench["bcc_system"](3, c_over_a=ca, seed=1)
        assert pos.shape == (54, 3) and np.all(mu == 1.0)
        assert_allclose(np.prod(box), 54 / 2, rtol=1e-12)
        assert_allclose(box[2] / box[0], ca, rtol=1e-12)
        a = ca ** (-1.0 / 3.0)
        g = np.arange(3)
        s = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(float)
        sites = np.concatenate([s, s + 0.5]) * np.array([a, a, a * ca])
        d = pos - sites
        d -= box * np.rint(d / box)
        assert_allclose(np.linalg.norm(d, axis=1), 0.05, rtol=1e-9)
    assert bench["anchor_ms"]("bcc1024", 1e-4, 1) == [("lammps pppm/dipole order 7", 9.98)]


def test_safety_systems_have_unit_density_and_the_displacement():
    bench = runpy.run_path(str(BENCH))
    rng = np.random.default_rng(0)
    for kind, cells, disp in (("bcc", 3, 0.05), ("fcc", 2, 0.2), ("sc", 4, 0.01)):
        for shape in (1.0, 2.5):
            pos, box = bench["safety_system"](kind, cells, shape, disp, rng)
            assert_allclose(np.prod(box), len(pos), rtol=1e-12)
            assert_allclose(box[2] / box[0], shape, rtol=1e-12)
            assert np.all((pos >= 0) & (pos < box))
    pos, box = bench["safety_system"]("random", 0, 1.0, 0.0, rng)
    d = pos[:, None] - pos[None]
    d -= box * np.round(d / box)
    r = np.sqrt(np.sum(d * d, axis=-1)) + 9 * np.eye(len(pos))
    assert len(pos) == 250 and r.min() >= 0.5
