"""Can a scheme's actor learn the planner's behaviour? Behaviour cloning, then DAgger (issue 14).

The planner (``evaluation/planner.py``) reaches 0.895 held-out support with full knowledge. This
measures how much of that an actor acting on s_m alone can take by imitation:

1. **Behaviour cloning**: the planner flies ``--demo-worlds`` random worlds (seeds from 100,000);
   the actor learns its actions by cross-entropy on the agents alive at each step.
2. **DAgger**: the actor flies ``--dagger-worlds`` new worlds per round (seeds from 200,000); at
   every step the planner re-plans each world from where the actor has taken it, and its action
   there is the label. Each round's states join the data and the actor trains on all of it again.

3. **Fine-tuning** (``--finetune N``): MAPPO (``learn.mappo``) trains the imitated actor for N more
   iterations at ``--finetune-lr``, its fresh critic first fitted for 5 rollouts with the actor
   held; the actor with the best validation support is kept, as ``acr train`` keeps it.

After cloning, after each round and after fine-tuning it prints the held-out figures of
``bench/heldout.py`` (200 worlds from seed 50,000, which nothing here trains on).

    python bench/imitate_planner.py [--scheme proposed] [--demo-worlds 2000] [--rounds 6] [--hidden 64]
                                    [--finetune 0] [--out FILE]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from acr_flight import model
from acr_flight.config import load_config
from acr_flight.evaluation.planner import PlannerController
from acr_flight.learn import mappo
from acr_flight.learn.args import TrainArgs
from acr_flight.learn.networks import HIDDEN, build_nets, scheme_forward
from acr_flight.learn.policy import Policy, save_policy
from acr_flight.model.env import VectorEnv

sys.path.insert(0, str(Path(__file__).parent))
import heldout  # noqa: E402  (bench/heldout.py, beside this file)

DEMO_SEED, DAGGER_SEED = 100_000, 200_000
BATCH = 512


class Imitation:
    """The actor of one scheme and every (observation, alive, planner action) it has seen."""

    def __init__(self, scheme: str, cfg, seed: int = 0, hidden: int = HIDDEN):
        torch.manual_seed(seed)
        self.scheme, self.cfg = scheme, cfg
        self.p = model.MdpParams.from_config(cfg)
        self.nets = build_nets(scheme, model.obs_dim(self.p), hidden=hidden)
        self.opt = torch.optim.Adam(self.nets.parameters())
        self.rng = np.random.default_rng(seed)
        self.data: dict[str, list[np.ndarray]] = {"obs": [], "alive": [], "actions": []}

    def fly(self, worlds: int, seed: int, actor: bool) -> None:
        """``worlds`` episodes flown by the planner (``actor`` False) or by the actor, each state
        labelled with the planner's action from that state."""
        env = VectorEnv(self.cfg, num_envs=worlds, seed=seed, autoreset=False)
        obs = env.reset()
        planner = PlannerController()
        planner.reset(env)
        leader = torch.from_numpy(self.rng.integers(0, self.p.num_agents, worlds))
        for _ in range(self.cfg.episode.num_steps):
            s = env.state
            alive = s.agent_alive.copy()
            if actor:  # the planner's plan from here, for every world still flying
                for w in np.flatnonzero(alive.any(1)):
                    planner.station_xy[w], planner.mode[w] = planner.plan(self.p, s, int(w))
                label = planner.follow(self.p, s)
                with torch.no_grad():
                    logits = scheme_forward(
                        self.nets, self.scheme, torch.as_tensor(obs), torch.as_tensor(alive), leader
                    )
                act = logits.argmax(-1).numpy()
            else:
                label = act = planner.act(obs, env)
            for k, v in (("obs", obs.astype(np.float32)), ("alive", alive), ("actions", label.astype(np.int64))):
                self.data[k].append(v)
            obs, *_ = env.step(act)

    def fit(self, epochs: int, lr: float) -> float:
        """Cross-entropy to the planner's actions over all data, live agents only; the last epoch's loss."""
        for group in self.opt.param_groups:
            group["lr"] = lr
        obs, alive, actions = (torch.from_numpy(np.concatenate(self.data[k])) for k in ("obs", "alive", "actions"))
        n, m = alive.shape
        self.nets.train()
        for _ in range(epochs):
            total = count = 0.0
            for idx in torch.from_numpy(self.rng.permutation(n)).split(BATCH):
                leader = torch.from_numpy(self.rng.integers(0, m, len(idx)))
                logits = scheme_forward(self.nets, self.scheme, obs[idx], alive[idx], leader)
                ce = F.cross_entropy(logits.flatten(0, 1), actions[idx].flatten(), reduction="none")
                live = alive[idx].flatten().float()
                loss = (ce * live).sum() / live.sum().clamp(min=1.0)
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                total += float(loss.detach()) * float(live.sum())
                count += float(live.sum())
        return total / max(count, 1.0)

    def policy(self) -> Policy:
        return Policy(self.scheme, self.nets, model.obs_dim(self.p), self.p.num_agents)

    def samples(self) -> int:
        return sum(len(v) for v in self.data["obs"])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scheme", default="proposed", choices=("proposed", "comp1", "comp2"))
    ap.add_argument("--demo-worlds", type=int, default=2000)
    ap.add_argument("--epochs", type=int, default=8, help="cloning epochs over the demonstrations")
    ap.add_argument("--rounds", type=int, default=6, help="DAgger rounds")
    ap.add_argument("--dagger-worlds", type=int, default=100, help="worlds the actor flies per round")
    ap.add_argument("--round-epochs", type=int, default=3, help="epochs over all data after each round")
    ap.add_argument("--worlds", type=int, default=200, help="held-out worlds")
    ap.add_argument("--seed", type=int, default=50_000, help="held-out seed")
    ap.add_argument("--hidden", type=int, default=HIDDEN, help="units per hidden layer (the paper's 64)")
    ap.add_argument("--finetune", type=int, default=0, help="MAPPO iterations from the imitated actor")
    ap.add_argument("--finetune-lr", type=float, default=3e-4, help="MAPPO's learning rate when fine-tuning")
    ap.add_argument("--out", default=None, help="write the final actor as a policy file")
    a = ap.parse_args()
    torch.set_num_threads(1)
    cfg = load_config(None)
    im = Imitation(a.scheme, cfg, hidden=a.hidden)
    t0 = time.perf_counter()

    def report(stage: str, fit: str) -> None:
        policy = im.policy()
        unheard = policy.act_leader_unheard if a.scheme == "proposed" else None
        f = heldout.figures(policy.act, cfg, a.worlds, a.seed, unheard)
        keys = ("support", "empty", "res_mean", "leader", "member", "unheard")
        cells = " ".join(f"{k} {f[k]:.3f}" for k in keys if f[k] is not None)
        print(f"{stage:10} {im.samples():7d} states  {fit}  {cells}  {time.perf_counter() - t0:5.0f} s", flush=True)

    print(f"{a.scheme}, {a.hidden} hidden units: {a.worlds} held-out worlds from seed {a.seed}")
    for start in range(0, a.demo_worlds, 100):
        im.fly(min(100, a.demo_worlds - start), DEMO_SEED + start, actor=False)
    report("cloned", f"loss {im.fit(a.epochs, lr=1e-3):.3f}")
    for r in range(a.rounds):
        im.fly(a.dagger_worlds, DAGGER_SEED + r * a.dagger_worlds, actor=True)
        report(f"dagger {r + 1}", f"loss {im.fit(a.round_epochs, lr=5e-4):.3f}")
    if a.finetune:
        report("fine-tuned", f"validation {finetune(im, a.finetune, a.finetune_lr):.3f}")
    if a.out:
        save_policy(a.out, a.scheme, im.nets, im.p, {"trained_by": "bench/imitate_planner.py"})


def finetune(im: Imitation, iterations: int, lr: float, critic_rollouts: int = 5) -> float:
    """MAPPO from the imitated actor (its nets are trained in place, and left at the best validated);
    the actor is held while the fresh critic fits its first ``critic_rollouts`` rollouts. Returns
    the best validation support."""
    args = TrainArgs(scheme=im.scheme, algorithm="mappo", iterations=iterations, lr=lr)
    trainer = mappo.Trainer(args, im.cfg)
    trainer.actor.load_state_dict(im.nets.state_dict())
    trainer.actor.requires_grad_(False)
    while trainer.iteration < iterations:
        trainer.step()
        if trainer.iteration == critic_rollouts * args.rollout_steps:
            trainer.actor.requires_grad_(True)
        if trainer.iteration % args.eval_every == 0:
            trainer.validate()
    im.nets.load_state_dict(trainer.best["actor"])
    return trainer.best["score"]


if __name__ == "__main__":
    main()
