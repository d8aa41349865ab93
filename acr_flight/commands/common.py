"""What several subcommands share."""

from __future__ import annotations

from pathlib import Path

from acr_flight import actor
from acr_flight.config import ConfigError, MissionConfig


def output_dir(path: str | Path) -> Path:
    """``--out``: the folder, made with its parents if missing; a file in its place is bad input,
    reported in one line (as ConfigError, which ``acr`` turns into exit 2) instead of a traceback."""
    out = Path(path)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(f"--out {out}: a file is in the way (expected a folder)") from None
    except OSError as e:
        raise ConfigError(f"--out {out}: cannot make the folder: {e.strerror}") from None
    return out


def piloted(takeovers: list[dict]) -> str:
    """'uav_1 (mode RTL), uav_3 (mode LOITER)': the vehicles handed over to the pilot in command
    (summary.json's ``taken_over`` records), each in the mode it was in then."""
    return ", ".join(f"{k['uav']} (mode {k['mode']})" for k in takeovers)


def plot_mission_png(summary: dict, extra: dict, cfg, out: Path) -> Path | None:
    """``out/mission.png`` of a flown mission, from its summary and the vehicles' own .tlogs (the
    same picture for ``acr mission run`` and ``acr deploy``); None when no step was flown."""
    from acr_flight.replay.mission_png import plot_mission
    from acr_flight.replay.tlog import read_mission_flight

    if not summary["steps"]:
        return None
    flight = read_mission_flight(out, cfg)
    return plot_mission({**summary, **extra}, cfg.map.width_m, cfg.map.height_m, out / "mission.png", flight)


def load_actor(path: str | Path, config: str | Path | MissionConfig | None = None) -> actor.Actor:
    """``--policy``: an export folder or a ``.onnx`` file in one gives ``OnnxActor`` (no torch); anything
    else is a torch policy file (``load_policy``). With a config, refuse one that does not fit it."""
    path = Path(path)
    if not (path.is_dir() or path.suffix == ".onnx"):
        from acr_flight.learn.policy import load_policy  # torch, imported only here

        return load_policy(path, config)
    if not path.exists():
        raise actor.PolicyMismatch(f"{path}: no such file")
    return actor.OnnxActor(path if path.is_dir() else path.parent, config)
