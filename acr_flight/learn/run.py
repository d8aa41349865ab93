"""A training run: Algorithm 1 (``algorithm1``) or MAPPO (``mappo``) to N iterations, with metrics,
checkpoints and a policy card.

``train(args, config, out)`` writes ``out/metrics.csv``, ``checkpoint.pt`` (resumable,
atomic), the training curves, and the shipped ``policy.pt`` with its card
``policy.json``: the test-protocol figures, the held-out figure and the commit it was
trained at; with ``tensorboard=True`` also TensorBoard events (``events.out.tfevents.*``, the
same rows as metrics.csv). SIGINT finishes the current iteration, checkpoints and stops.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import logging
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import torch

from acr_flight import model
from acr_flight.config import ConfigError, MissionConfig, load_config
from acr_flight.learn import algorithm1, mappo
from acr_flight.learn.args import TrainArgs, settings_of
from acr_flight.learn.card import HeldOutFigure, PolicyCard, TestProtocol
from acr_flight.learn.policy import Policy, save_policy
from acr_flight.learn.trainer import Trainer, check_format
from acr_flight.model.protocol import late_mean, rollout

log = logging.getLogger(__name__)

#: The trainer of each ``TrainArgs.algorithm``.
TRAINERS: dict[str, type[Trainer]] = {"paper": algorithm1.Trainer, "mappo": mappo.Trainer}

METRICS = ["iteration", "episode_reward_total", "critic_loss", "actor_loss", "epsilon", "support_rate"]


def training_digest(config: MissionConfig) -> str:
    """Hash of every config value except the ``sim`` section (MAVLink-simulator settings the MDP never reads).

    A card's ``training_config_digest`` stays valid when only simulator settings change.
    """
    dump = {k: v for k, v in config.dump_for_digest().items() if k != "sim"}
    return hashlib.sha256(json.dumps(dump, sort_keys=True).encode()).hexdigest()[:16]


def _same_params(a: model.MdpParams | None, b: model.MdpParams) -> bool:
    """Whether two configs give the same MDP (a bridge-only setting may differ)."""
    return a is not None and all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(b))


#: What a checkpoint written before a setting existed trained with: its own nets for the leader, and
#: only the config's own worlds.
BEFORE_SETTINGS = {"leader_shares_layers": False, "clustered_training_share": 0.0}


def _resumed_args(st: dict, args: TrainArgs, config: MissionConfig, ckpt: Path) -> TrainArgs:
    """The checkpoint's own settings, with the run's new length and checkpoint interval and threads.

    Refused in one line when the checkpoint is another algorithm's, scheme's or MDP's.
    """
    same_mdp = st["config_digest"] == config.digest() or _same_params(
        st["mdp_params"], model.MdpParams.from_config(config)
    )
    trained = st["args"]["algorithm"]
    if not same_mdp or st["args"]["scheme"] != args.scheme or trained != args.algorithm:
        raise ConfigError(
            f"{ckpt}: checkpoint is for {trained} / scheme {st['args']['scheme']} / config "
            f"{st['config_digest']}, not {args.algorithm} / {args.scheme} / {config.digest()}"
        )
    keep = {"iterations": args.iterations, "checkpoint_every": args.checkpoint_every, "threads": args.threads}
    return TrainArgs(**(BEFORE_SETTINGS | st["args"] | keep))


def save_checkpoint(trainer: Trainer, path: Path):
    """Atomic: a killed write never leaves a half checkpoint behind."""
    tmp = path.with_suffix(".tmp")
    torch.save(trainer.state_dict(), tmp)
    os.replace(tmp, path)


def _metrics_writer(path: Path, m: int, resume_at: int | None):
    """Open metrics.csv; on resume keep only rows up to the checkpoint's iteration."""
    header = METRICS[:2] + [f"episode_reward_agent{i}" for i in range(m)] + METRICS[2:] + ["episodes"]
    rows = []
    if resume_at is not None and path.exists():
        with path.open() as f:
            rows = [r for r in csv.DictReader(f) if int(r["iteration"]) <= resume_at]
    f = path.open("w", newline="")
    writer = csv.DictWriter(f, fieldnames=header)
    writer.writeheader()
    writer.writerows(rows)
    return f, writer


