"""Missions to look at: rerun recordings (``recording``) and ``mission.png`` (``mission_png``)."""
