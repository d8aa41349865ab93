"""acr-flight: cooperative CommNet multi-UAV surveillance, trained on arrays, flown through MAVLink."""

__version__ = "0.1.0"
