"""The MAVLink bridge: the env's twin, fed by telemetry instead of arrays.

``vehicle_link`` hears and commands one vehicle; ``estimation`` smooths what it
hears (filterpy Kalman filters); ``leader_link`` carries the CommNet mean over
custom messages; ``mission`` runs the decision loop with ``acr_flight.model``'s
own observation, allocation and reward code.
"""
