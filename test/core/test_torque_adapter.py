"""Black-box PI^BB on interaction torque: one executed rollout per cycle, updates with reuse."""
import numpy as np
import pytest

from hexo_motion.core.basis import VonMisesBasis
from hexo_motion.core.promp import fit_weights
from hexo_motion.core.torque_adapter import TorqueAdapterConfig, TorqueCostAdapter

N, E = 8, 100
Z = np.arange(E) / E
BASIS = VonMisesBasis(N, 25 / N**2)
WEARER = np.column_stack([0.2 + 0.3 * np.cos(2 * np.pi * Z), 0.6 - 0.5 * np.cos(2 * np.pi * (Z - 0.1))])
STIFFNESS = 40.0          # Nm/rad


def _walk_cycle(weights, rng):
    """What the torque sensors report over one cycle executing `weights` (zero-force mode)."""
    ref = weights.reshape(2, N) @ BASIS.values(Z).T
    return STIFFNESS * (ref.T - WEARER) + 0.2 * rng.standard_normal((E, 2))


def _clean_cost(weights):
    ref = weights.reshape(2, N) @ BASIS.values(Z).T
    return TorqueCostAdapter.cycle_cost(STIFFNESS * (ref.T - WEARER))


def _learn(credit, cycles=80, seed=1):
    start = fit_weights(Z, 0.8 * WEARER + 0.05, BASIS)
    adapter = TorqueCostAdapter(start, 0.004 * np.eye(2 * N),
                                TorqueAdapterConfig(update_every=4, reuse=12, credit=credit), rng=seed, basis=BASIS)
    rng = np.random.default_rng(7)
    costs = []
    for _ in range(cycles):
        tau = _walk_cycle(adapter.executing, rng)
        costs.append(TorqueCostAdapter.cycle_cost(tau))
        adapter.record_cycle(Z, tau)
        adapter.next_weights()
    return adapter, costs


def test_cycle_cost_is_mean_summed_squared_torque():
    tau = np.array([[1.0, 2.0], [3.0, -1.0]])
    assert TorqueCostAdapter.cycle_cost(tau) == pytest.approx(((1 + 4) + (9 + 1)) / 2)
    with pytest.raises(ValueError, match="not finite"):
        TorqueCostAdapter.cycle_cost(np.array([[np.nan, 1.0]]))


