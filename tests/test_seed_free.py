"""Replicas that cannot differ are one task: a perfect lattice outside md does not use its
seed (kernel.lattice draws random numbers only for random structures and displacements; md's
thermostat draws its own), so its seed counts as 0 in the key (seed 0's key, unchanged)."""
from kernel import forcefield as ff, lattice, solvers
from pipeline.campaign import defaults
from pipeline.campaign.keys import key_params, seed_free
from pipeline.campaign.expand import resolve_size
from pipeline.campaign.keys import task_key


def _key(**kw):
    p = resolve_size({**defaults("strain"), **kw})
    return task_key("strain", key_params(p))


def test_seed_free_tasks_share_seed_zeros_key():
    assert _key(lattice="bcc", seed=5) == _key(lattice="bcc", seed=0)
    assert _key(lattice="bcc", seed=5, method="linear") == _key(lattice="bcc", method="linear")
    # the seed matters: random structures, displaced lattices, md
    assert _key(lattice="random", seed=5) != _key(lattice="random", seed=0)
    assert _key(lattice="bcc", delta=0.35, seed=5) != _key(lattice="bcc", delta=0.35, seed=0)
    assert _key(lattice="bcc", method="md", seed=5) != _key(lattice="bcc", method="md", seed=0)
    assert not seed_free({"lattice": "sc", "delta": 0.0, "method": "md"})


def test_a_perfect_lattice_is_the_same_for_every_seed():
    # the physics behind seed_free: same structure, same strain for any seed
    results = []
    for seed in (0, 7):
        s = lattice.make_structure("bcc", eta=0.0083, sigma=200e-9, n_cells=3, seed=seed)
        m = ff.build_model(s, E=200e6, Y=1e5, eps_p=100.0, eps_m=2.0, boundary="tinfoil", accuracy=1e-4)
        results.append((s.positions.copy(), solvers.solve_quasistatic(m).strain))
    assert (results[0][0] == results[1][0]).all() and results[0][1] == results[1][1]
