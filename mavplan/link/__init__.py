"""The MAVLink link: a ground-station mission client and a mock vehicle, on real sockets."""
