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


def test_cycle_cost_is_mean_summed_squared_torque():
    tau = np.array([[1.0, 2.0], [3.0, -1.0]])
    assert TorqueCostAdapter.cycle_cost(tau) == pytest.approx(((1 + 4) + (9 + 1)) / 2)
    with pytest.raises(ValueError, match="not finite"):
        TorqueCostAdapter.cycle_cost(np.array([[np.nan, 1.0]]))


def test_interaction_torque_falls_over_walked_cycles():
    start = fit_weights(Z, 0.8 * WEARER + 0.05, BASIS)
    adapter = TorqueCostAdapter(start, 0.004 * np.eye(2 * N), TorqueAdapterConfig(update_every=4, reuse=12), rng=1)
    rng = np.random.default_rng(7)
    costs = []
    executing = adapter.executing
    for _ in range(80):
        cost = TorqueCostAdapter.cycle_cost(_walk_cycle(executing, rng))
        costs.append(cost)
        adapter.record_cost(cost)
        executing = adapter.next_weights()
    assert adapter.updates == 20
    mean_cost = TorqueCostAdapter.cycle_cost(_walk_cycle(adapter.mean, np.random.default_rng(0)))
    # The first cycle executes the unperturbed start: its cost is the baseline.
    assert mean_cost < 0.5 * costs[0]
    assert np.median(costs[-12:]) < np.median(costs[:12])


def test_first_cycle_is_the_unperturbed_mean_and_config_is_checked():
    a = TorqueCostAdapter(np.ones(4), np.eye(4))
    np.testing.assert_array_equal(a.executing, np.ones(4))
    with pytest.raises(ValueError, match="reuse >= update_every"):
        TorqueAdapterConfig(update_every=5, reuse=3)
    with pytest.raises(ValueError, match="finite"):
        a.record_cost(float("nan"))
