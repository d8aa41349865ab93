"""``acr sweep``: schemes x seeds x algorithms (x a grid of settings), each training run a Ray task.

A sweep folder ``DIR`` holds:

    DIR/sweep.json     the manifest: the spec, and per run its status (pending, queued, running,
                       done, failed, interrupted), attempts, errors and result; rewritten atomically
                       after every change, so ``--resume`` reads exactly what was asked
    DIR/<run id>/      an ``acr train --out`` folder (metrics.csv, TensorBoard events,
                       checkpoint.pt, policy.pt and its card policy.json, the training curves)
                       plus config.yaml (the run's mission config, overrides applied) and
                       worker.json (the process and node running its latest attempt)

Each run is one Ray task of one CPU with ``max_retries=0``: a worker that dies (killed, out of
memory, its node lost) or a run that raises is recorded as failed with its error, and the others
go on. ``--resume DIR`` submits again every run not done; one with a checkpoint continues from
it, so a killed-and-resumed run is the same run as an uninterrupted one (the Trainer's
checkpoint holds its RNGs, buffer and worlds). Ctrl-C cancels the running tasks; each finishes
its iteration and checkpoints (``learn.run.train``'s SIGINT handling) before Ray is shut down.

With no address the sweep starts a local Ray instance of ``num_cpus`` (default: this machine's)
and stops it at the end; with an address it joins that cluster, whose nodes must have the same
acr-flight installed and see ``DIR`` on shared storage (each run checks that it does).
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import logging
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from acr_flight.config import ConfigError, MissionConfig, load_config
from acr_flight.learn.args import ALGORITHMS, TrainArgs

log = logging.getLogger(__name__)

MANIFEST = "sweep.json"
FORMAT = "acr-sweep/1"


#: TrainArgs fields a sweep sets itself (one run is one scheme and one seed; one CPU each).
_PER_RUN = ("scheme", "algorithm", "seed", "threads")

#: How long a cancelled run may take to finish its iteration and write its checkpoint.
CANCEL_GRACE_S = 120.0


@dataclass(frozen=True)
class SweepSpec:
    """What a sweep trains: every combination of algorithm, scheme, grid point and seed.

    ``settings`` and ``grid`` keys are TrainArgs fields (``lr``, ``num_envs``, ``iterations``) or
    mission-config fields written ``section.field`` (``users.num_users``).
    """

    schemes: tuple[str, ...]
    seeds: tuple[int, ...]
    config: str
    algorithms: tuple[str, ...] = ("mappo",)
    settings: dict[str, Any] = field(default_factory=dict)
    grid: dict[str, list[Any]] = field(default_factory=dict)


def split_settings(settings: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(TrainArgs keyword arguments, load_config overrides); bad keys or values raise ConfigError."""
    defaults = TrainArgs()
    train_kwargs: dict[str, Any] = {}
    overrides: dict[str, Any] = {}
    for key, value in settings.items():
        if "." in key:
            overrides[key.replace(".", "__")] = value
            continue
        if key in _PER_RUN or not hasattr(defaults, key):
            allowed = ", ".join(f.name for f in dataclasses.fields(TrainArgs) if f.name not in _PER_RUN)
            raise ConfigError(f"{key}: not a training setting (one of {allowed}) nor a config field section.field")
        kind = type(getattr(defaults, key))
        try:
            train_kwargs[key] = _parse(kind, value)
        except ValueError:
            raise ConfigError(f"{key}={value}: expected {kind.__name__}") from None
    return train_kwargs, overrides


def _parse(kind: type, value: Any) -> Any:
    """A ``--set`` / ``--grid`` value as the TrainArgs field's type; ValueError if it is none."""
    if kind is bool:
        text = str(value).lower()
        if text not in ("true", "false", "1", "0"):
            raise ValueError(value)
        return text in ("true", "1")
    return kind(value) if kind is float else int(str(value))


