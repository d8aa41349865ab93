"""Pieces of Algorithm 1 and MAPPO on hand-made cases."""

import numpy as np
import pytest
import torch

from acr_flight.config import load_config
from acr_flight.learn.algorithm1 import ReplayBuffer, TrainArgs, critic_target, epsilon_at
from acr_flight.learn.worlds import Transition
from helpers import PAPER, group_spread_m


def test_critic_target_hand_case():
    r = torch.tensor([1.0, 2.0])
    terminal = torch.tensor([0.0, 1.0])
    pi = torch.tensor([[0.5, 0.5, 0.0], [1.0, 0.0, 0.0]])
    q = torch.tensor([[2.0, 4.0, 100.0], [10.0, 0.0, 0.0]])
    y = critic_target(r, terminal, pi, q, 0.9)
    torch.testing.assert_close(y, torch.tensor([1.0 + 0.9 * 3.0, 2.0]))


def test_epsilon_schedule():
    a = TrainArgs()
    assert epsilon_at(a, 0) == 0.3
    assert abs(epsilon_at(a, 1000) - 0.2) < 1e-12
    assert epsilon_at(a, 2500) == a.eps_min == 0.05
    assert epsilon_at(a, 100_000) == a.eps_min


def test_replay_buffer_ring_and_sample():
    buf = ReplayBuffer(5, 2, 3)
    for i in range(3):
        n = 2
        buf.add(
            Transition(
                obs=np.full((n, 2, 3), i, np.float32),
                next_obs=np.zeros((n, 2, 3), np.float32),
                actions=np.full((n, 2), i),
                rewards=np.zeros((n, 2)),
                alive=np.ones((n, 2), bool),
                next_alive=np.ones((n, 2), bool),
                ends=np.zeros((n, 2)),
                leader=np.full(n, i),
            )
        )
    assert buf.full and buf.pos == 1
    assert buf.arrays["leader"].tolist() == [2, 0, 1, 1, 2]
    s = buf.sample(np.random.default_rng(0), 64)
    assert s["obs"].shape == (64, 2, 3) and set(s["leader"].tolist()) <= {0, 1, 2}
    assert (s["obs"][:, 0, 0].long() == s["actions"][:, 0]).all()


def test_resume_accepts_a_bridge_only_config_change_but_not_a_model_change():
    import dataclasses

    from acr_flight import model
    from acr_flight.config import load_config
    from acr_flight.learn.run import _same_params
    from helpers import PAPER

    base = model.MdpParams.from_config(load_config(PAPER))
    assert _same_params(base, model.MdpParams.from_config(load_config(PAPER, energy__reserve_wh=5.0)))
    assert not _same_params(base, model.MdpParams.from_config(load_config(PAPER, users__num_users=20)))
    assert not _same_params(None, base)
    # a uniform config's checkpoint from before user_clusters was always the group count held 0
    assert _same_params(dataclasses.replace(base, user_clusters=0), base)
    mixed = model.MdpParams.from_config(load_config(PAPER, users__layout="mixed"))
    assert not _same_params(dataclasses.replace(mixed, user_clusters=2), mixed)


def test_a_checkpoint_from_before_the_shared_leader_layers_resumes_with_the_leader_s_own():
    """A checkpoint whose settings predate ``leader_shares_layers`` trained separate nets: resumed, it keeps them."""
    import dataclasses
    from pathlib import Path

    from acr_flight.learn.run import _resumed_args

    cfg = load_config(PAPER)
    args = TrainArgs(algorithm="mappo", scheme="proposed")
    assert args.leader_shares_layers is True  # MAPPO's default now
    older = {k: v for k, v in dataclasses.asdict(args).items() if k != "leader_shares_layers"}
    st = {"config_digest": cfg.digest(), "args": older}
    assert _resumed_args(st, args, cfg, Path("checkpoint.pt")).leader_shares_layers is False
    st["args"] = dataclasses.asdict(args)
    assert _resumed_args(st, args, cfg, Path("checkpoint.pt")).leader_shares_layers is True


def test_mappo_trains_the_proposed_leader_on_the_members_layers_and_algorithm_1_on_its_own():
    from acr_flight.learn import algorithm1, mappo

    cfg = load_config(PAPER)
    shared = mappo.Trainer(TrainArgs(algorithm="mappo", scheme="proposed", num_envs=2), cfg).actor
    assert shared["commnet"].encoder is shared["dnn"].encoder
    assert shared["commnet"].head_layers is shared["dnn"].head_layers
    own = algorithm1.Trainer(TrainArgs(scheme="proposed", num_envs=2), cfg).actor
    assert own["commnet"].encoder is not own["dnn"].encoder