def test_local_costs_weight_each_joints_torque_by_the_basis_activation():
    a = TorqueCostAdapter(np.zeros(2 * N), np.eye(2 * N), rng=0, basis=BASIS)
    z = np.array([0.0, 0.25, 0.5])
    tau = np.array([[1.0, 0.0], [2.0, 1.0], [0.0, 3.0]])
    local = a.local_costs(z, tau)
    phi = BASIS.values(z)                                    # (3, N), independent of the adapter
    for i in range(N):
        w = phi[:, i] / phi[:, i].sum()
        assert local[0, i] == pytest.approx(w @ np.array([1.0, 4.0, 0.0]))
        assert local[1, i] == pytest.approx(w @ np.array([0.0, 1.0, 9.0]))
    # the basis centred at phase 0 sees mostly the first sample, the one at 0.5 the last
    assert local[1, 0] < local[1, N // 2]


@pytest.mark.parametrize("credit", ["per_basis", "total"])
def test_interaction_torque_falls_over_walked_cycles(credit):
    adapter, costs = _learn(credit)
    assert adapter.updates == 20
    # The first cycle executes the unperturbed start: its cost is the baseline.
    assert _clean_cost(adapter.mean) < 0.5 * costs[0]
    assert np.median(costs[-12:]) < np.median(costs[:12])


def test_per_basis_credit_learns_more_from_the_same_cycles():
    per_basis = _clean_cost(_learn("per_basis")[0].mean)
    total = _clean_cost(_learn("total")[0].mean)
    assert per_basis < 0.5 * total, (per_basis, total)


def test_first_cycle_is_the_unperturbed_mean_and_config_is_checked():
    a = TorqueCostAdapter(np.ones(2 * N), np.eye(2 * N), basis=BASIS)
    np.testing.assert_array_equal(a.executing, np.ones(2 * N))
    with pytest.raises(ValueError, match="reuse >= update_every"):
        TorqueAdapterConfig(update_every=5, reuse=3)
    with pytest.raises(ValueError, match="credit must be one of"):
        TorqueAdapterConfig(credit="everything")
    with pytest.raises(ValueError, match="needs the weights' basis"):
        TorqueCostAdapter(np.ones(4), np.eye(4))
    with pytest.raises(ValueError, match="use record_cycle"):
        a.record_cost(1.0)
    with pytest.raises(ValueError, match="do not match"):
        a.record_cycle(Z[:10], np.zeros((9, 2)))
    total = TorqueCostAdapter(np.ones(4), np.eye(4), TorqueAdapterConfig(credit="total"))
    with pytest.raises(ValueError, match="finite"):
        total.record_cost(float("nan"))


def test_state_round_trip_continues_exactly_and_bad_states_are_refused(tmp_path):
    from hexo_motion.core.online_adapter import (AdapterStateError, LegAdapter, load_adapter_state,
                                                 save_adapter_state)
    from hexo_motion.core.torque_adapter import TorqueStateError

    a, _ = _learn("per_basis", cycles=10)
    leg = LegAdapter("left", ["left_hip", "left_knee"], BASIS, a.mean, np.eye(2 * N))
    path = tmp_path / "state.json"
    save_adapter_state(str(path), {"left": leg}, torque={"left": a})
    fresh = TorqueCostAdapter(np.zeros(2 * N), np.eye(2 * N), rng=99, basis=BASIS)
    load_adapter_state(str(path), {"left": leg}, torque={"left": fresh})
    np.testing.assert_array_equal(fresh.mean, a.mean)
    np.testing.assert_array_equal(fresh.executing, a.executing)
    assert (fresh.cycles, fresh.updates, len(fresh.rollouts)) == (a.cycles, a.updates, len(a.rollouts))
    # Same rollouts and RNG: the next cycles and updates are bit-identical.
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    for _ in range(4):
        a.record_cycle(Z, _walk_cycle(a.executing, rng_a))
        fresh.record_cycle(Z, _walk_cycle(fresh.executing, rng_b))
        np.testing.assert_array_equal(a.next_weights(), fresh.next_weights())
    np.testing.assert_array_equal(a.mean, fresh.mean)
    # A file without black-box state (written in tracking mode) leaves the adapter as it is.
    save_adapter_state(str(path), {"left": leg})
    untouched = TorqueCostAdapter(np.zeros(2 * N), np.eye(2 * N), rng=99, basis=BASIS)
    load_adapter_state(str(path), {"left": leg}, torque={"left": untouched})
    assert untouched.cycles == 0
    # Wrong size, wrong credit rule, non-finite values: refused with the reason.
    state = a.state_dict()
    small = TorqueCostAdapter(np.zeros(N), np.eye(N), rng=0, basis=BASIS)
    with pytest.raises(TorqueStateError, match="another number of weights"):
        small.load_state_dict(state)
    total = TorqueCostAdapter(np.zeros(2 * N), np.eye(2 * N), TorqueAdapterConfig(credit="total"))
    with pytest.raises(TorqueStateError, match="credit 'per_basis'"):
        total.load_state_dict(state)
    state["mean"][0] = float("nan")
    with pytest.raises(TorqueStateError, match="non-finite"):
        fresh.load_state_dict(state)
    save_adapter_state(str(path), {"left": leg}, torque={"left": a})
    text = path.read_text().replace('"credit": "per_basis"', '"credit": "total"')
    path.write_text(text)
    with pytest.raises(AdapterStateError, match="leg left: black-box adapter state uses credit 'total'"):
        load_adapter_state(str(path), {"left": leg}, torque={"left": fresh})
