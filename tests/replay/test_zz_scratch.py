import json, shutil, time
import numpy as np
from acr_flight.replay import recording

def test_measure(fly_recorded, monkeypatch):
    T = {"log_step": [], "close": []}
    for name in list(T):
        orig = getattr(recording.MissionRecorder, name)
        def wrap(self, *a, _o=orig, _n=name, **kw):
            t0 = time.perf_counter()
            try:
                return _o(self, *a, **kw)
            finally:
                T[_n].append(time.perf_counter() - t0)
        monkeypatch.setattr(recording.MissionRecorder, name, wrap)
    import pickle
    keep = {}
    orig_close = recording.MissionRecorder.close
    def close_and_keep(self, *a, **kw):
        keep["steps"], keep["events"], keep["params"] = self.steps, self.events, self.p
        return orig_close(self, *a, **kw)
    monkeypatch.setattr(recording.MissionRecorder, "close", close_and_keep)
    out, cfg, result = fly_recorded(40, seed=0)
    (out / "recorder.pkl").write_bytes(pickle.dumps(keep))
    shutil.copytree(out, "/work/scratch/replay_impl/after40", dirs_exist_ok=True)
    from rerun.chunk import RrdReader
    print(json.dumps({"bytes": (out / "mission.rrd").stat().st_size, "chunks": sum(1 for _ in RrdReader(str(out / "mission.rrd")).stream()),
      "log_step_median_ms": 1e3 * float(np.median(T["log_step"])), "log_step_total_s": sum(T["log_step"]), "close_s": T["close"]}))