def test_mappo_builds_the_critic_it_is_told_to():
    from acr_flight.learn import mappo

    critic = mappo.Trainer(
        TrainArgs(algorithm="mappo", scheme="comp2", num_envs=2, critic_hidden=16), load_config(PAPER)
    ).critic
    assert [layer.out_features for layer in critic.net if isinstance(layer, torch.nn.Linear)] == [16, 16, 4]


def test_a_clustered_training_share_mixes_groups_into_the_training_worlds_only():
    from acr_flight.learn import mappo
    from helpers import ROOT

    cfg = load_config(PAPER)
    args = TrainArgs(algorithm="mappo", scheme="comp2", num_envs=400, clustered_training_share=0.4)
    trainer = mappo.Trainer(args, cfg)
    env = trainer.worlds.env
    assert env.params.clustered_share == 0.4 and env.config.users.layout == "mixed"
    # the users the training worlds hold: 0.4 of them grouped (binomial sd 0.025 over 400 worlds)
    assert (group_spread_m(env.params, env.state.user_xy) < 4 * env.params.cluster_sigma_m).mean() == pytest.approx(
        0.4, abs=0.1
    )
    assert trainer.config.digest() == cfg.digest()  # the run's config, its validation and its card: the paper's
    assert trainer.selection.config.users.layout == "uniform"
    assert TrainArgs(algorithm="mappo").clustered_training_share == 0.3 and TrainArgs().clustered_training_share == 0
    # the rest of the worlds are drawn as the config draws them: grouped already, or grouped half the time
    clustered = load_config(ROOT / "mission_configs" / "clustered.yaml")
    for config, grouped in ((clustered, 1.0), (load_config(PAPER, users__layout="mixed"), 0.4 + 0.6 * 0.5)):
        args = TrainArgs(algorithm="mappo", scheme="comp2", num_envs=2, clustered_training_share=0.4)
        assert mappo.Trainer(args, config).worlds.env.params.clustered_share == pytest.approx(grouped)


def test_a_card_lists_the_settings_its_run_reads_and_no_other():
    from acr_flight.learn.args import settings_of

    proposed = settings_of(TrainArgs(algorithm="mappo", scheme="proposed"))
    assert proposed["leader_shares_layers"] is True and "team_reward_share" in proposed
    assert "batch_size" not in proposed  # Algorithm 1's replay
    for scheme in ("comp1", "comp2"):  # no leader's network to share
        assert "leader_shares_layers" not in settings_of(TrainArgs(algorithm="mappo", scheme=scheme))
    paper = settings_of(TrainArgs(algorithm="paper", scheme="proposed"))
    assert paper["leader_shares_layers"] is False and "batch_size" in paper and "team_reward_share" not in paper


def test_sweep_settings_take_the_training_field_s_type():
    from acr_flight.config import ConfigError
    from acr_flight.learn.sweep import split_settings

    train, overrides = split_settings(
        {"leader_shares_layers": "False", "num_envs": "8", "lr": "3e-4", "users.num_users": "20"}
    )
    assert train == {"leader_shares_layers": False, "num_envs": 8, "lr": 3e-4} and overrides == {
        "users__num_users": "20"
    }
    assert type(train["lr"]) is float and split_settings({"leader_shares_layers": True})[0] == {
        "leader_shares_layers": True
    }
    for bad in ({"leader_shares_layers": "maybe"}, {"num_envs": "1.5"}, {"lr": "fast"}):
        with pytest.raises(ConfigError, match="expected"):
            split_settings(bad)


def test_gae_matches_a_hand_computation_and_stops_at_an_agent_s_end():
    """MAPPO's advantages: two steps, gamma 0.5, lambda 0.5; agent 1's episode ends after step 0."""
    from acr_flight.learn.mappo import gae

    rewards = torch.tensor([[[1.0, 1.0]], [[2.0, 5.0]]])  # (T=2, B=1, M=2)
    values = torch.tensor([[[0.5, 0.5]], [[1.0, 1.0]]])
    next_values = torch.tensor([[[1.0, 1.0]], [[4.0, 4.0]]])
    alive = torch.tensor([[[1.0, 1.0]], [[1.0, 0.0]]])
    ends = torch.tensor([[[0.0, 1.0]], [[0.0, 1.0]]])
    adv = gae(rewards, values, next_values, alive, ends, gamma=0.5, lam=0.5)
    d1 = 2.0 + 0.5 * 4.0 - 1.0  # agent 0, last step: bootstrapped from V(s_2)
    d0 = 1.0 + 0.5 * 1.0 - 0.5
    assert adv[1, 0, 0] == pytest.approx(d1) and adv[0, 0, 0] == pytest.approx(d0 + 0.25 * d1)
    assert adv[1, 0, 1] == 0.0  # dead: no advantage
    assert adv[0, 0, 1] == pytest.approx(1.0 - 0.5)  # its last step: no value past its end


