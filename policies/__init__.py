"""The shipped trained policies and their cards, installed as package data (``acr_flight.resources``)."""
