"""One onboard agent's decision on torch and on onnxruntime: latency p50/p99 and resident memory.

    python bench/onboard.py [--policy policies/proposed.pt] [--core N] [--onboard-python PATH]

Each runtime runs in its own process, as ``acr agent`` does: it imports the onboard agent
(``acr_flight.bridge.onboard``), loads the policy with ``load_actor`` (the ``.pt`` file, or its
``acr export --onnx`` folder) and decides on real observations of random worlds. Both processes are
pinned to the same single core (``sched_setaffinity``, as ``taskset`` does), with one thread each,
and take turns in rounds so that the machine's drift hits both alike.

A member's decision is its DNN message then its action (``message`` + ``act_agent``); the leader's
is the CommNet's action on the mean of the members' messages. Wall time is what the agent waits;
CPU time is the process's own, which on a shared core is the steadier figure, since the wall p99
mostly measures other processes taking the core. Resident memory is the process's VmRSS after
loading and its peak (VmHWM) at the end. ``--onboard-python`` runs the onnxruntime process in
another environment, such as a torch-free ``pip install "acr-flight[onboard]"``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

MEMBER, LEADER = "member (DNN message + act)", "leader (CommNet act on the mean)"


def _rss_mib() -> dict[str, float]:
    status = dict(line.split(":", 1) for line in Path("/proc/self/status").read_text().splitlines())
    return {k: int(status[k].split()[0]) / 1024 for k in ("VmRSS", "VmHWM")}


def child(core: int, policy: str, data: str) -> None:
    """One agent process: reads 'N' (decisions per kind) or 'end' lines, answers one JSON line each."""
    os.sched_setaffinity(0, {core})
    t0 = time.perf_counter()
    from acr_flight.actor import load_actor
    from acr_flight.bridge import onboard  # noqa: F401  (what `acr agent` imports, for its memory)

    start_s, before_load = time.perf_counter() - t0, _rss_mib()["VmRSS"]
    t0 = time.perf_counter()
    actor = load_actor(policy)
    if "torch" in sys.modules:
        import torch

        torch.set_num_threads(1)
    load_s = time.perf_counter() - t0
    loaded = _rss_mib()["VmRSS"]
    arrays = np.load(data)
    obs, mean = arrays["obs"], arrays["mean"]
    decisions = {
        MEMBER: lambda i: (actor.message(obs[i]), actor.act_agent(obs[i]))[1],
        LEADER: lambda i: actor.act_agent(obs[i], mean[i], leader=True),
    }
    actions = {k: [f(i) for i in range(len(obs))] for k, f in decisions.items()}  # also the warm-up
    head = {"start_s": start_s, "load_s": load_s, "rss_agent_mib": before_load, "rss_loaded_mib": loaded}
    print(json.dumps({**head, "actions": actions}), flush=True)
    for line in sys.stdin:
        if line.strip() == "end":
            break
        n, out = int(line), {}
        for kind, decide in decisions.items():
            wall, cpu = np.empty(n), np.empty(n)
            for j in range(n):
                c, w = time.process_time_ns(), time.perf_counter_ns()
                decide(j % len(obs))
                wall[j], cpu[j] = time.perf_counter_ns() - w, time.process_time_ns() - c
            out[kind] = {"wall_us": (wall / 1e3).tolist(), "cpu_us": (cpu / 1e3).tolist()}
        print(json.dumps(out), flush=True)
    import importlib.metadata as md

    runtime = "torch" if "torch" in sys.modules else "onnxruntime"
    print(json.dumps({**_rss_mib(), "version": md.version(runtime), "torch_imported": "torch" in sys.modules}))


def _observations(policy_path: str, path: Path) -> None:
    """Agent observations (N, D) of 16 random worlds over an episode, and for each the mean of the
    other agents' DNN messages (the leader's input, eq. 15)."""
    import torch

    from acr_flight.env import VectorEnv
    from acr_flight.learn.networks import mean_of_others
    from acr_flight.learn.policy import load_policy

    env, rng = VectorEnv(num_envs=16, seed=7), np.random.default_rng(7)
    dnn = load_policy(policy_path).nets["dnn"]
    obs, steps = env.reset(), []
    for _ in range(env.params.num_steps):
        steps.append(obs)
        obs, *_ = env.step(rng.integers(0, 10, (16, env.num_agents)))
    x = torch.from_numpy(np.concatenate(steps).astype(np.float32))  # (T*B, M, D)
    with torch.no_grad():
        mean = mean_of_others(dnn.encode(x), torch.ones(x.shape[:2], dtype=torch.bool))
    np.savez(path, obs=x.reshape(-1, x.shape[-1]).numpy(), mean=mean.reshape(-1, mean.shape[-1]).numpy())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--policy", default=None, help="a proposed-scheme policy file (default: the shipped one)")
    ap.add_argument("--core", type=int, default=max(os.sched_getaffinity(0)), help="the one core both run on")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--decisions", type=int, default=500, help="per kind, per round")
    ap.add_argument("--onboard-python", default=sys.executable, help="interpreter of the onnxruntime process")
    ap.add_argument("--child", nargs=3, metavar=("CORE", "POLICY", "DATA"), help=argparse.SUPPRESS)
    a = ap.parse_args()
    if a.child:
        return child(int(a.child[0]), a.child[1], a.child[2])

    from acr_flight.learn.export import export_onnx
    from acr_flight.resources import shipped_policy

    policy = a.policy or str(shipped_policy("proposed"))
    with tempfile.TemporaryDirectory() as tmp:
        export_onnx(policy, Path(tmp) / "onnx")
        _observations(policy, Path(tmp) / "obs.npz")
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        runs = {"torch": (sys.executable, policy), "onnxruntime": (a.onboard_python, str(Path(tmp) / "onnx"))}
        procs = {
            name: subprocess.Popen(
                [py, __file__, "--child", str(a.core), path, str(Path(tmp) / "obs.npz")],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                text=True,
                env=env,
            )
            for name, (py, path) in runs.items()
        }
        try:
            head = {name: json.loads(p.stdout.readline()) for name, p in procs.items()}
            samples = {name: {kind: {"wall_us": [], "cpu_us": []} for kind in (MEMBER, LEADER)} for name in procs}
            for _ in range(a.rounds):
                for name, p in procs.items():
                    p.stdin.write(f"{a.decisions}\n")
                    p.stdin.flush()
                    for kind, times in json.loads(p.stdout.readline()).items():
                        for k, v in times.items():
                            samples[name][kind][k].extend(v)
            tail = {}
            for name, p in procs.items():
                p.stdin.write("end\n")
                p.stdin.flush()
                tail[name] = json.loads(p.stdout.readline())
        finally:
            for p in procs.values():
                if p.poll() is None:
                    p.kill()
                p.wait()
    _print(a, head, samples, tail)


def _print(a, head: dict, samples: dict, tail: dict) -> None:
    names = list(head)
    col = lambda values: "".join(f"{v:>22}" for v in values)  # noqa: E731
    print(
        f"one onboard agent's decision, {a.rounds} rounds x {a.decisions} per kind, both processes on core {a.core}, "
        f"{len(head[names[0]]['actions'][MEMBER])} real observations"
    )
    print(f"{'':36}" + col(f"{n} {tail[n]['version']}" for n in names) + f"{'torch / onnxruntime':>22}")
    for kind in (MEMBER, LEADER):
        print(kind)
        for clock in ("wall", "cpu"):
            for q in (50, 99):
                v = [float(np.percentile(samples[n][kind][f"{clock}_us"], q)) for n in names]
                label = f"{clock} p{q} (us)"
                print(f"  {label:34}" + col(f"{x:,.0f}" for x in v) + f"{v[0] / v[1]:>21.1f}x")
    rows = [
        ("import the onboard agent (s)", [head[n]["start_s"] for n in names], "{:.2f}"),
        ("load the policy, runtime import (s)", [head[n]["load_s"] for n in names], "{:.2f}"),
        ("resident memory, agent only (MiB)", [head[n]["rss_agent_mib"] for n in names], "{:.0f}"),
        ("resident memory, policy loaded (MiB)", [head[n]["rss_loaded_mib"] for n in names], "{:.0f}"),
        ("resident memory, peak (MiB)", [tail[n]["VmHWM"] for n in names], "{:.0f}"),
    ]
    for label, v, fmt in rows:
        print(f"{label:36}" + col(fmt.format(x) for x in v) + f"{v[0] / v[1]:>21.1f}x")
    print(f"{'torch imported':36}" + col("yes" if tail[n]["torch_imported"] else "no" for n in names))
    same = head[names[0]]["actions"] == head[names[1]]["actions"]
    print(f"same actions on every observation: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    main()
