"""Bridge overhead per decision, leader-link round trip, and the wall time of a paper mission.

    python bench/bridge_latency.py

Starts the simulator (lockstep, its own process) and flies the shipped policy
through MAVLink. "Decision overhead" is telemetry snapshot to all commands sent
(it includes the leader link). Targets: p99 <= 20 ms at 4 UAVs and <= 10 ms at 16 agents;
the 40-step paper mission in <= 60 s wall. Rows: 4 agents (7 UAVs), 16 agents (19), 36 agents
with 14 non-agents (50).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from acr_flight.bridge import lifecycle
from acr_flight.bridge.mission import Endpoints, Mission
from acr_flight.config import load_config
from acr_flight.launch import free_base_port, sim_mesh_url, start_simulator, stop_process
from acr_flight.learn.policy import load_policy
from acr_flight.resources import shipped_policy


def fly(num_agents: int, num_steps: int, scheme: str = "proposed", num_non_agents: int = 3) -> dict:
    # Every agent has its own survey altitude, at least 3 m apart and under the 120 m fence: 16
    # agents are stacked 4 m apart from 50 m, 36 agents 3 m apart from 15 m.
    survey, step = (50.0, 5.0) if num_agents <= 14 else (50.0, 4.0) if num_agents <= 18 else (15.0, 3.0)
    cfg = load_config(
        fleet__num_agents=num_agents,
        fleet__num_non_agents=num_non_agents,
        episode__num_steps=num_steps,
        fleet__survey_altitude_m=survey,
        fleet__altitude_step_m=step,
    )
    policy_path = shipped_policy(scheme)
    policy = load_policy(policy_path, cfg) if num_agents == 4 and policy_path.exists() else None
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "mission.yaml"
        path.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
        m, k = cfg.fleet.num_agents, cfg.fleet.num_non_agents
        base = free_base_port(m + k)
        sim = start_simulator(str(path), base, 0, "px4")
        t0 = time.monotonic()
        rng = np.random.default_rng(0)
        fixed = None if policy else rng.integers(0, 10, (num_steps, m)).tolist()
        endpoints = Endpoints(
            [f"udpin:127.0.0.1:{base + i}" for i in range(m)],
            [f"udpin:127.0.0.1:{base + m + i}" for i in range(k)],
            sim_mesh_url(base),
            lockstep=True,
        )
        mission = Mission(cfg, policy, endpoints, scheme=None if policy else "comp2", fixed_actions=fixed)
        try:
            result = lifecycle.run(mission, land=False)
        finally:
            mission.close()
            stop_process(sim)
        wall = time.monotonic() - t0
    over = np.array(result.decision_overhead_s) * 1e3
    return {
        "agents": num_agents,
        "uavs": num_agents + num_non_agents,
        "policy": policy is not None,
        "p50_ms": np.percentile(over, 50),
        "p99_ms": np.percentile(over, 99),
        "rtt": result.leader_link,
        "wall_s": wall,
        "steps": result.steps,
    }


def main() -> None:
    rows = [fly(4, 40), fly(16, 10), fly(36, 5, num_non_agents=14)]
    print(
        f"{'UAVs':>5} {'agents':>7} {'policy':>7} {'steps':>6} {'p50 ms':>8} {'p99 ms':>8} "
        f"{'leader RTT p50 ms':>18} {'wall s':>8}"
    )
    for r in rows:
        rtt = r["rtt"].get("round_trip_p50_s")
        print(
            f"{r['uavs']:5d} {r['agents']:7d} {str(r['policy']):>7} {r['steps']:6d} {r['p50_ms']:8.2f} "
            f"{r['p99_ms']:8.2f} {(rtt or 0) * 1e3:18.2f} {r['wall_s']:8.1f}"
        )
    print(f"\ntarget p99 <= 20 ms at 4 UAVs: {'met' if rows[0]['p99_ms'] <= 20 else 'NOT met'}")
    print(f"target p99 <= 10 ms at 16 agents: {'met' if rows[1]['p99_ms'] <= 10 else 'NOT met'}")
    print(f"target 40-step paper mission <= 60 s wall: {'met' if rows[0]['wall_s'] <= 60 else 'NOT met'}")


if __name__ == "__main__":
    main()
