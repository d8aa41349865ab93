"""Bad input to every command: exit 2, one short message, no traceback, fast, and nothing started.

Each case runs ``acr`` as a user runs it (``helpers.AcrRun``, a fresh interpreter) and must
exit 2 with at most two lines on stderr (argparse's errors too: ``acr`` prints them in one line,
without the usage, cli._Parser), none of them a traceback, naming what was wrong (``says``).
The check comes before anything starts: no process is seen under the command at any time, so
none can be left behind, and it answers in seconds (the bound is loose for a loaded machine:
importing torch alone takes seconds there).
"""

from __future__ import annotations

import json
import socket

import pytest

from acr_flight.config import load_config
from helpers import PAPER, AcrRun, assert_left_nothing, write_policy

#: Seconds a refusal may take, interpreter start and imports included.
FAST_S = 30.0

OK_URLS = "udpin:127.0.0.1:14540,udpin:127.0.0.1:14541,udpin:127.0.0.1:14542,udpin:127.0.0.1:14543"
AGENT = ["agent", "--uav", "0", "--endpoint", "udpin:127.0.0.1:14540", "--mesh", "udpout:127.0.0.1:16540"]
DEPLOY = ["deploy", "--endpoints", OK_URLS, "--policy", "{policy}", "--out", "{tmp}/deploy"]
MISSION = ["mission", "run", "--out", "{tmp}/mission"]

