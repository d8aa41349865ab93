"""The shipped mission configs, installed as package data (``acr_flight.resources``)."""
