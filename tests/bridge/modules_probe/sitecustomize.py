"""Tests only: a Python started with this folder on PYTHONPATH and ACR_MODULES_DIR set writes, as it
exits, its command line and the top-level packages it imported to ACR_MODULES_DIR/<pid>.json, so a
test can read what a real process of a real mission imported."""

import atexit
import json
import os
import sys


def _write() -> None:
    packages = sorted({name.partition(".")[0] for name in sys.modules})
    path = os.path.join(os.environ["ACR_MODULES_DIR"], f"{os.getpid()}.json")
    with open(path, "w") as f:
        json.dump({"argv": sys.argv, "packages": packages}, f)


if os.environ.get("ACR_MODULES_DIR"):
    atexit.register(_write)
