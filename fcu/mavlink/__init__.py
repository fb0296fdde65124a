"""The MAVLink edge: links, the message handlers and the streams (pymavlink does all
encoding and decoding), signing and flight logs. The only package of ``fcu`` that knows
pymavlink. Nothing here flies; it turns messages into the commands and targets of
:mod:`fcu.vehicle.commander` and the vehicle's state into telemetry."""
