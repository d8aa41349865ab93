"""The CommNet split (encode / communicate / head) and the schemes' masking (eqs. 14-15)."""

import numpy as np
import pytest
import torch

from acr_flight.learn.networks import EMBED_DIM, PolicyNet, build_nets, mean_of_others, scheme_forward

D, M, B = 158, 4, 5


def _batch(seed=0):
    g = torch.Generator().manual_seed(seed)
    obs = torch.rand(B, M, D, generator=g) * 2 - 1
    alive = torch.ones(B, M, dtype=torch.bool)
    alive[1, 2] = False
    alive[2, 0] = alive[2, 3] = False
    alive[3, :3] = False  # one live agent: no sender
    obs[~alive] = 0.0
    return obs, alive, torch.tensor([0, 2, 1, 3, 2])


def _agent_by_agent_comp1(net, obs, alive):
    """What M radios do: each encodes, the mean of live others is formed outside, each decides."""
    out = torch.zeros(B, M, 10)
    for b in range(B):
        msgs = {m: net.encode(obs[b, m]) for m in range(M) if alive[b, m]}
        for m in range(M):
            others = [msgs[j] for j in msgs if j != m]
            mean = torch.stack(others).mean(0) if others and alive[b, m] else torch.zeros(EMBED_DIM)
            out[b, m] = net.head(net.communicate(net.encode(obs[b, m]), mean))
    return out


def test_batched_comp1_equals_agent_by_agent_with_mean_outside():
    nets = build_nets("comp1", D)
    obs, alive, leader = _batch()
    with torch.no_grad():
        batched = scheme_forward(nets, "comp1", obs, alive, leader)
        pieces = _agent_by_agent_comp1(nets["commnet"], obs, alive)
    live = alive
    torch.testing.assert_close(batched[live], pieces[live], rtol=1e-5, atol=1e-5)


