"""Typed, validated mission configuration.

Every number the paper (section IV, Table "Environmental setup parameters") or
docs/model.md fixes lives in ``mission_configs/paper.yaml`` and is loaded
into these models. Unknown keys are errors, so a misspelt key never silently
falls back to a default.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from acr_flight import resources

log = logging.getLogger(__name__)

PAPER_CONFIG = resources.paper_config()


class ConfigError(ValueError):
    """A mission config that cannot be used; the message names the file and the field."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class GeoOrigin(_Strict):
    """Where the map's south-west corner lies on the globe (docs/model.md)."""

    lat_deg: float = Field(37.5, ge=-90, le=90)
    lon_deg: float = Field(127.0, ge=-180, le=180)
    alt_m: float = 0.0


class MapConfig(_Strict):
    width_m: float = Field(2400.0, gt=0)
    height_m: float = Field(2400.0, gt=0)
    origin: GeoOrigin = GeoOrigin()


class FleetConfig(_Strict):
    num_agents: int = Field(4, ge=1)
    num_non_agents: int = Field(3, ge=0)
    cruise_speed_mps: float = Field(5.5556, gt=0)
    survey_altitude_m: float = Field(50.0, gt=0)
    altitude_step_m: float = Field(5.0, ge=0)
    non_agent_distance_m: float = Field(750.0, ge=0)
    non_agent_resolution_p: int = Field(1080, gt=0)
    non_agent_failure_prob: float = Field(0.03, ge=0, le=1)


class UserClusters(_Strict):
    """Users in ``count`` tight groups (``users.layout: clustered``, docs/model.md): each group's
    centre uniform at least ``margin_m`` inside the map, its users Gaussian around it with
    ``sigma_m`` per axis, clipped to the map; group sizes as even as N allows. With
    ``users.layout: mixed`` each world's users are grouped so with probability ``share``, and
    uniform otherwise."""

    count: int = Field(4, ge=1)
    sigma_m: float = Field(100.0, gt=0)
    margin_m: float = Field(300.0, ge=0)
    share: float = Field(0.5, ge=0, le=1)


