"""A fault relay: a link that fails on purpose, on the vehicle's clock (``mavplan relay``).

``schedule``  outages as instants of the vehicle's time (``seq:5+20,+60``) and
              the vehicle clock read from the stream passing through.
``relay``     :class:`FaultRelay`: the sockets (TCP / UDP on either side), the
              silence in both directions, a fixed latency, each outage recorded.
"""

from mavplan.link.relay.relay import FaultRelay, OutageRecord
from mavplan.link.relay.schedule import Instant, Outage, VehicleClock, parse_outage

__all__ = ["FaultRelay", "Instant", "Outage", "OutageRecord", "VehicleClock", "parse_outage"]
