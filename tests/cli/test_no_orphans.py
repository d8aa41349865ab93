"""Nothing left behind, on any path: every process a command starts (the simulator of ``acr mission
run``, its per-UAV ``acr agent`` processes with ``--distributed``, the simulators of ``acr evaluate
--through-mavlink``, the viewer of ``acr replay --web``) is stopped when the command ends, however it
ends: Ctrl-C or SIGTERM sent to the command alone mid-run, a check that fails after the start, an
error writing the recording. What cannot work is refused before anything starts.

Each command runs as a user runs it (``helpers.AcrRun``): its processes are noted while it runs,
and none may still run once it has exited.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys

import pytest
import yaml

from acr_flight.config import load_config
from acr_flight.launch import free_base_port
from acr_flight.resources import shipped_policy
from helpers import AcrRun, assert_left_nothing, write_policy

#: A mission short enough to fly to its end in a test.
STEPS = 3


@pytest.fixture(scope="module")
def short_config(tmp_path_factory):
    path = tmp_path_factory.mktemp("config") / "short.yaml"
    path.write_text(yaml.safe_dump(load_config(episode__num_steps=STEPS).model_dump(mode="json")))
    return path


@pytest.fixture(scope="module")
def onnx_policy(tmp_path_factory):
    """The shipped proposed policy as an ``acr export --onnx`` folder: what a core install flies."""
    from acr_flight.learn.export import export_onnx

    folder = tmp_path_factory.mktemp("onnx") / "proposed"
    export_onnx(shipped_policy("proposed"), folder)
    return folder


@pytest.fixture(scope="module")
def without_viz(tmp_path_factory):
    """An environment in which pyarrow and rerun (the ``viz`` extra) cannot be imported, as on a
    core install: a folder ahead of site-packages whose packages of those names raise as a missing
    package does."""
    folder = tmp_path_factory.mktemp("no_viz")
    for name in ("pyarrow", "rerun"):
        (folder / name).mkdir()
        (folder / name / "__init__.py").write_text(
            f"raise ModuleNotFoundError({f'No module named {name!r}'!r}, name={name!r})\n"
        )
    return {"PYTHONPATH": str(folder)}


def _has(name: str):
    """A predicate for ``AcrRun.wait_until``: a process of ``acr NAME`` is running under it."""

    def seen(run: AcrRun) -> bool:
        return sum(_is(p, name) for p in run.seen.values()) > 0

    return seen


def _is(p, name: str) -> bool:
    try:
        return p.is_running() and name in p.cmdline()[3:5]
    except Exception:  # exited while looked at
        return False


def _flying(out, agents: int = 1):
    """Telemetry flows: each of the first ``agents`` vehicles' .tlogs has grown past a few frames."""

    def flying(run: AcrRun) -> bool:
        tlogs = [out / f"uav_{i}.tlog" for i in range(agents)]
        return all(t.exists() and t.stat().st_size > 20_000 for t in tlogs)

    return flying


def _finish(run: AcrRun, timeout_s: float = 120) -> int:
    try:
        return run.wait(timeout_s)
    finally:
        assert_left_nothing(run)


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_a_mission_stopped_mid_flight_stops_its_simulator(tmp_path, short_config, sig):
    """Ctrl-C or SIGTERM to ``acr mission run`` alone: the fleet comes home, the simulator is stopped."""
    out = tmp_path / "run"
    run = AcrRun("mission", "run", short_config, "--out", out)
    try:
        run.wait_until(_has("sim"), 60, "the simulator")
        run.wait_until(_flying(out), 60, "telemetry")
        run.signal(sig)
    finally:
        code = _finish(run)
    assert code == 130, run.stderr
    assert "Traceback" not in run.stderr, run.stderr


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_a_distributed_mission_stopped_mid_run_stops_every_agent_and_the_simulator(
    tmp_path, short_config, onnx_policy, sig
):
    out = tmp_path / "run"
    run = AcrRun("mission", "run", short_config, "--out", out, "--policy", onnx_policy, "--distributed")
    try:
        run.wait_until(lambda r: sum(_is(p, "agent") for p in r.seen.values()) == 4, 90, "four agents")
        run.wait_until(_has("sim"), 30, "the simulator")
        run.signal(sig)
    finally:
        code = _finish(run)
    assert code == 130, run.stderr
    assert "Traceback" not in run.stderr, run.stderr


def test_a_simulator_that_cannot_start_is_said_at_once_and_stopped(tmp_path, short_config):
    """A check after the start fails: the simulator exits (a port it needs is taken), which the
    mission says in one line at once, instead of waiting a minute for heartbeats."""
    base = free_base_port(7)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", base + 1000))  # vehicle 0's own port
        run = AcrRun("mission", "run", short_config, "--out", tmp_path / "run", "--base-port", base)
        code = _finish(run, 60)
    assert code == 2, run.stderr
    assert "the simulator exited" in run.stderr and str(base + 1000) in run.stderr, run.stderr
    assert "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) <= 2, run.stderr
    assert run.wall_s < 30, run.wall_s


