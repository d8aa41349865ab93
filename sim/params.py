"""The parameter protocol (PARAM_REQUEST_LIST / _READ, PARAM_SET -> PARAM_VALUE).

Every parameter is a REAL32, which reads the same under PX4's bytewise and ArduPilot's
C-cast encodings. Unknown names get no answer, as on both autopilots.
"""

from __future__ import annotations

from acr_sim import camera
from acr_sim.flavour import Flavour, mav


def defaults(flavour: Flavour, cfg, sysid: int, takeoff_alt_m: float) -> dict[str, float]:
    """Start-up values: the vehicle's survey altitude is its takeoff and return altitude."""
    sim = cfg.sim
    common = {"ACR_CAM_RES": float(cfg.camera.resolutions_p[0])}
    if flavour.name == "px4":
        return common | {
            "MAV_SYS_ID": float(sysid),
            "MIS_TAKEOFF_ALT": takeoff_alt_m,
            "MPC_XY_CRUISE": cfg.fleet.cruise_speed_mps,
            "MPC_Z_VEL_MAX_UP": sim.max_climb_mps,
            "MPC_LAND_SPEED": 1.0,
            "RTL_RETURN_ALT": takeoff_alt_m,
            "NAV_ACC_RAD": 2.0,
            "COM_OF_LOSS_T": 1.0,
            "COM_OBL_RC_ACT": 0.0,
            "BAT1_CAPACITY": cfg.energy.battery_wh + cfg.energy.reserve_wh,
        }
    return common | {
        "SYSID_THISMAV": float(sysid),
        "PILOT_TKOFF_ALT": takeoff_alt_m * 100,
        "WPNAV_SPEED": cfg.fleet.cruise_speed_mps * 100,
        "WPNAV_SPEED_UP": sim.max_climb_mps * 100,
        "LAND_SPEED": 100.0,
        "RTL_ALT": takeoff_alt_m * 100,
        "WPNAV_RADIUS": 200.0,
        "COM_OF_LOSS_T": 1.0,
        "COM_OBL_RC_ACT": 0.0,
        "BATT_CAPACITY": cfg.energy.battery_wh + cfg.energy.reserve_wh,
    }


class Params:
    def __init__(self, values: dict[str, float]):
        self.values = values
        self.names = list(values)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def _value_msg(self, v, name: str):
        return v.link.mav.param_value_encode(
            name.encode(), float(self.values[name]), mav.MAV_PARAM_TYPE_REAL32, len(self.names), self.names.index(name)
        )

    def handle(self, v, msg) -> None:
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            for name in self.names:
                v.link.send(self._value_msg(v, name))
            return
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:
                if msg.param_index >= len(self.names):
                    return
                name = self.names[msg.param_index]
            if name in self.values:
                v.link.send(self._value_msg(v, name))
        elif kind == "PARAM_SET" and name in self.values:
            self.set(v, name, float(msg.param_value))
            v.link.send(self._value_msg(v, name))

    def set(self, v, name: str, value: float) -> None:
        """Apply a PARAM_SET; a camera resolution outside the list is refused (value unchanged)."""
        if value != value:  # NaN
            return
        if name == "ACR_CAM_RES":
            camera.set_resolution_p(v, value)
            return
        self.values[name] = value