class UsersConfig(_Strict):
    num_users: int = Field(25, ge=1)
    random_walk_sigma_m: float = Field(0.0, ge=0)
    #: Where the users are drawn each episode: uniform on the map (paper), in ``clusters``, or
    #: per world one or the other (``mixed``: grouped with probability ``clusters.share``).
    layout: Literal["uniform", "clustered", "mixed"] = "uniform"
    clusters: UserClusters = UserClusters()

    @model_validator(mode="after")
    def _clusters_fit(self) -> UsersConfig:
        if self.layout == "uniform" and "clusters" in self.model_fields_set:
            raise ValueError("users.clusters is read only with users.layout: clustered or mixed")
        if self.layout == "clustered" and "share" in self.clusters.model_fields_set:
            raise ValueError("users.clusters.share is read only with users.layout: mixed")
        if self.layout != "uniform" and self.clusters.count > self.num_users:
            raise ValueError(f"users.clusters.count ({self.clusters.count}) exceeds users.num_users ({self.num_users})")
        return self

    @property
    def clustered_share(self) -> float:
        """The probability that a world's users are drawn in groups: 0 uniform, 1 clustered."""
        return {"uniform": 0.0, "clustered": 1.0}.get(self.layout, self.clusters.share)

    @model_serializer(mode="wrap")
    def _without_unread_cluster_settings(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        """Each layout dumps without the settings it does not read, so configs and policy cards
        written before an option keep their digests."""
        data = handler(self)
        if self.layout == "uniform":
            data.pop("layout", None)
            data.pop("clusters", None)
        elif self.layout == "clustered":
            data["clusters"].pop("share", None)
        return data


class EpisodeConfig(_Strict):
    step_s: float = Field(60.0, gt=0)
    num_steps: int = Field(40, ge=1)


class ActionsConfig(_Strict):
    alpha_m: float = Field(333.0, gt=0)
    beta_m: float = Field(236.0, gt=0)


class CameraConfig(_Strict):
    resolutions_p: tuple[int, ...] = (720, 1080, 2160)
    base_radius_m: float = Field(500.0, gt=0)
    base_power_w: float = Field(5.0, ge=0)

    @field_validator("resolutions_p")
    @classmethod
    def _sorted_nonempty(cls, v: tuple[int, ...]) -> tuple[int, ...]:
        if len(v) == 0:
            raise ValueError("needs at least one resolution")
        if any(q <= 0 for q in v):
            raise ValueError("resolutions must be positive")
        if list(v) != sorted(set(v)):
            raise ValueError("resolutions must be strictly increasing")
        return v


class EnergyConfig(_Strict):
    hover_power_w: float = Field(128.89, ge=0)
    cruise_power_w: float = Field(170.32, ge=0)
    battery_wh: float = Field(100.0, gt=0)
    reserve_wh: float = Field(20.0, ge=0)


class RewardConfig(_Strict):
    rho_e1: float = 1.0
    rho_e2: float = 1.0
    rho_c: float = 1.0
    rho_u: float = 3.0
    overlap_threshold: float = Field(0.5, ge=0, le=1)


class ObservationConfig(_Strict):
    """Optional blocks of s_m beyond the default layout (docs/model.md)."""

    #: G: a G x G grid of the map, 1 where a cell's centre lies in the agent's coverage Lambda_m
    #: (section III-B's c_m). 0: none (default). Table III's D suggests the paper fed such a grid.
    coverage_grid_cells: int = Field(0, ge=0, le=64)


class ProtocolConfig(_Strict):
    """The paper's test protocol: fixed user and non-agent positions across episodes."""

    fixed_layout: bool = False
    layout_seed: int = 2021


class LinkFault(_Strict):
    vehicle: int = Field(ge=0)
    at_s: float = Field(ge=0)


class BatteryFault(_Strict):
    vehicle: int = Field(ge=0)
    at_s: float = Field(ge=0)
    drop_wh: float = Field(gt=0)


class GpsFixLoss(_Strict):
    """A vehicle's GPS loses its fix at a sim time, for good (at_s 0: it never has one)."""

    vehicle: int = Field(ge=0)
    at_s: float = Field(ge=0)


class SimConfig(_Strict):
    """Settings of the MAVLink simulator that the MDP itself does not use."""

    gps_noise_sigma_m: float = Field(0.0, ge=0)
    detection_noise_sigma_m: float = Field(0.0, ge=0)
    max_accel_mps2: float = Field(3.0, gt=0)
    max_climb_mps: float = Field(3.0, gt=0)
    max_yaw_rate_dps: float = Field(90.0, gt=0)
    ground_station_sysid: int = Field(250, ge=1, le=255)
    packet_loss_pct: float = Field(0.0, ge=0, le=100)
    #: Loss on the radio mesh (the simulator's mesh hub: leader link, agent states, briefings).
    mesh_loss_pct: float = Field(0.0, ge=0, le=100)
    latency_ms: float = Field(0.0, ge=0)
    link_cuts: tuple[LinkFault, ...] = ()
    battery_faults: tuple[BatteryFault, ...] = ()
    gps_fix_losses: tuple[GpsFixLoss, ...] = ()
    #: Vehicle seconds to a 3D GPS fix, to home (ArduPilot: the EKF origin) and to a position estimate
    #: good enough to arm; None: as the real stack (ArduPilot 10 / 20 / 40 s, PX4 2 / 3 / 5 s).
    gps_fix_after_s: float | None = Field(None, ge=0)
    home_after_s: float | None = Field(None, ge=0)
    ekf_ready_after_s: float | None = Field(None, ge=0)
    #: Each vehicle carries a MAVLink camera (component 100); false: none, as on a vehicle without one.
    camera: bool = True
    #: The agents' launch pads lie this far apart along the east, centred on the map.
    pad_spacing_m: float = Field(10.0, ge=0)


class MissionConfig(_Strict):
    map: MapConfig = MapConfig()
    fleet: FleetConfig = FleetConfig()
    users: UsersConfig = UsersConfig()
    episode: EpisodeConfig = EpisodeConfig()
    actions: ActionsConfig = ActionsConfig()
    camera: CameraConfig = CameraConfig()
    energy: EnergyConfig = EnergyConfig()
    reward: RewardConfig = RewardConfig()
    observation: ObservationConfig = ObservationConfig()
    protocol: ProtocolConfig = ProtocolConfig()
    sim: SimConfig = SimConfig()

    @model_validator(mode="after")
    def _map_holds_a_move(self) -> MissionConfig:
        move = max(self.actions.alpha_m, self.actions.beta_m)
        if min(self.map.width_m, self.map.height_m) < move:
            raise ValueError(
                f"map.width_m/height_m ({self.map.width_m} x {self.map.height_m} m) is smaller than one move ({move} m)"
            )
        if self.users.layout != "uniform" and 2 * self.users.clusters.margin_m >= min(
            self.map.width_m, self.map.height_m
        ):
            raise ValueError(
                f"users.clusters.margin_m ({self.users.clusters.margin_m} m) must be under half the "
                f"map's shorter side ({min(self.map.width_m, self.map.height_m)} m)"
            )
        if 2 * self.camera.base_radius_m >= min(self.map.width_m, self.map.height_m):
            raise ValueError(
                f"camera.base_radius_m ({self.camera.base_radius_m} m) must be under half the "
                f"map's shorter side ({min(self.map.width_m, self.map.height_m)} m)"
            )
        return self

    # Derived quantities, named as in the paper.

    @property
    def coverage_radius_m(self) -> tuple[float, ...]:
        """R(q) = R_0 * sqrt(q_0 / q): coverage area inversely proportional to q (docs/model.md)."""
        q0 = self.camera.resolutions_p[0]
        return tuple(self.camera.base_radius_m * math.sqrt(q0 / q) for q in self.camera.resolutions_p)

    @property
    def camera_power_w(self) -> tuple[float, ...]:
        """e^c power: 5 W scaled by R(q)/R(q_0) (paper eq. 5 with docs/model.md's scaling)."""
        r0 = self.coverage_radius_m[0]
        return tuple(self.camera.base_power_w * r / r0 for r in self.coverage_radius_m)

    @property
    def num_uavs(self) -> int:
        return self.fleet.num_agents + self.fleet.num_non_agents

    def survey_altitude_of(self, agent: int) -> float:
        return self.fleet.survey_altitude_m + self.fleet.altitude_step_m * agent

    def digest(self) -> str:
        """A short hash of every value, recorded in policy cards."""
        blob = json.dumps(self.dump_for_digest(), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]

    def dump_for_digest(self) -> dict[str, Any]:
        """Every value, but a section added after policies were shipped is left out while it holds
        its defaults: a config (and a card) from before it keeps its digest."""
        dump = self.model_dump(mode="json")
        for name in _LATER_SECTIONS:
            if getattr(self, name) == type(getattr(self, name))():
                del dump[name]
        return dump


#: Sections added after configs and cards were first digested (``MissionConfig.dump_for_digest``).
_LATER_SECTIONS = ("observation",)


def _deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for k, v in extra.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def _overrides_to_tree(overrides: dict[str, Any]) -> dict[str, Any]:
    """``fleet__num_agents=2`` or ``{"fleet": {"num_agents": 2}}`` -> nested dict."""
    tree: dict[str, Any] = {}
    for key, value in overrides.items():
        parts = key.split("__")
        node = tree
        for p in parts[:-1]:
            node = node.setdefault(p, {})
        node[parts[-1]] = value
    return tree


def _format_error(source: str, err: ValidationError) -> str:
    lines = [f"{source}: invalid mission config"]
    for e in err.errors():
        field = ".".join(str(p) for p in e["loc"]) or "(top level)"
        msg = e["msg"]
        if e["type"] == "extra_forbidden":
            msg = "unknown key (misspelt?)"
        lines.append(f"  field '{field}': {msg} (got {e.get('input')!r})")
    return "\n".join(lines)


def yaml_problem(e: yaml.YAMLError) -> str:
    """A YAML error in one line: what is wrong and where (PyYAML's own message spans several,
    quoting the text)."""
    mark = getattr(e, "problem_mark", None)
    problem = getattr(e, "problem", None) or str(e).splitlines()[0]
    return f"{problem} (line {mark.line + 1}, column {mark.column + 1})" if mark is not None else problem


def load_config(path: str | Path | MissionConfig | None = None, **overrides: Any) -> MissionConfig:
    """Load a YAML mission config, apply keyword overrides, and validate.

    ``path`` None means the paper's config. Overrides use ``section__field=value``
    or a nested dict per section, e.g. ``load_config(fleet__num_agents=2)``.
    """
    if isinstance(path, MissionConfig):
        data: dict[str, Any] = path.model_dump()
        source = "<MissionConfig>"
    else:
        p = Path(path) if path is not None else PAPER_CONFIG
        source = str(p)
        try:
            text = p.read_text()
        except OSError as e:
            raise ConfigError(f"{source}: cannot read mission config: {e.strerror}") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            raise ConfigError(f"{source}: not valid YAML: {yaml_problem(e)}") from None
        if data is None or data == {}:  # a file flown as the defaults by mistake would look like a mission
            raise ConfigError(f"{source}: the config is empty (leave the config out to fly the paper's)")
        if not isinstance(data, dict):
            raise ConfigError(f"{source}: a mission config must be a mapping of sections")
    if overrides:
        data = _deep_merge(data, _overrides_to_tree(overrides))
        source += " (with overrides)"
    try:
        cfg = MissionConfig.model_validate(data)
    except ValidationError as e:
        raise ConfigError(_format_error(source, e)) from None
    log.debug("mission config %s: digest %s", source, cfg.digest())
    return cfg