def plan(spec: SweepSpec) -> dict[str, dict[str, Any]]:
    """The runs, by id (``<scheme>_s<seed>``, prefixed by the algorithm when there are several and
    suffixed by the grid point); each names its ``variant``, the runs that differ only by seed."""
    from acr_flight.actor import Scheme

    for name in spec.algorithms:
        if name not in ALGORITHMS:
            raise ConfigError(f"unknown algorithm {name!r}; choose one of {', '.join(ALGORITHMS)}")
    for scheme in spec.schemes:
        Scheme.parse(scheme)
    if not spec.schemes or not spec.seeds:
        raise ConfigError("a sweep needs at least one scheme and one seed")
    if len(set(spec.seeds)) != len(spec.seeds):
        raise ConfigError(f"seeds repeat: {list(spec.seeds)}")
    keys = list(spec.grid)
    points = [dict(zip(keys, values)) for values in itertools.product(*(spec.grid[k] for k in keys))]
    runs: dict[str, dict[str, Any]] = {}
    for algorithm, scheme, point in itertools.product(spec.algorithms, spec.schemes, points):
        settings = {**spec.settings, **point}
        train_kwargs, overrides = split_settings(settings)
        load_config(spec.config, **overrides)  # a bad setting fails now, not in every task
        try:
            TrainArgs(scheme=scheme, algorithm=algorithm, **train_kwargs)
        except ValueError as e:
            raise ConfigError(f"--set/--grid: {e}") from None
        head = f"{algorithm}_" if len(spec.algorithms) > 1 else ""
        tail = "".join(f"_{k}={v}" for k, v in point.items()).replace("/", "-")
        variant = " ".join([*([algorithm] if head else []), scheme, *(f"{k}={v}" for k, v in point.items())])
        for seed in spec.seeds:
            runs[f"{head}{scheme}_s{seed}{tail}"] = {
                "algorithm": algorithm,
                "scheme": scheme,
                "seed": seed,
                "variant": variant,
                "settings": settings,
                "status": "pending",
                "attempts": 0,
                "errors": [],
                "result": None,
            }
    return runs


def iterations_of(run: dict[str, Any]) -> int:
    """A run's iterations: its setting, else its algorithm's default."""
    return int(run["settings"].get("iterations", TrainArgs(algorithm=run["algorithm"]).iterations))


# --------------------------------------------------------------------------- one run (a Ray task)


def train_run(run_dir: str, run: dict[str, Any]) -> dict[str, Any]:
    """Train one run in its folder, continuing from its checkpoint if it has one; returns a
    summary of its card. Runs in a Ray worker, possibly on another node."""
    import ray

    out = Path(run_dir)
    if not (out.parent / MANIFEST).is_file():
        raise ConfigError(
            f"{out.parent} is not visible from node {platform.node()}: a sweep folder must be on storage "
            "every node of the cluster shares"
        )
    context = ray.get_runtime_context()
    worker = {"pid": os.getpid(), "host": platform.node(), "node_id": context.get_node_id()}
    (out / "worker.json").write_text(json.dumps(worker | {"attempt": run["attempts"]}))
    train_kwargs, _ = split_settings(run["settings"])
    args = TrainArgs(scheme=run["scheme"], algorithm=run["algorithm"], seed=run["seed"], threads=1, **train_kwargs)
    from acr_flight.learn.run import train

    resumed = (out / "checkpoint.pt").is_file()
    t0 = time.perf_counter()
    card = train(args, out / "config.yaml", out, resume=resumed, progress=False, tensorboard=True)
    return {
        "iterations": card.iterations,
        "resumed": resumed,
        "wall_time_s": round(time.perf_counter() - t0, 1),
        "training_wall_time_s": card.training_wall_time_s,
        "selected_iteration": card.selected_iteration,
        "validation_support_rate_mean_t20_40": card.validation_support_rate_mean_t20_40,
        "test_support_rate_mean_t20_40": round(card.test_protocol.support_rate_mean_t20_40, 4),
    }


def last_metrics(run_dir: Path) -> dict[str, float]:
    """The last complete row of a run's metrics.csv ({} before the first), readable while it trains."""
    try:
        lines = (run_dir / "metrics.csv").read_text().splitlines()
    except OSError:
        return {}
    if len(lines) < 2:
        return {}
    header = lines[0].split(",")
    for line in reversed(lines[1:]):
        values = line.split(",")
        if len(values) == len(header):
            try:
                return dict(zip(header, map(float, values)))
            except ValueError:
                continue
    return {}


# --------------------------------------------------------------------------- the driver


