"""comm_layers L > 1: eqs. 14-15 at each of the first L hidden layers (issue 17 item 3)."""

import json

import pytest
import torch

from acr_flight import model
from acr_flight.config import load_config
from acr_flight.learn.networks import PolicyNet, build_nets, mean_of_others, scheme_forward
from acr_flight.learn.policy import load_policy, save_policy
from helpers import acr

D, M, B = 40, 4, 6


def _batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(B, M, D, generator=g) * 2 - 1
    alive = torch.ones(B, M, dtype=torch.bool)
    alive[1, 2] = alive[2, 0] = False
    obs[~alive] = 0.0
    return obs, alive, torch.tensor([0, 2, 1, 3, 2, 1])


def _layer_by_layer_comp1(net: PolicyNet, obs, alive):
    """Each layer by hand: the mean of the other live agents' h_l goes into C_l at layers 2..L+1."""
    recv = alive.unsqueeze(-1).float()
    h = net.encode(obs)
    h = torch.relu(net.hidden_layer(h) + net.comm_layer(mean_of_others(h, alive) * recv))
    linears = [m for m in net.head_layers if isinstance(m, torch.nn.Linear)]
    for i, layer in enumerate(linears):
        z = layer(h)
        if i < len(net.comm_more):
            z = z + net.comm_more[i](mean_of_others(h, alive) * recv)
        h = z if i == len(linears) - 1 else torch.relu(z)
    return h


def test_comp1_with_three_communication_layers_equals_the_layer_by_layer_reading():
    nets = build_nets("comp1", D, comm_layers=3)
    obs, alive, leader = _batch()
    with torch.no_grad():
        torch.testing.assert_close(
            scheme_forward(nets, "comp1", obs, alive, leader)[alive],
            _layer_by_layer_comp1(nets["commnet"], obs, alive)[alive],
        )


@pytest.mark.parametrize("scheme", ["proposed", "comp1"])
def test_later_communication_layers_carry_the_others_state(scheme):
    """With C_3 zeroed an L = 2 network is the L = 1 network with the same weights; with it, the
    leader's (or every agent's) decision depends on the others' layer-2 state as well."""
    torch.manual_seed(0)
    two = build_nets(scheme, D, comm_layers=2)
    one = build_nets(scheme, D)
    one.load_state_dict({k: v for k, v in two.state_dict().items() if "comm_more" not in k})
    obs, alive, leader = _batch(1)
    with torch.no_grad():
        with_c3 = scheme_forward(two, scheme, obs, alive, leader)
        two["commnet"].comm_more[0].weight.zero_()
        torch.testing.assert_close(
            scheme_forward(two, scheme, obs, alive, leader), scheme_forward(one, scheme, obs, alive, leader)
        )
    assert not torch.allclose(with_c3, scheme_forward(one, scheme, obs, alive, leader))


def test_one_layer_networks_keep_their_parameters_and_the_policy_file_records_l(tmp_path):
    assert not any("comm_more" in k for k in build_nets("proposed", D).state_dict())  # old files still load
    cfg = load_config(None)
    p = model.MdpParams.from_config(cfg)
    nets = build_nets("comp1", model.obs_dim(p), comm_layers=3)
    save_policy(tmp_path / "p.pt", "comp1", nets, p)
    assert load_policy(tmp_path / "p.pt", cfg).nets["commnet"].comm_layers == 3
    with pytest.raises(ValueError, match="comm_layers must lie in 1..4"):
        PolicyNet(D, communicates=True, comm_layers=5)


def test_train_refuses_more_communication_layers_than_hidden_layers(tmp_path):
    r = acr("train", "--scheme", "comp1", "--iterations", "1", "--comm-layers", "5", "--out", tmp_path / "run")
    assert r.returncode == 2 and "--comm-layers must be at most 4" in r.stderr


def test_table_iii_architecture_trains_and_its_policy_file_records_it(tmp_path):
    """Seven Linear layers with eqs. 14-15 at five of them (docs/model.md, Table III), trained by MAPPO."""
    out = tmp_path / "run"
    r = acr(
        *("train", "--scheme", "proposed", "--algorithm", "mappo", "--iterations", "20", "--num-envs", "4"),
        *("--rollout-steps", "10", "--eval-every", "20", "--validation-episodes", "2", "--no-progress"),
        *("--dense-layers", "7", "--comm-layers", "5", "--out", out),
    )
    assert r.returncode == 0, r.stderr
    policy = load_policy(out / "policy.pt", load_config(None))
    assert policy.nets["commnet"].dense_layers == 7 and policy.nets["commnet"].comm_layers == 5
    assert json.loads((out / "policy.json").read_text())["hyperparameters"]["dense_layers"] == 7