@pytest.mark.slow
def test_a_recording_that_cannot_be_written_is_one_line_and_the_simulator_is_stopped(tmp_path, short_config):
    """--out was fine when checked, but by the mission's end a folder sits where mission.rrd goes."""
    out = tmp_path / "run"
    run = AcrRun("mission", "run", short_config, "--out", out)
    try:
        run.wait_until(_has("sim"), 60, "the simulator")
        (out / "mission.rrd").mkdir(parents=True)
    finally:
        code = _finish(run)
    assert code == 2, run.stderr
    assert "cannot write the recording" in run.stderr and "Traceback" not in run.stderr, run.stderr


@pytest.mark.parametrize("distributed", [False, True], ids=["central", "distributed"])
def test_a_core_install_flying_onnx_is_told_the_extra_before_anything_starts(
    tmp_path, onnx_policy, without_viz, distributed
):
    """No pyarrow (a core install with the onboard extra): the recording could not be written at
    the end, so the mission is refused at the start, naming the extra."""
    args = ["mission", "run", "--out", tmp_path / "run", "--policy", onnx_policy]
    run = AcrRun(*args, *(["--distributed"] if distributed else []), env=without_viz)
    code = _finish(run, 60)
    assert code == 2, run.stderr
    assert run.stderr.strip().splitlines() == [
        "acr mission: needs pyarrow, not installed: pip install 'acr-flight[viz]'"
    ], run.stderr
    assert not run.seen, "started a process before refusing"


def test_a_mission_whose_recording_goes_into_a_folder_is_refused_before_anything_starts(tmp_path):
    out = tmp_path / "run"
    (out / "mission.rrd").mkdir(parents=True)
    run = AcrRun("mission", "run", "--out", out)
    code = _finish(run, 60)
    assert code == 2 and "mission.rrd is a folder" in run.stderr, run.stderr
    assert not run.seen, "started a process before refusing"


@pytest.mark.slow
def test_an_evaluation_through_mavlink_stopped_by_sigterm_stops_its_simulator(tmp_path):
    cfg = load_config(episode__num_steps=STEPS)
    policies = tmp_path / "policies"
    policies.mkdir()
    write_policy(policies / "comp2.pt", "comp2", cfg)
    config = tmp_path / "short.yaml"
    config.write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
    run = AcrRun("evaluate", "--config", config, "--policies", policies, "--episodes", 1, "--out", tmp_path / "e",
                 "--through-mavlink", "--no-progress")  # fmt: skip
    try:
        run.wait_until(_has("sim"), 240, "the first episode's simulator")
        run.signal(signal.SIGTERM)
    finally:
        code = _finish(run, 60)
    assert code == 130, run.stderr
    assert "Traceback" not in run.stderr, run.stderr


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_a_web_replay_stopped_stops_its_viewer(tmp_path, sig):
    from acr_flight.model import MdpParams
    from acr_flight.replay.recording import MissionRecorder

    rrd = tmp_path / "mission.rrd"
    MissionRecorder(rrd, MdpParams.from_config(load_config())).close()  # the layout alone
    run = AcrRun("replay", rrd, "--web", "--port", free_base_port(2))
    try:
        run.wait_until(lambda r: "Ctrl-C to stop" in r.stdout, 90, "the viewer")
        assert run.seen, "no viewer process under acr replay"
        run.signal(sig)
    finally:
        code = _finish(run, 60)
    assert code == 0 and "stopped" in run.stdout, run.stderr


_RACE = """
import os, signal, subprocess, sys
from acr_flight import launch

started = []

def spawn():
    started.append(subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"],
                                    preexec_fn=launch.unblock_stop_signals))
    print(started[0].pid, flush=True)
    os.kill(os.getpid(), signal.SIGTERM)  # Ctrl-C's path while the owner's block is open
    return started[0]

try:
    with launch.ProcessOwner() as owner:
        owner.start(spawn)
except KeyboardInterrupt:
    print("interrupted", started[0].returncode, flush=True)
"""


def test_a_stop_signal_that_comes_while_a_process_starts_waits_until_it_is_owned():
    """The distributed mission's race, made certain, in a command's own process (its main thread,
    where the signal handlers live): SIGTERM arrives after a process exists but before its owner
    holds it. It is held back until then, so the owner stops the process (by SIGTERM, which the
    child gets again: not SIGKILL), and then the command is interrupted."""
    proc = subprocess.run([sys.executable, "-c", _RACE], capture_output=True, text=True, timeout=120)
    lines = proc.stdout.split()
    child = int(lines[0])
    try:
        os.kill(child, 0)
    except ProcessLookupError:
        pass
    else:
        os.kill(child, signal.SIGKILL)
        pytest.fail("the process started as the signal came outlived its owner")
    assert lines[1:] == ["interrupted", str(-signal.SIGTERM)], (proc.stdout, proc.stderr)