def test_batched_proposed_equals_leader_on_mean_of_members_dnn_embeddings():
    nets = build_nets("proposed", D)
    obs, alive, leader = _batch(1)
    with torch.no_grad():
        batched = scheme_forward(nets, "proposed", obs, alive, leader)
        dnn, commnet = nets["dnn"], nets["commnet"]
        for b in range(B):
            lead = int(leader[b])
            sent = [dnn.encode(obs[b, m]) for m in range(M) if m != lead and alive[b, m]]
            mean = torch.stack(sent).mean(0) if sent else torch.zeros(EMBED_DIM)
            for m in range(M):
                if not alive[b, m]:
                    continue
                want = (
                    commnet.head(commnet.communicate(commnet.encode(obs[b, m]), mean)) if m == lead else dnn(obs[b, m])
                )
                torch.testing.assert_close(batched[b, m], want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("scheme", ["proposed", "comp1"])
def test_dead_agents_neither_send_nor_receive(scheme):
    nets = build_nets(scheme, D)
    obs, alive, leader = _batch(2)
    with torch.no_grad():
        base = scheme_forward(nets, scheme, obs, alive, leader)
        noisy = obs.clone()
        noisy[1, 2] = 5.0  # a dead agent's (stale) observation must not leak into anyone's message
        moved = scheme_forward(nets, scheme, noisy, alive, leader)
    torch.testing.assert_close(base[alive], moved[alive])
    # The sole survivor of env 3 receives a zero message (no live sender).
    net = nets["commnet"]
    if scheme == "comp1" or int(leader[3]) == 3:
        with torch.no_grad():
            alone = net.head(net.communicate(net.encode(obs[3, 3]), torch.zeros(EMBED_DIM)))
        torch.testing.assert_close(base[3, 3], alone)


def test_mean_of_others_over_live_senders_only():
    msgs = torch.arange(12.0).reshape(1, 4, 3)
    senders = torch.tensor([[True, True, False, True]])
    mean = mean_of_others(msgs, senders)
    torch.testing.assert_close(mean[0, 0], (msgs[0, 1] + msgs[0, 3]) / 2)
    torch.testing.assert_close(mean[0, 2], (msgs[0, 0] + msgs[0, 1] + msgs[0, 3]) / 3)
    lonely = mean_of_others(msgs, torch.tensor([[True, False, False, False]]))
    torch.testing.assert_close(lonely[0, 0], torch.zeros(3))


@pytest.mark.parametrize("scheme", ["proposed", "comp1", "comp2"])
def test_parameters_are_shared_across_agents(scheme):
    """Same parameter count for any M, and swapping two agents swaps their outputs."""
    nets = build_nets(scheme, D)
    obs, alive, _ = _batch(3)
    alive[:] = True
    leader = torch.zeros(B, dtype=torch.long)
    perm = [0, 2, 1, 3]  # keep the leader (agent 0) in place
    with torch.no_grad():
        out = scheme_forward(nets, scheme, obs, alive, leader)
        swapped = scheme_forward(nets, scheme, obs[:, perm], alive, leader)
    torch.testing.assert_close(out[:, perm], swapped, rtol=1e-5, atol=1e-5)
    assert len(nets) == (2 if scheme == "proposed" else 1)


def test_six_dense_layers_relu_on_five_and_xavier():
    net = PolicyNet(D, 10, communicates=False)
    linears = [m for m in net.modules() if isinstance(m, torch.nn.Linear)]
    assert [l.out_features for l in linears] == [64] * 5 + [10]
    assert sum(isinstance(m, torch.nn.ReLU) for m in net.modules()) == 5
    w = linears[0].weight.detach().numpy()
    bound = np.sqrt(6 / (D + 64))
    assert np.abs(w).max() <= bound and np.abs(w).max() > 0.9 * bound
    assert all(float(l.bias.detach().abs().max()) == 0.0 for l in linears)


def test_a_leader_that_shares_the_members_layers_starts_as_one_learns_with_them_and_loads_unshared(tmp_path):
    """--leader-shares-layers: the CommNet runs the DNN's very modules, only its C is its own (zero at
    first), so a step on a member's loss moves the leader too; its file loads into ordinary nets."""
    from acr_flight import model
    from acr_flight.config import load_config
    from acr_flight.learn.policy import load_policy, save_policy

    params = model.MdpParams.from_config(load_config(None))
    d = model.obs_dim(params)
    nets = build_nets("proposed", d, leader_shares_layers=True)
    own = sum(p.numel() for p in nets.parameters()) - sum(p.numel() for p in build_nets("comp2", d).parameters())
    assert own == EMBED_DIM * EMBED_DIM  # C alone
    for one_net in ("comp1", "comp2"):  # no leader's network: the setting changes nothing
        shared, plain = build_nets(one_net, d, leader_shares_layers=True), build_nets(one_net, d)
        assert [p.shape for p in shared.parameters()] == [p.shape for p in plain.parameters()]
    obs, alive, leader = _batch(4)
    obs = torch.nn.functional.pad(obs, (0, d - D))
    with torch.no_grad():
        torch.testing.assert_close(scheme_forward(nets, "proposed", obs, alive, leader), nets["dnn"](obs))
    opt = torch.optim.SGD(nets.parameters(), lr=0.1)
    nets["dnn"](obs[0, 1]).sum().backward()  # a member's loss only
    before = nets["commnet"](obs[0, 0], torch.ones(EMBED_DIM)).detach()
    opt.step()
    assert not torch.allclose(nets["commnet"](obs[0, 0], torch.ones(EMBED_DIM)), before)
    with torch.no_grad():
        torch.nn.init.normal_(nets["commnet"].comm_layer.weight)  # as if trained: the message now counts
    save_policy(tmp_path / "p.pt", "proposed", nets, params)
    loaded = load_policy(tmp_path / "p.pt")
    assert loaded.nets["commnet"].encoder is not loaded.nets["dnn"].encoder  # plain nets, the same weights
    with torch.no_grad():
        want = scheme_forward(nets, "proposed", obs, alive, leader)
        torch.testing.assert_close(scheme_forward(loaded.nets, "proposed", obs, alive, leader), want)
        assert not torch.allclose(want[alive], nets["dnn"](obs)[alive])
