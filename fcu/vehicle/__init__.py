"""What an autopilot does around the laws, in plain Python on simulated time: the
commander (arming, modes, takeoff, land, return, offboard, failsafes, geofence), the mode
tables of both dialects, the battery, and the simulated vehicle that wires the plant and
the compiled loop to them (``simvehicle``). No MAVLink: the edge (``fcu.mavlink``) turns
messages into calls on these objects, and a test can make the same calls directly.
"""
