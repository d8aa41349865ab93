"""``acr mesh``: the agents' radio mesh as a plain UDP relay, for vehicles no simulator serves (real
SITL, a bench): every datagram a member sends goes to every other member (``bridge.mesh.MeshHub``)."""

from __future__ import annotations

import argparse
import time

from acr_flight.commands.common import SEED, number
from acr_flight.config import ConfigError
from acr_flight.launch import sigterm_interrupts


def register(sub) -> None:
    p = sub.add_parser("mesh", help="relay the agents' radio mesh (leader link, agent states, briefings) over UDP")
    p.add_argument(
        "--port", type=number(int, low=0, high=65535), default=0, help="UDP port on 127.0.0.1 (default: a free one)"
    )
    p.add_argument(
        "--loss-pct",
        type=number(float, low=0, high=100),
        default=0.0,
        help="drop this percentage of the copies, at random",
    )
    p.add_argument("--seed", type=SEED, default=0, help="seed of the loss draws")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from acr_flight.bridge.mesh import MeshHub

    try:
        hub = MeshHub(args.port, args.loss_pct, args.seed)
    except OSError as e:
        raise ConfigError(str(e)) from None
    print(f"acr mesh: relaying on 127.0.0.1:{hub.port}; members join with {hub.url}; Ctrl-C to stop", flush=True)
    sigterm_interrupts()
    hub.start()
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        hub.stop()
    print(f"acr mesh: stopped ({dict(hub.stats)})", flush=True)
    return 0
