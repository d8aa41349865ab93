"""``acr -v/-vv/-q``: one stderr handler set by the CLI; the library only logs."""

from __future__ import annotations

from acr_flight.launch import free_base_port
from helpers import acr


def _sim(*flags: str):
    """A lockstep simulator that stops at once: it loads a config, which logs at debug level."""
    return acr(*flags, "sim", "--lockstep", "--duration", "0", "--base-port", free_base_port(7))


def test_debug_records_show_with_vv_and_not_by_default():
    loud, plain = _sim("-vv"), _sim()
    assert loud.returncode == plain.returncode == 0, loud.stderr + plain.stderr
    assert "DEBUG acr_flight.config: mission config " in loud.stderr
    assert "DEBUG" not in plain.stderr and "INFO" not in plain.stderr


def test_quiet_and_verbose_together_is_bad_input():
    proc = acr("-q", "-v", "flops")
    assert proc.returncode == 2 and "not allowed with argument" in proc.stderr


def test_version_is_the_installed_distributions():
    from importlib.metadata import version

    proc = acr("--version")
    assert proc.returncode == 0 and proc.stdout.strip() == f"acr-flight {version('acr-flight')}", proc


def test_a_missing_package_names_the_extra_of_the_command_that_needs_it():
    from acr_flight.cli import missing_extra

    assert missing_extra("export", "torch") == "export"  # [train] alone would not bring onnx
    assert missing_extra("train", "torch.nn") == "train"
    assert missing_extra("mission", "rerun") == "viz"
    assert missing_extra("mission", "numpy") is None  # a core dependency: a real error