def _save(path: Path, manifest: dict[str, Any]) -> None:
    """Atomic, as the checkpoints are: a killed driver never leaves half a manifest."""
    tmp = path.with_suffix(".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, path)


def load_manifest(out: str | Path) -> dict[str, Any]:
    path = Path(out) / MANIFEST
    try:
        manifest = json.loads(path.read_text())
    except OSError:
        raise ConfigError(f"{out}: not a sweep folder (no {MANIFEST})") from None
    except json.JSONDecodeError as e:
        raise ConfigError(f"{path}: not valid JSON: {e}") from None
    if manifest.get("format") != FORMAT:
        raise ConfigError(f"{path}: format {manifest.get('format')!r}, expected {FORMAT}")
    return manifest


def done_runs(manifest: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The manifest's finished runs, by run id: what evaluation and selection read."""
    return {run_id: run for run_id, run in manifest["runs"].items() if run["status"] == "done"}


def run_config(out: str | Path, run_id: str, **overrides: Any) -> MissionConfig:
    """A run's own mission config (``config.yaml`` in its folder): a ``--set`` of a config field,
    such as the coverage grid, changes what its policy observes."""
    return load_config(Path(out) / run_id / "config.yaml", **overrides)


def create(out: str | Path, spec: SweepSpec) -> dict[str, Any]:
    """Write the manifest and each run's folder with its mission config; refuse a folder that
    already holds a sweep (that is what ``--resume`` is for)."""
    out = Path(out)
    if (out / MANIFEST).exists():
        raise ConfigError(f"{out} already holds a sweep; continue it with: acr sweep --resume {out}")
    spec = dataclasses.replace(spec, config=str(Path(spec.config).resolve()))
    runs = plan(spec)
    _write_run_configs(out, spec, runs)
    manifest = {"format": FORMAT, "spec": dataclasses.asdict(spec), "runs": runs, "sessions": []}
    _save(out / MANIFEST, manifest)
    return manifest


def _write_run_configs(out: Path, spec: SweepSpec, runs: dict[str, dict[str, Any]]) -> None:
    for run_id, run in runs.items():
        _, overrides = split_settings(run["settings"])
        cfg = load_config(spec.config, **overrides)
        (out / run_id).mkdir(parents=True, exist_ok=True)
        (out / run_id / "config.yaml").write_text(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False))


def add_seeds(out: str | Path, seeds: tuple[int, ...]) -> list[str]:
    """Grow the sweep in ``out`` by ``seeds``: every variant gets a run per new seed; returns their ids.

    Intervals over seeds narrow as a sweep grows, so a sweep can take more seeds later without
    training again the runs it already has.
    """
    out = Path(out)
    manifest = load_manifest(out)
    spec = SweepSpec(**manifest["spec"])
    spec = dataclasses.replace(spec, seeds=tuple(spec.seeds) + tuple(s for s in seeds if s not in spec.seeds))
    runs = {run_id: run for run_id, run in plan(spec).items() if run_id not in manifest["runs"]}
    _write_run_configs(out, spec, runs)
    manifest["spec"], manifest["runs"] = dataclasses.asdict(spec), manifest["runs"] | runs
    _save(out / MANIFEST, manifest)
    return list(runs)


class SweepInterrupted(KeyboardInterrupt):
    """Ctrl-C: the running runs were cancelled and checkpointed; the manifest says which."""


def run_sweep(
    out: str | Path, address: str | None = None, num_cpus: int | None = None, progress: bool = True
) -> dict[str, Any]:
    """Run (or continue) every run of the sweep in ``out`` that is not done; returns the manifest.

    A failed run is recorded and the others go on. Ctrl-C raises SweepInterrupted once the
    running runs have checkpointed and Ray is shut down.
    """
    out = Path(out).resolve()
    manifest = load_manifest(out)
    todo = [run_id for run_id, run in manifest["runs"].items() if run["status"] != "done"]
    if not todo:
        log.info("%s: every run is done", out)
        return manifest
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # offline machines: no usage report
    import ray

    t0 = time.time()
    session: dict[str, Any] = {"started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(t0))}
    manifest["sessions"].append(session)
    try:
        _start_ray(ray, address, num_cpus)
        session |= {"ray_version": ray.__version__, "address": address, "cpus": ray.cluster_resources().get("CPU")}
        _drive(ray, out, manifest, todo, progress)
    finally:
        ray.shutdown()
        session["wall_time_s"] = round(time.time() - t0, 1)
        _save(out / MANIFEST, manifest)
    return manifest


def _start_ray(ray, address: str | None, num_cpus: int | None) -> None:
    quiet = {"log_to_driver": False, "configure_logging": False}
    if address:
        ray.init(address=address, **quiet)
    else:
        cpus = num_cpus or os.cpu_count() or 1
        ray.init(num_cpus=cpus, include_dashboard=False, object_store_memory=256 * 2**20, **quiet)
    log.info("Ray %s: %s CPUs", ray.__version__, ray.cluster_resources().get("CPU"))


def _drive(ray, out: Path, manifest: dict[str, Any], todo: list[str], progress: bool) -> None:
    """Submit the runs, follow them until each ends, record each ending; on Ctrl-C cancel them."""
    from tqdm import tqdm

    runs = manifest["runs"]
    task = ray.remote(num_cpus=1, max_retries=0)(train_run)
    refs = {}
    for run_id in todo:
        runs[run_id]["status"] = "queued"  # until its task starts (``_show`` sees its worker.json)
        runs[run_id]["attempts"] += 1
    _save(out / MANIFEST, manifest)
    for run_id in todo:
        refs[task.remote(str(out / run_id), runs[run_id])] = run_id
    total = sum(iterations_of(runs[r]) for r in todo)
    bar = tqdm(total=total, desc="acr sweep", unit="it", disable=not progress, dynamic_ncols=True, mininterval=1.0)
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1, timeout=2.0)
            for ref in ready:
                _record(ray, ref, refs[ref], runs[refs[ref]], out)
                _save(out / MANIFEST, manifest)
                bar.write(_ending_line(refs[ref], runs[refs[ref]]))
            if _show(bar, out, runs, todo):
                _save(out / MANIFEST, manifest)
    except KeyboardInterrupt:
        bar.write("acr sweep: interrupted; stopping the running runs at their next iteration (checkpointed)")
        _cancel(ray, pending, refs, runs, out)
        _save(out / MANIFEST, manifest)
        raise SweepInterrupted from None
    finally:
        bar.close()


def _record(ray, ref, run_id: str, run: dict[str, Any], out: Path) -> None:
    """A finished task: its result, or its error (the run is then failed, and resumable)."""
    try:
        run["result"] = ray.get(ref)
        run["status"] = "done"
    except ray.exceptions.RayError as e:  # WorkerCrashedError, RayTaskError(...), NodeDiedError, ...
        cause = getattr(e, "cause", None)
        error = cause if isinstance(cause, BaseException) else e
        message = str(error).strip().splitlines()
        run["status"] = "failed"
        run["errors"].append(
            {
                "attempt": run["attempts"],
                "type": type(error).__name__,
                "message": (message[-1] if message else "")[:500],
                "at_iteration": int(last_metrics(out / run_id).get("iteration", 0)),
            }
        )
        log.warning("%s failed: %s: %s", run_id, run["errors"][-1]["type"], run["errors"][-1]["message"])


def _cancel(ray, pending: list, refs: dict, runs: dict[str, Any], out: Path) -> None:
    """Cancel the running tasks (Ray raises SIGINT's KeyboardInterrupt in each, which checkpoints),
    wait for them to end, and mark them interrupted. A second Ctrl-C stops them at once."""
    for ref in pending:
        ray.cancel(ref)
    try:
        ray.wait(pending, num_returns=len(pending), timeout=CANCEL_GRACE_S)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref, force=True)
    for ref in pending:
        run = runs[refs[ref]]
        run["status"] = "interrupted"
        at = int(last_metrics(out / refs[ref]).get("iteration", 0))
        run["errors"].append({"attempt": run["attempts"], "type": "KeyboardInterrupt", "at_iteration": at})


