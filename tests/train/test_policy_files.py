"""Policy files: small, pure-torch, and refused for another layout or fleet."""

import numpy as np
import pytest

from acr_flight import model
from acr_flight.config import ConfigError, load_config
from acr_flight.learn.networks import build_nets
from acr_flight.learn.policy import load_policy, save_policy


def test_roundtrip_is_small_and_acts_like_the_original(tmp_path, paper_config):
    params = model.MdpParams.from_config(load_config(paper_config))
    nets = build_nets("proposed", model.obs_dim(params))
    path = tmp_path / "p.pt"
    save_policy(path, "proposed", nets, params)
    assert path.stat().st_size < 400_000
    policy = load_policy(path, paper_config)
    obs = np.random.default_rng(0).uniform(-1, 1, (3, 4, model.obs_dim(params))).astype(np.float32)
    alive, leader = np.ones((3, 4), bool), np.array([0, 1, 2])
    from acr_flight.learn.policy import Policy

    original = Policy("proposed", nets, model.obs_dim(params), 4)
    assert (policy.act(obs, alive, leader) == original.act(obs, alive, leader)).all()
    # The bridge's one-agent path: leader 0 of env 0 acts on the mean of the others' messages.
    mean = np.mean([policy.message(obs[0, m]) for m in (1, 2, 3)], axis=0)
    assert policy.act_agent(obs[0, 0], mean, leader=True) == policy.act(obs, alive, leader)[0, 0]
    assert policy.act_agent(obs[0, 1], None, leader=False) == policy.act(obs, alive, leader)[0, 1]


def test_mismatched_layout_names_both(tmp_path, paper_config):
    params = model.MdpParams.from_config(load_config(paper_config, fleet__num_agents=3))
    paper = model.MdpParams.from_config(load_config(paper_config))
    path = tmp_path / "three.pt"
    save_policy(path, "comp2", build_nets("comp2", model.obs_dim(params)), params)
    with pytest.raises(ConfigError) as e:
        load_policy(path, paper_config)
    msg = str(e.value)
    assert "num_agents=3" in msg and "num_agents=4" in msg
    assert f"obs_dim={model.obs_dim(params)}" in msg and f"obs_dim={model.obs_dim(paper)}" in msg
    assert "obs_layout_version" in msg


def test_not_a_policy_file(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_text("hello")
    with pytest.raises(ConfigError, match="not a policy file"):
        load_policy(bad)