def test_team_reward_share_mixes_the_fleet_s_mean_with_each_agent_s_own_and_a_down_agent_counts_zero():
    from acr_flight.learn.mappo import training_rewards

    own = torch.tensor([[[4.0, 8.0, 0.0, 0.0]]])  # (T=1, B=1, M=4); agents 2 and 3 are down
    assert torch.equal(training_rewards(own, 0.0), own)
    assert training_rewards(own, 1.0).tolist() == [[[3.0, 3.0, 3.0, 3.0]]]
    assert training_rewards(own, 0.25).tolist() == [[[3.75, 6.75, 0.75, 0.75]]]
    with pytest.raises(ValueError, match="team-reward-share"):
        TrainArgs(algorithm="mappo", team_reward_share=1.5)
    with pytest.raises(ValueError, match="team-reward-share"):
        TrainArgs(algorithm="mappo", team_reward_share=-0.1)


def test_mappo_learns_from_the_team_share_it_was_given():
    """With a zero critic and lambda = 1 the targets are discounted sums of the training rewards, so
    with the whole team's reward (w = 1) each agent's target is the mean of the own-reward ones."""
    from acr_flight.learn.mappo import Trainer

    def targets(share: float):
        args = TrainArgs(
            algorithm="mappo", scheme="comp2", num_envs=6, rollout_steps=5, gae_lambda=1.0, team_reward_share=share
        )
        trainer = Trainer(args, load_config(PAPER))
        for _ in range(args.rollout_steps):
            trainer.collect()
            trainer.iteration += 1
        last = trainer.critic.net[-1]
        torch.nn.init.zeros_(last.weight)
        torch.nn.init.zeros_(last.bias)
        r = {k: torch.from_numpy(v) for k, v in trainer.rollout.items()}
        assert r["alive"].all() and not r["ends"].any()  # five steps from the start: nobody is down yet
        return r["rewards"], trainer.targets(r)[1]

    rewards, own = targets(0.0)
    rewards_again, team = targets(1.0)
    assert torch.equal(rewards, rewards_again)  # the same rollout: the share changes only the learning
    assert not torch.allclose(own, own.mean(-1, keepdim=True))  # the agents' own rewards differ
    torch.testing.assert_close(team, own.mean(-1, keepdim=True).expand_as(own))


def test_training_worlds_end_an_agents_episode_where_the_env_does_and_restart_finished_worlds():
    from acr_flight import model
    from acr_flight.config import load_config
    from acr_flight.learn.worlds import TrainingWorlds

    rng = np.random.default_rng(0)
    worlds = TrainingWorlds(load_config(PAPER), num_envs=3, seed=0, rng=rng)
    m = worlds.num_agents
    finished, returns = np.zeros(3, int), np.zeros(m)
    running = np.zeros((3, m))
    for _ in range(2 * worlds.env.params.num_steps):
        moved = worlds.step(rng.integers(0, model.NUM_ACTIONS, (3, m)))
        assert (moved.ends[~moved.next_alive] == 1).all()  # an empty battery ends the agent's episode
        running += moved.rewards
        done = moved.ends.all(1) & worlds.alive.all(1) & (worlds.obs != moved.next_obs).any((1, 2))
        finished += done
        returns += running[done].sum(0)
        running[done] = 0
    assert finished.tolist() == [2, 2, 2]  # T steps each, restarted with everyone alive and a new s_0
    row = worlds.flush()
    assert row["episodes"] == 6 and np.isclose(row["episode_reward_total"], returns.sum() / 6)
    assert worlds.flush()["episodes"] == 0


def test_mappo_centralised_critic_fits_a_rollouts_returns():
    """PPO updates on one fixed rollout drive the critic's loss well down: it learns the returns
    (a critic wired to the wrong targets, or not stepped by the optimiser, would not)."""
    from acr_flight.learn import mappo

    torch.manual_seed(0)
    args = TrainArgs(scheme="comp2", algorithm="mappo", num_envs=8, rollout_steps=10, seed=0)
    t = mappo.Trainer(args, load_config(PAPER))
    for _ in range(10):
        t.collect()
        t.iteration += 1
    losses = []
    for _ in range(8):
        t.update()
        losses.append(float(t.losses["critic"]) / t.losses["updates"])
        t.losses = t._empty_losses()
    assert losses[-1] < 0.5 * losses[0], losses
