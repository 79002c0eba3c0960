"""The plan's clock on board: the ArduPlane Lua applet ``mavplan_clock.lua`` and its timing table.

``table``  writes the compact timing table the applet reads (:func:`~mavplan.fly.onboard.table.write_tables`).
``APPLET`` the applet's path inside the installed package (package data; docs/onboard.md).
"""

from pathlib import Path

#: The applet, shipped as package data: copy it (and a table renamed ``mavplan_clock.txt``) to the vehicle's scripts/.
APPLET = Path(__file__).with_name("mavplan_clock.lua")
#: The name the applet looks for its table under, in the vehicle's scripts directory.
TABLE_NAME = "mavplan_clock.txt"
