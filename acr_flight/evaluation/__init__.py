"""Evaluating controllers under the paper's test protocol (``protocol``): the baselines
(``baselines``), ``acr evaluate`` (``evaluate``) with its figures and report, and the same
protocol flown through MAVLink (``through_mavlink``)."""
