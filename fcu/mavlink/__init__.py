"""The MAVLink edge: links, the message handlers and the streams (pymavlink does all
encoding and decoding). Nothing here flies; it turns messages into the commands and
targets of :mod:`fcu.commander` and telemetry into messages."""