def _ending_line(run_id: str, run: dict[str, Any]) -> str:
    if run["status"] == "done":
        r = run["result"]
        return (
            f"{run_id}: done, {r['iterations']} iterations in {r['wall_time_s']} s; "
            f"test support rate (mean t=20..40) {r['test_support_rate_mean_t20_40']:.3f}"
        )
    e = run["errors"][-1]
    return f"{run_id}: failed at iteration {e['at_iteration']}: {e['type']}: {e['message']}"


def _show(bar, out: Path, runs: dict[str, Any], todo: list[str]) -> bool:
    """The bar counts the runs' logged iterations; its text gives each running run's latest figures.
    Returns whether a queued run was seen to start (the manifest then changes)."""
    done = 0
    figures = []
    started = False
    for run_id in todo:
        run = runs[run_id]
        if run["status"] == "queued" and _started(out / run_id, run["attempts"]):
            run["status"] = "running"
            started = True
        row = last_metrics(out / run_id)
        if run["status"] == "done":
            done += iterations_of(run)
            continue
        done += int(row.get("iteration", 0))
        if run["status"] == "running" and row:
            figures.append(f"{run_id} R={row['episode_reward_total']:.0f} sr={row['support_rate']:.2f}")
    counts = {s: sum(runs[r]["status"] == s for r in todo) for s in ("queued", "running", "done", "failed")}
    bar.update(max(0, min(done, bar.total) - bar.n))
    bar.set_postfix_str(
        " ".join(f"{v} {k}" for k, v in counts.items()) + (" | " if figures else "") + ", ".join(figures)
    )
    return started


def _started(run_dir: Path, attempt: int) -> bool:
    """Whether this attempt's task has started: it writes worker.json first."""
    try:
        return json.loads((run_dir / "worker.json").read_text())["attempt"] == attempt
    except (OSError, ValueError, KeyError):
        return False
