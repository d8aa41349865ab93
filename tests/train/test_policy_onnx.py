"""`acr export --onnx`: the graphs' interface, the sidecar, and onnxruntime against torch on the shipped policies."""

import json

import numpy as np
import onnx
import pytest
import torch

from acr_flight import model
from acr_flight.actor import SCHEMES, SIDECAR, OnnxActor, PolicyMismatch
from acr_flight.commands.common import load_actor
from acr_flight.config import load_config
from acr_flight.env import VectorEnv
from acr_flight.learn.export import export_onnx
from acr_flight.learn.networks import mean_of_others
from acr_flight.learn.policy import Policy, load_policy
from acr_flight.resources import shipped_policy
from helpers import acr, write_policy


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Each shipped policy and the folder of its ONNX export."""
    root = tmp_path_factory.mktemp("onnx")
    for scheme in SCHEMES:
        export_onnx(shipped_policy(scheme), root / scheme)
    return {scheme: (load_policy(shipped_policy(scheme)), root / scheme) for scheme in SCHEMES}


@pytest.fixture(scope="module")
def env_observations():
    """Observations (T, B, M, D) and alive masks (T, B, M) of 16 random worlds over a 40-step episode."""
    env = VectorEnv(num_envs=16, seed=5)
    rng = np.random.default_rng(5)
    obs, alive = env.reset(), np.ones((16, env.num_agents), dtype=bool)
    steps, masks = [], []
    for _ in range(40):
        steps.append(obs)
        masks.append(alive)
        obs, _, _, info = env.step(rng.integers(0, model.NUM_ACTIONS, (16, env.num_agents)))
        alive = info["alive"]
    return np.stack(steps).astype(np.float32), np.stack(masks)


def test_export_cli_writes_the_named_graphs_and_sidecar(tmp_path):
    proc = acr("export", shipped_policy("proposed"), "--onnx", tmp_path / "out", timeout=240)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / "out"
    assert "commnet.onnx" in proc.stdout and "dnn.onnx" in proc.stdout
    side = json.loads((out / SIDECAR).read_text())
    assert (side["scheme"], side["obs_dim"], side["embed_dim"], side["num_agents"]) == ("proposed", 138, 64, 4)
    assert side["obs_layout_version"] == model.OBS_LAYOUT_VERSION
    assert side["card"] == json.loads(shipped_policy("proposed").with_suffix(".json").read_text())
    for kind, inputs in (("commnet", ["obs", "mean_message"]), ("dnn", ["obs"])):
        graph = onnx.load(out / side["nets"][kind]["file"]).graph
        shapes = {
            v.name: [d.dim_param or d.dim_value for d in v.type.tensor_type.shape.dim]
            for v in [*graph.input, *graph.output]
        }
        assert [v.name for v in graph.input] == inputs
        assert [v.name for v in graph.output] == ["logits", "message"]
        want = {"obs": ["batch", 138], "mean_message": ["batch", 64], "logits": ["batch", 10], "message": ["batch", 64]}
        assert shapes == {name: want[name] for name in inputs + ["logits", "message"]}


def test_export_cli_refuses_a_missing_policy_in_one_line(tmp_path):
    proc = acr("export", tmp_path / "nope.pt", "--onnx", tmp_path / "out", timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "no such policy file" in proc.stderr


@pytest.mark.parametrize("scheme", SCHEMES)
def test_onnxruntime_acts_as_torch_on_random_worlds(exported, env_observations, scheme):
    """onnxruntime against torch on 2,560 agent observations of random VectorEnv worlds, each CommNet with
    the mean of the other live agents' real messages (eq. 15).

    Batched, and one agent at a time through ``act_agent`` / ``message`` as the onboard agent calls them.
    Messages agree within 1e-4 and actions exactly. Logits agree within 1e-4 relative to the row's largest
    |logit|, not absolutely: the shipped policies' logits reach 3e4, and at batch 1 float32 kernels that
    sum in another order (torch's own batch-64 and batch-1 paths too) differ by up to ~1e-2 there.
    """
    policy, folder = exported[scheme]
    actor = OnnxActor(folder)
    obs, alive = env_observations
    for kind, net in policy.nets.items():
        leader = kind == "commnet"
        x = torch.from_numpy(obs.reshape(-1, *obs.shape[2:]))  # (T*B, M, D)
        with torch.no_grad():
            sender = policy.nets[policy.scheme.net_for(leader=False)] if scheme == "proposed" else net
            mean = mean_of_others(sender.encode(x), torch.from_numpy(alive.reshape(-1, alive.shape[-1])))
            rows, mean = x.reshape(-1, x.shape[-1]), mean.reshape(-1, mean.shape[-1]) if net.communicates else None
            h = net.encode(rows)
            want_logits, want_message = net.head(net.communicate(h, mean)).numpy(), h.numpy()
        mean_np = None if mean is None else mean.numpy()
        logits, message = actor.forward(rows.numpy(), mean_np, leader=leader)
        scale = np.maximum(1.0, np.abs(want_logits).max(1, keepdims=True))
        assert np.all(np.abs(logits - want_logits) <= 1e-4 * scale), kind
        np.testing.assert_allclose(message, want_message, atol=1e-4, rtol=0)
        assert np.array_equal(logits.argmax(1), want_logits.argmax(1)), kind
        for i in range(0, len(rows), 5):  # one agent at a time: 512 rows per net
            o, mm = rows[i].numpy(), None if mean_np is None else mean_np[i]
            assert actor.act_agent(o, mm, leader=leader) == policy.act_agent(o, mm, leader=leader), (kind, i)
            np.testing.assert_allclose(actor.message(o, leader), policy.message(o, leader), atol=1e-4, rtol=0)
            one = actor.forward(o, mm, leader=leader)[0][0]
            assert np.all(np.abs(one - want_logits[i]) <= 1e-4 * scale[i]), (kind, i)


def _onnx_agents_act(actor: OnnxActor, obs: np.ndarray, alive: np.ndarray, leader: int) -> list[int | None]:
    """One world's actions as the onboard agents take them, one agent at a time: each sender's message,
    the mean of the live senders' messages at each receiver (eq. 15), then each agent's act_agent."""
    live = [int(i) for i in np.flatnonzero(alive)]
    actions: list[int | None] = [None] * len(obs)
    if actor.scheme == "comp2":
        for i in live:
            actions[i] = actor.act_agent(obs[i])
    elif actor.scheme == "proposed":
        members = [i for i in live if i != leader]
        for i in members:
            actions[i] = actor.act_agent(obs[i])
        if leader in live:
            mean = np.mean([actor.message(obs[i]) for i in members], 0) if members else None
            actions[leader] = actor.act_agent(obs[leader], mean, leader=True)
    else:
        messages = {i: actor.message(obs[i]) for i in live}
        for i in live:
            others = [messages[j] for j in live if j != i]
            actions[i] = actor.act_agent(obs[i], np.mean(others, 0) if others else None)
    return actions


@pytest.mark.parametrize("scheme", SCHEMES)
def test_onnx_agents_take_the_torch_schemes_actions_step_for_step(exported, scheme):
    """A 40-step episode of 8 random worlds flown by the torch policy's batched scheme (``Policy.act``,
    as training and ``acr evaluate`` run it): at every step each live agent's action from onnxruntime,
    one agent at a time as on its companion computer, is the torch action."""
    policy, folder = exported[scheme]
    actor = OnnxActor(folder)
    env = VectorEnv(num_envs=8, seed=11)
    rng = np.random.default_rng(11)
    leader = rng.integers(env.num_agents, size=8)
    obs, alive = env.reset(), np.ones((8, env.num_agents), dtype=bool)
    for t in range(env.params.num_steps):
        actions = policy.act(obs, alive, leader)
        for b in range(8):
            want = [int(a) if alive[b, i] else None for i, a in enumerate(actions[b])]
            assert _onnx_agents_act(actor, obs[b], alive[b], int(leader[b])) == want, (t, b)
        obs, _, _, info = env.step(actions)
        alive = info["alive"]


def test_load_actor_picks_the_runtime_by_path(exported):
    policy, folder = exported["comp1"]
    assert isinstance(load_actor(shipped_policy("comp1")), Policy)
    for path in (folder, folder / "commnet.onnx"):
        actor = load_actor(path, load_config())
        assert isinstance(actor, OnnxActor) and actor.scheme == "comp1"
    with pytest.raises(PolicyMismatch, match="no such file"):
        load_actor(folder / "dnn.onnx")


def test_load_actor_refuses_another_layout_naming_both_versions(tmp_path):
    cfg = load_config(fleet__num_agents=2)
    folder = tmp_path / "small"
    export_onnx(write_policy(tmp_path / "small.pt", "comp2", cfg), folder)
    side = json.loads((folder / SIDECAR).read_text())
    with pytest.raises(PolicyMismatch) as e:
        load_actor(folder, load_config())
    assert "num_agents=2" in str(e.value) and "num_agents=4" in str(e.value) and "\n" not in str(e.value)
    side["obs_layout_version"] = model.OBS_LAYOUT_VERSION - 1
    (folder / SIDECAR).write_text(json.dumps(side))
    with pytest.raises(PolicyMismatch) as e:
        load_actor(folder, cfg)
    old, new = model.OBS_LAYOUT_VERSION - 1, model.OBS_LAYOUT_VERSION
    assert f"obs_layout_version={old}" in str(e.value) and f"obs_layout_version={new}" in str(e.value)


def test_load_actor_refuses_a_graph_the_sidecar_does_not_list(exported, tmp_path):
    _, folder = exported["comp2"]
    copy = tmp_path / "comp2"
    copy.mkdir()
    (copy / SIDECAR).write_bytes((folder / SIDECAR).read_bytes())
    (copy / "dnn.onnx").write_bytes((exported["proposed"][1] / "dnn.onnx").read_bytes())
    with pytest.raises(PolicyMismatch, match="not the file"):
        load_actor(copy)
