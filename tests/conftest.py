"""Suite-wide setup (helpers live in ``helpers.py``, fixtures in each folder's conftest)."""

import signal

# A suite started in the background (``nohup``, ``cmd &`` in a script) inherits SIGINT ignored,
# and so would every process it starts: the tests' Ctrl-C would not reach them. A handler set
# here is reset to the default in each child at exec.
signal.signal(signal.SIGINT, signal.default_int_handler)
