"""Regenerate acr.py from acr.xml: ``python -m acr_flight.dialect``."""

from pathlib import Path

from acr_flight.dialect import generate

print(generate(Path(__file__).resolve().parent))