# (id, arguments, a fragment the message must hold). ``{name}`` is a path or port of the ``inputs`` fixture.
CASES = [
    # acr train
    ("train-unknown-scheme", ["train", "--scheme", "nope", "--out", "{tmp}/t"], "unknown scheme"),
    ("train-missing-config", ["train", "--scheme", "comp2", "--config", "{tmp}/none.yaml", "--out", "{tmp}/t"],
     "cannot read mission config"),
    ("train-bad-yaml", ["train", "--scheme", "comp2", "--config", "{bad_yaml}", "--out", "{tmp}/t"], "not valid YAML"),
    ("train-zero-iterations", ["train", "--scheme", "comp2", "--iterations", "0", "--out", "{tmp}/t"],
     "--iterations must be at least 1"),
    ("train-negative-seed", ["train", "--scheme", "comp2", "--seed", "-1", "--out", "{tmp}/t"],
     "--seed must be at least 0"),
    ("train-not-a-number", ["train", "--scheme", "comp2", "--lr", "fast", "--out", "{tmp}/t"], "--lr"),
    ("train-out-under-a-file", ["train", "--scheme", "comp2", "--out", "{file}/sub"], "--out"),
    ("train-resume-without-checkpoint", ["train", "--scheme", "comp2", "--resume", "--out", "{tmp}/fresh"],
     "checkpoint"),
    # acr sweep
    ("sweep-neither-out-nor-resume", ["sweep"], "--out DIR"),
    ("sweep-bad-seeds", ["sweep", "--out", "{tmp}/s", "--seeds", "a-b"], "--seeds"),
    ("sweep-zero-cpus", ["sweep", "--out", "{tmp}/s", "--num-cpus", "0"], "--num-cpus"),
    ("sweep-resume-missing", ["sweep", "--resume", "{tmp}/none"], "{tmp}/none"),
    ("sweep-set-without-value", ["sweep", "--out", "{tmp}/s", "--set", "lr"], "KEY=VALUE"),
    ("sweep-unknown-scheme", ["sweep", "--out", "{tmp}/s", "--schemes", "nope"], "nope"),
    ("sweep-negative-seed", ["sweep", "--out", "{tmp}/s", "--seeds=-3,1"], "at least 0"),
    # acr evaluate
    ("evaluate-autopilot-alone", ["evaluate", "--out", "{tmp}/e", "--autopilot", "px4"], "--through-mavlink"),
    ("evaluate-missing-policies", ["evaluate", "--policies", "{tmp}/none", "--out", "{tmp}/e"], "--policies"),
    ("evaluate-zero-episodes", ["evaluate", "--episodes", "0", "--out", "{tmp}/e"], "--episodes"),
    ("evaluate-out-is-a-file", ["evaluate", "--episodes", "1", "--out", "{file}"], "--out"),
    ("evaluate-unknown-key", ["evaluate", "--config", "{unknown_key}", "--out", "{tmp}/e"], "unknown key"),
    ("evaluate-missing-sweep", ["evaluate", "--sweep", "{tmp}/none", "--out", "{tmp}/e"], "{tmp}/none"),
    # acr flops
    ("flops-empty-config", ["flops", "--config", "{empty}"], "empty"),
    ("flops-config-is-a-folder", ["flops", "--config", "{tmp}"], "cannot read mission config"),
    ("flops-bad-architecture", ["flops", "--architecture", "huge"], "--architecture"),
    # acr sim
    ("sim-zero-speedup", ["sim", "--speedup", "0"], "--speedup"),
    ("sim-negative-speedup", ["sim", "--speedup", "-5"], "--speedup"),
    ("sim-port-out-of-range", ["sim", "--base-port", "70000"], "--base-port"),
    ("sim-ports-past-65535", ["sim", "--base-port", "65000"], "1..65535"),
    ("sim-port-in-use", ["sim", "--lockstep", "--base-port", "{udp_base}"], "{udp_taken}"),
    ("sim-bad-hex-key", ["sim", "--signing-key", "zz" * 32], "hex"),
    ("sim-short-key", ["sim", "--signing-key", "abcd"], "32 bytes"),
    ("sim-wrong-type", ["sim", "--config", "{wrong_type}"], "fleet.num_agents"),
    ("sim-negative-value", ["sim", "--config", "{negative}"], "fleet.num_agents"),
    ("sim-bad-link-cut", ["sim", "--link-cut", "1"], "--link-cut"),
    ("sim-loss-over-100", ["sim", "--packet-loss", "150"], "--packet-loss"),
    # acr mission run
    ("mission-zero-speedup", [*MISSION, "--distributed", "--speedup", "0"], "--speedup"),
    ("mission-negative-speedup", [*MISSION, "--distributed", "--speedup", "-5"], "--speedup"),
    ("mission-out-is-a-file", ["mission", "run", "--out", "{file}"], "--out"),
    ("mission-out-under-a-file", ["mission", "run", "--out", "{file}/sub"], "--out"),
    ("mission-rrd-is-a-folder", ["mission", "run", "--out", "{rrd_folder}"], "mission.rrd"),
    ("mission-missing-config", ["mission", "run", "{tmp}/none.yaml", "--out", "{tmp}/m"],
     "cannot read mission config"),
    ("mission-missing-policy", [*MISSION, "--policy", "{tmp}/none.pt"], "no such policy file"),
    ("mission-not-a-policy", [*MISSION, "--policy", "{file}"], "not a policy file"),
    ("mission-wrong-scheme", [*MISSION, "--scheme", "comp1", "--policy", "{policy}"], "not 'comp1'"),
    ("mission-wrong-fleet", [*MISSION, "--policy", "{two_agent_policy}"], "num_agents=2"),
    ("mission-malformed-endpoint", [*MISSION, "--endpoints", "udpin:127.0.0.1"], "udpin:127.0.0.1"),
    ("mission-wrong-endpoint-count", [*MISSION, "--endpoints", "udpin:127.0.0.1:14540"], "4 agents"),
    ("mission-malformed-mesh", [*MISSION, "--mesh", "mesh-hub"], "mesh-hub"),
    ("mission-missing-briefing", [*MISSION, "--briefing", "{tmp}/none.json"], "cannot read the briefing"),
    ("mission-bad-json-briefing", [*MISSION, "--briefing", "{bad_json}"], "not YAML or JSON"),
    ("mission-users-outside-the-map", [*MISSION, "--briefing", "{outside}"], "outside the map"),
    ("mission-too-few-users", [*MISSION, "--briefing", "{few_users}"], "25 users"),
    ("mission-port-out-of-range", [*MISSION, "--base-port", "65000"], "--base-port"),
    ("mission-negative-seed", [*MISSION, "--seed", "-1"], "--seed"),
    ("mission-distributed-with-endpoints", [*MISSION, "--distributed", "--endpoints", OK_URLS], "--distributed"),
    # acr agent
    ("agent-uav-not-an-agent", ["agent", "--uav", "9", *AGENT[3:], "--policy", "{policy}", "--report", "{tmp}/r"],
     "--uav 9"),
    ("agent-leader-not-an-agent", [*AGENT, "--leader", "7", "--policy", "{policy}", "--report", "{tmp}/r"],
     "--leader 7"),
    ("agent-malformed-endpoint", ["agent", "--uav", "0", "--endpoint", "udp", "--mesh", "udpout:127.0.0.1:16540",
     "--policy", "{policy}", "--report", "{tmp}/r"], "'udp'"),
    ("agent-missing-policy", [*AGENT, "--policy", "{tmp}/none.pt", "--report", "{tmp}/r"], "no such policy file"),
    ("agent-onnx-folder-without-sidecar", [*AGENT, "--policy", "{tmp}", "--report", "{tmp}/r"], "policy.onnx.json"),
    ("agent-bad-hex-key",
     [*AGENT, "--policy", "{policy}", "--report", "{tmp}/r", "--signing-key-file", "{bad_hex_key}"],
     "not 64 hex characters"),
    ("mission-missing-key-file", [*MISSION, "--signing-key-file", "{tmp}/none.key"], "cannot read the signing key"),
    ("mission-short-key", [*MISSION, "--distributed", "--signing-key-file", "{short_key}"], "32 bytes"),
    ("agent-report-is-a-folder", [*AGENT, "--policy", "{policy}", "--report", "{tmp}"], "--report"),
    ("agent-tlog-under-a-file", [*AGENT, "--policy", "{policy}", "--report", "{tmp}/r", "--tlog", "{file}/x.tlog"],
     "--tlog"),
    # acr replay
    ("replay-missing-file", ["replay", "{tmp}/none.rrd"], "no such file"),
    ("replay-a-folder", ["replay", "{tmp}"], "a folder"),
    ("replay-wrong-kind", ["replay", "{file}"], "expected one .rrd"),
    ("replay-port-out-of-range", ["replay", "{rrd}", "--web", "--port", "70000"], "--port"),
    ("replay-port-in-use", ["replay", "{rrd}", "--web", "--port", "{tcp_taken}"], "taken"),
    ("replay-garbage-tlog", ["replay", "{garbage_tlog}", "--save", "{tmp}/g.rrd"], "garbage.tlog"),
    ("replay-save-not-rrd", ["replay", "{garbage_tlog}", "--save", "{tmp}/g.txt"], "--save"),
    # acr deploy
    ("deploy-malformed-endpoint", ["deploy", "--endpoints", "tcp:host", "--policy", "{policy}"], "tcp:host"),
    ("deploy-missing-key-file", [*DEPLOY, "--signing-key-file", "{tmp}/none.key"], "cannot read the signing key"),
    ("deploy-bad-hex-key", [*DEPLOY, "--signing-key-file", "{bad_hex_key}"], "not 64 hex characters"),
    ("deploy-short-key", [*DEPLOY, "--signing-key-file", "{short_key}"], "32 bytes"),
    ("deploy-negative-lost-grace", [*DEPLOY, "--lost-grace", "-1"], "--lost-grace"),
    ("deploy-zero-connect-timeout", [*DEPLOY, "--connect-timeout", "0"], "--connect-timeout"),
    ("deploy-wrong-watch-count", [*DEPLOY, "--watch", "udpin:127.0.0.1:14550"], "--watch"),
    ("deploy-out-is-a-file", [*DEPLOY[:-2], "--out", "{file}"], "--out"),
    ("deploy-users-outside-the-map", [*DEPLOY, "--briefing", "{outside}"], "outside the map"),
    ("deploy-bad-sysid", ["deploy", "--endpoints", "udpin:127.0.0.1:14549#300", "--policy", "{policy}"], "300"),
    # acr mesh
    ("mesh-port-out-of-range", ["mesh", "--port", "70000"], "--port"),
    ("mesh-port-in-use", ["mesh", "--port", "{udp_taken}"], "{udp_taken}"),
    ("mesh-loss-over-100", ["mesh", "--loss-pct", "150"], "--loss-pct"),
    # acr export
    ("export-missing-policy", ["export", "{tmp}/none.pt", "--onnx", "{tmp}/x"], "no such policy file"),
    ("export-not-a-policy", ["export", "{file}", "--onnx", "{tmp}/x"], "not a policy file"),
    ("export-onnx-is-a-file", ["export", "{policy}", "--onnx", "{file}"], "--onnx"),
]  # fmt: skip


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """The bad (and the good) files the cases name, and ports held taken while they run."""
    tmp = tmp_path_factory.mktemp("bad_input")
    cfg = load_config(PAPER)
    paths = {"tmp": tmp, "file": tmp / "plain.txt", "rrd_folder": tmp / "rrd_folder"}
    paths["file"].write_text("not a folder, not a policy\n")
    (paths["rrd_folder"] / "mission.rrd").mkdir(parents=True)
    files = {  # placeholder: (file name, text)
        "bad_yaml": ("bad.yaml", "map: [width_m: 10\n"),
        "unknown_key": ("unknown_key.yaml", "fleet:\n  num_agentz: 4\n"),
        "wrong_type": ("wrong_type.yaml", "fleet:\n  num_agents: many\n"),
        "negative": ("negative.yaml", "fleet:\n  num_agents: -1\n"),
        "empty": ("empty.yaml", ""),
        "bad_json": ("bad.json", '{"users": [[1, 2]'),
        "outside": ("outside.json", json.dumps({"users": [[100.0 * i, 5000.0] for i in range(cfg.users.num_users)]})),
        "few_users": ("few.json", json.dumps({"users": [[100.0, 100.0]] * 3})),
        "bad_hex_key": ("bad_hex.key", "zz" * 32),
        "short_key": ("short.key", "abcd"),
        "rrd": ("mission.rrd", ""),
        "garbage_tlog": ("garbage.tlog", "\x00\x01not mavlink at all" * 10),
    }
    for name, (file_name, text) in files.items():
        paths[name] = tmp / file_name
        paths[name].write_text(text)
    paths["policy"] = write_policy(tmp / "proposed.pt", "proposed", cfg)
    two = load_config(PAPER, fleet__num_agents=2)
    paths["two_agent_policy"] = write_policy(tmp / "two.pt", "proposed", two)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp, socket.socket() as tcp:
        udp.bind(("127.0.0.1", 0))
        tcp.bind(("127.0.0.1", 0))
        tcp.listen()
        taken = udp.getsockname()[1]
        # the simulator binds P + 1000 + i for vehicle i: taking vehicle 0's is taking its base port
        ports = {"udp_taken": taken, "udp_base": taken - 1000, "tcp_taken": tcp.getsockname()[1]}
        yield {k: str(v) for k, v in {**paths, **ports}.items()}


@pytest.mark.parametrize("args, says", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_refused_in_a_line_fast_with_nothing_started(inputs, args, says):
    run = AcrRun(*[a.format(**inputs) for a in args])
    try:
        code = run.wait(timeout_s=120)
    finally:
        assert_left_nothing(run)
    err = run.stderr
    lines = err.strip().splitlines()
    assert code == 2, (code, err)
    assert 1 <= len(lines) <= 2 and "Traceback" not in err, err
    assert says.format(**inputs) in err, err
    assert not run.seen, f"started {[p.pid for p in run.seen.values()]} before refusing"
    assert run.wall_s < FAST_S, f"took {run.wall_s:.1f} s"


def test_the_table_covers_every_command_and_forty_inputs():
    from acr_flight.cli import _COMMAND_MODULES

    commands = {m.rpartition(".")[2] for m in _COMMAND_MODULES} - {"cli"} | {"sim"}
    assert {c[1][0] for c in CASES} == commands
    assert len(CASES) >= 40 and len({c[0] for c in CASES}) == len(CASES)
