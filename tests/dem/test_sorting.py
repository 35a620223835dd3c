"""Sorting the grains into cell order (``Simulation.sort_particles``, ``sort_interval``).

What must hold: a sort moves every grain's state, contact history and wall contacts with the grain (the state,
read by id, is unchanged bit for bit, and so are the contact energy and count); the order is the neighbour
search's cell order, free grains before fixed spheres; a sorted run differs from the unsorted one only by the
order of its sums (per-id positions within 1e-9 m after 0.3 s of a settling pile: a lost or sign-flipped
history would move grains by millimetres); it is bitwise reproducible for one and two threads and across a
checkpoint; off, nothing changes.
"""
import numba
import numpy as np
import pytest

import dem
from dem.kernels import build_cells
from tests.dem.conftest import G, R, RHO, add_box_of_planes

DT = 1e-4  # [s]


def pile(seed=0, n=(5, 5, 6)):
    """150 grains in a jittered lattice above the floor of a 0.6 m square box, shuffled in memory."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(*(np.arange(k) for k in n), indexing="ij"), -1).reshape(-1, 3)
    x = np.array([0.06, 0.06, 0.17]) + 0.115 * g + rng.normal(0.0, 0.002, g.shape) * np.array([1, 1, 0])
    return x[rng.permutation(len(x))]


def make_sim(sort_interval=None, threads=None, fixed=True):
    sim = dem.Simulation(gravity=(0.0, 0.0, -G), sort_interval=sort_interval, threads=threads,
                         parallel_threshold=0)
    sim.set_contact(k_n=1e6, restitution=0.5, mu_s=0.5, mu_r=0.1)
    add_box_of_planes(sim, (0.0, 0.0, 0.0), (0.6, 0.6, 2.0))
    sim.add_spheres(pile(), radii=R * (1.0 + 0.04 * np.cos(np.arange(150))), density=RHO)
    if fixed:  # a row of fixed spheres on the floor, as a barrier of spheres would be
        sim.add_spheres([[0.1, 0.3, R], [0.3, 0.3, R]], radii=R, density=RHO, fixed=True)
    return sim


def by_id(sim, name):
    order = np.argsort(sim.state.ids)
    return getattr(sim.state, name)[order]


def pair_springs(sim):
    """{(id_a, id_b): ξ of the pair, as the spring of the lower id relative to the higher} over listed pairs."""
    st = sim.state
    out = {}
    for i in range(sim.n_particles):
        for k in range(st.row_start[i], st.row_start[i + 1]):
            a, b = st.ids[i], st.ids[st.nbr[k]]
            out[(min(a, b), max(a, b))] = tuple((1.0 if a < b else -1.0) * st.xi[k])
    return out


def test_a_sort_moves_every_grain_with_its_state_and_history():
    sim = make_sim()
    sim.run(0.4, dt=DT, chunk_steps=100)
    before = {name: by_id(sim, name) for name in ("x", "v", "w", "f", "tq", "radius", "mass", "fixed", "wxi",
                                                   "wdelta", "fixed_first_contact", "x_ref")}
    springs, energy, contacts = pair_springs(sim), sim.total_energy(), sim.n_contacts
    assert contacts > 100 and any(np.any(np.asarray(s) != 0.0) for s in springs.values())
    sim.sort_particles()
    for name, value in before.items():
        if name != "x_ref":  # the list is rebuilt by the sort: its reference is the current position
            np.testing.assert_array_equal(by_id(sim, name), value, err_msg=name)
    after = pair_springs(sim)
    for pair, spring in after.items():  # every pair listed before keeps its spring; new ones start at zero
        assert spring == springs.get(pair, (0.0, 0.0, 0.0)), pair
    assert all(s == (0.0, 0.0, 0.0) or p in after for p, s in springs.items())  # no spring lost
    assert sim.n_contacts == contacts and sim.total_energy() == pytest.approx(energy, rel=1e-12)
    # the order: free grains in non-decreasing cell index, then the fixed spheres
    st = sim.state
    assert not st.fixed[:150].any() and st.fixed[150:].all()
    cell_of = build_cells(st.x, 2.0 * st.radius.max() + sim.skin, 1)[5]
    assert np.all(np.diff(cell_of[:150]) >= 0)


def test_a_sorted_run_differs_from_the_unsorted_one_only_by_rounding():
    plain, sorted_ = make_sim(), make_sim(sort_interval=200)
    plain.run(0.3, dt=DT, chunk_steps=100)
    sorted_.run(0.3, dt=DT, chunk_steps=100)
    assert sorted_.state.sorted_at == 2800  # sorted at every 200 steps, at the start of a chunk
    assert not np.array_equal(plain.state.ids, sorted_.state.ids)  # the order did change
    assert np.max(np.abs(by_id(plain, "x") - by_id(sorted_, "x"))) < 1e-9  # [m]
    assert np.max(np.abs(by_id(plain, "v") - by_id(sorted_, "v"))) < 1e-7  # [m/s]


def test_a_sorted_run_is_bitwise_reproducible_across_threads_and_a_checkpoint(tmp_path):
    one = make_sim(sort_interval=150, threads=1)
    one.run(0.3, dt=DT, chunk_steps=100)
    half = make_sim(sort_interval=150, threads=1)
    half.run(0.15, dt=DT, chunk_steps=100)
    resumed = dem.Simulation.load_checkpoint(half.save_checkpoint(tmp_path / "half.npz"))
    assert resumed.sort_interval == 150
    resumed.run(0.15, dt=DT, chunk_steps=100)
    runs = [resumed]
    if numba.config.NUMBA_NUM_THREADS >= 2:
        two = make_sim(sort_interval=150, threads=2)
        two.run(0.3, dt=DT, chunk_steps=100)
        runs.append(two)
    for other in runs:
        for name, value in one.state.arrays().items():
            np.testing.assert_array_equal(getattr(other.state, name), value, err_msg=name)


def test_no_sort_interval_never_sorts_and_bad_values_are_refused():
    sim = make_sim()
    ids = sim.state.ids.copy()
    sim.run(0.05, dt=DT, chunk_steps=100)
    np.testing.assert_array_equal(sim.state.ids, ids)
    assert sim.state.sorted_at == 0
    for bad in (0, -5, 2.5, True, "100"):
        with pytest.raises(ValueError, match="sort_interval must be an integer >= 1"):
            dem.Simulation(sort_interval=bad)


def test_grains_added_after_a_run_stay_last_until_checked():
    sim = make_sim(fixed=False)
    sim.run(0.05, dt=DT, chunk_steps=100)
    new = sim.add_spheres([[0.3, 0.3, 1.8]], radii=R, density=RHO)
    sim.sort_particles()
    assert sim.state.ids[-1] == new[0] and sim.state.n_checked == 150
