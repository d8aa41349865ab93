"""Several vehicles behind one URL, on real autopilots: four PX4 SITL (SIH) instances numbered 10
and above, whose stock MAVLink start-up sends every API link to UDP 14549 (``Px4Fleet(...,
stock_api_link=True)``). ``acr deploy --endpoints udpin:127.0.0.1:14549#11,...`` flies them from one
socket, each picked by its system id (instance + 1); the URL without ``#SYSID`` is refused naming
them. Each vehicle is watched on an observer link of its own (``flying.Observer``)."""

from __future__ import annotations

import pytest
import sitl
from flying import AGENTS, RUN_TIMEOUT_S, deploy_observed, homes, record, run_cli

from acr_flight.launch import free_base_port
from helpers import tlog_systems

pytestmark = [pytest.mark.autopilot, pytest.mark.slow, pytest.mark.timeout(RUN_TIMEOUT_S + 2 * 180)]

#: PX4 instances from 10 (sitl.py's own fleets hold 20..39); 10 and above share the stock API port.
STOCK_INSTANCES = range(10, 20)
SHARED = f"udpin:127.0.0.1:{sitl.PX4_SHARED_API_PORT}"


def test_four_px4_behind_one_port_fly_one_mission_each_picked_by_its_system_id(files, tmp_path):
    sitl.require("px4")

    def make() -> sitl.Px4Fleet:
        return sitl.Px4Fleet(AGENTS, speedup=2, homes=homes()[:AGENTS], instances=STOCK_INSTANCES, stock_api_link=True)

    with sitl.started(make) as fleet:
        sysids = [v.sysid for v in fleet.vehicles]
        assert all(v.instance >= 10 and v.sysid == v.instance + 1 for v in fleet.vehicles)
        assert fleet.urls == [f"{SHARED}#{i}" for i in sysids]

        # the URL alone means "the one vehicle there": four answer, so it is refused, naming them
        refused = run_cli(
            "agent", "--uav", "0", "--endpoint", SHARED, "--mesh", f"udpout:127.0.0.1:{free_base_port(1)}",
            "--policy", str(files["policy"]), "--config", str(files["config"]), "--report", str(tmp_path / "a.jsonl"),
        )  # fmt: skip
        says = f"system ids {', '.join(map(str, sorted(sysids)))} answer there; pick one with {SHARED}#SYSID"
        last = refused.stderr.strip().splitlines()[-1:]
        assert refused.returncode == 2 and last and says in last[0], refused.stderr[-2000:]
        assert (
            last[0].startswith(f"acr agent: refused, nothing armed: uav_0 ({SHARED}): ")
            and "Traceback" not in refused.stderr
        )

        out = tmp_path / "out"
        _, summary, report, wall = deploy_observed(fleet, files, out)
        assert summary["autopilots"] == {f"uav_{i}": "px4" for i in range(AGENTS)}
    for i, sysid in enumerate(sysids):  # one socket, but each vehicle's .tlog holds its own system
        assert tlog_systems(out / f"uav_{i}.tlog") == {sysid, 245}, i
    record("px4 deploy, four instances behind udpin 14549#SYSID", wall, summary, report)