def _events_writer(out: Path, resume_at: int | None):
    """TensorBoard events beside metrics.csv (tensorboardX: no tensorflow needed). On resume,
    ``purge_step`` makes TensorBoard drop the events logged after the checkpoint, as the CSV does."""
    from tensorboardX import SummaryWriter

    return SummaryWriter(logdir=str(out), purge_step=resume_at, flush_secs=10)


def train(
    args: TrainArgs,
    config_path: str | Path,
    out: str | Path,
    resume: bool = False,
    progress: bool = True,
    tensorboard: bool = False,
) -> PolicyCard:
    """Run the trainer of ``args.algorithm`` to ``args.iterations`` in ``out``; returns the policy card.

    SIGINT finishes the current iteration, checkpoints and raises KeyboardInterrupt.
    """
    from tqdm import tqdm

    from acr_flight.learn.curves import plot_training

    out = Path(out)
    ckpt = out / "checkpoint.pt"
    if resume and not ckpt.exists():
        raise ConfigError(f"{out}: nothing to resume (no checkpoint.pt)")
    config = load_config(config_path)
    torch.set_num_threads(args.threads)
    st = None
    if resume:
        st = torch.load(ckpt, map_location="cpu", weights_only=False)
        check_format(st, ckpt)
        args = _resumed_args(st, args, config, ckpt)
    trainer = TRAINERS[args.algorithm](args, config)
    if st is not None:
        trainer.load_state_dict(st)
        log.info("%s: resuming at iteration %d of %d", ckpt, trainer.iteration, args.iterations)
    out.mkdir(parents=True, exist_ok=True)
    resume_at = trainer.iteration if resume else None
    f, writer = _metrics_writer(out / "metrics.csv", trainer.env.num_agents, resume_at)
    events = _events_writer(out, resume_at) if tensorboard else None

    stop = {"now": False}
    previous = signal.signal(signal.SIGINT, lambda *_: stop.update(now=True))
    bar = tqdm(
        total=args.iterations,
        initial=trainer.iteration,
        disable=not progress,
        mininterval=1.0,
        dynamic_ncols=True,
        desc=args.scheme,
    )
    try:
        t0 = time.perf_counter()
        while trainer.iteration < args.iterations and not stop["now"]:
            trainer.step()
            if trainer.iteration % args.log_every == 0:
                row = trainer.flush_window()
                writer.writerow(row)
                f.flush()  # each row as it is logged: `acr sweep`'s progress display reads it
                if events is not None:
                    for key, value in row.items():
                        if key != "iteration":
                            events.add_scalar(f"train/{key}", value, trainer.iteration)
                bar.set_postfix(
                    reward=f"{row['episode_reward_total']:.0f}",
                    loss=f"{row['critic_loss']:.3f}",
                    eps=f"{row['epsilon']:.3f}",
                    support=f"{row['support_rate']:.2f}",
                    refresh=False,
                )
                bar.update(trainer.iteration - bar.n)
            if trainer.iteration % args.eval_every == 0:
                trainer.validate()
            if trainer.iteration % args.checkpoint_every == 0:
                trainer.train_seconds += time.perf_counter() - t0
                t0 = time.perf_counter()
                f.flush()
                if events is not None:
                    events.flush()
                save_checkpoint(trainer, ckpt)
                log.debug("checkpoint at iteration %d: %s", trainer.iteration, ckpt)
        trainer.train_seconds += time.perf_counter() - t0
        if trainer.iteration < args.log_every and trainer.iteration > 0 and not stop["now"]:
            writer.writerow(trainer.flush_window())  # a run shorter than one row still has its figures
        bar.update(trainer.iteration - bar.n)
        f.flush()
        save_checkpoint(trainer, ckpt)
    finally:
        bar.close()
        f.close()
        if events is not None:
            events.close()
        signal.signal(signal.SIGINT, previous)
    if stop["now"]:
        log.info("interrupted at iteration %d; checkpoint saved in %s", trainer.iteration, ckpt)
        raise KeyboardInterrupt
    plot_training(out / "metrics.csv", out, title=args.scheme)
    return finish(trainer, config_path, out)


