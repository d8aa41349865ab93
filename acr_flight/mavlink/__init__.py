"""MAVLink plumbing that the bridge and the simulator share, so that each idea has one home and
the two still meet only on the wire: signing keys and signing state (``signing``), one robust
datagram parser and the encoders (``frames``), the radio mesh's relay and UDP sockets (``hub``)."""
