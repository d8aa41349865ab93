"""How long the bridge waits, and in whose time: the defaults of the bridge and of ``acr deploy``'s flags.

Kept free of imports so that the CLI builds its parser from these without loading pymavlink.
"""

#: For every vehicle's first heartbeat, in wall time: a simulator just started on a loaded host
#: takes tens of seconds to speak (``acr deploy --connect-timeout``).
CONNECT_TIMEOUT_S = 60.0
#: For GPS fix, EKF and home, in each vehicle's own time, before refusing (``--ready-timeout``).
READY_TIMEOUT_S = 120.0
#: Once every agent heard is down, lost ones are still sent RTL this much longer, in the landed
#: agents' time, then reported unaccounted for (``--lost-grace``).
LOST_GRACE_S = 300.0