def source_commit() -> str | None:
    """The git commit this package runs from (``+dirty`` if tracked files differ from it), or None."""
    here = Path(__file__).resolve().parent

    def git(*cmd: str) -> str | None:
        try:
            done = subprocess.run(["git", *cmd], cwd=here, capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired):
            return None
        return done.stdout.strip() if done.returncode == 0 else None

    commit = git("rev-parse", "--short", "HEAD")
    if commit is None:
        return None
    return commit + ("+dirty" if git("status", "--porcelain", "--untracked-files=no") else "")


def finish(trainer: Trainer, config_path: str | Path, out: Path) -> PolicyCard:
    """Write ``policy.pt`` and its card ``policy.json`` with the test-protocol and held-out figures."""
    a, cfg = trainer.args, trainer.config
    final = Policy(a.scheme, trainer.actor, trainer.env.obs_dim, trainer.env.num_agents)
    final_sr = rollout(final.act, cfg, episodes=25, seed=a.seed)["support_rate"]
    trainer.validate()
    shipped = trainer.new_nets()
    shipped.load_state_dict(trainer.best["actor"])
    policy = Policy(a.scheme, shipped, trainer.env.obs_dim, trainer.env.num_agents)
    figures = rollout(policy.act, cfg, episodes=25, seed=a.seed)
    sr = figures["support_rate"]
    heldout_seed = 20_000 + a.seed  # random worlds no selection ever saw (validation uses 10,000 + seed)
    heldout = rollout(policy.act, cfg, a.validation_episodes, seed=heldout_seed, fixed_layout=False)
    card = PolicyCard(
        scheme=a.scheme,
        config=str(config_path),
        config_digest=cfg.digest(),
        training_config_digest=training_digest(cfg),
        trained_config_digests=trainer.config_digests,
        obs_layout_version=model.OBS_LAYOUT_VERSION,
        obs_dim=trainer.env.obs_dim,
        num_agents=trainer.env.num_agents,
        algorithm=a.algorithm,
        trained_by=trainer.TRAINED_BY,
        iterations=trainer.iteration,
        iteration_definition=trainer.ITERATION_DEFINITION,
        seed=a.seed,
        training_wall_time_s=round(trainer.train_seconds, 1),
        torch_threads=a.threads,
        hyperparameters={
            k: v for k, v in settings_of(a).items() if k not in ("scheme", "algorithm", "iterations", "seed")
        },
        selected_iteration=trainer.best["iteration"],
        selection=f"best validation support rate (mean t=20..T, {a.validation_episodes} random worlds, "
        f"seed {10_000 + a.seed}) checked every {a.eval_every} iterations and at the end",
        validation_support_rate_mean_t20_40=round(trainer.best["score"], 4),
        heldout_validation_support_rate_mean_t20_40=HeldOutFigure(
            worlds=a.validation_episodes,
            seed=heldout_seed,
            value=round(late_mean(heldout["support_rate"]), 4),
        ),
        trained_at_commit=source_commit(),
        final_actor_test_support_rate_mean_t20_40=round(late_mean(final_sr), 4),
        target_update=f"soft, tau={a.tau} every iteration" if a.algorithm == "paper" else None,
        exploration=trainer.EXPLORATION,
        test_protocol=TestProtocol(
            episodes=25,
            seed=a.seed,
            fixed_layout=True,
            layout_seed=cfg.protocol.layout_seed,
            figures=figures,
            support_rate_mean_t20_40=late_mean(sr),
        ),
    )
    save_policy(out / "policy.pt", a.scheme, shipped, trainer.env.params, meta={"card": "policy.json"})
    (out / "policy.json").write_text(json.dumps(card.record(), indent=1))
    log.info("wrote %s and its card (selected iteration %d)", out / "policy.pt", trainer.best["iteration"])
    return card
