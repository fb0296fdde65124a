"""Headless studies: scenarios flown in lock-step without MAVLink, one vehicle or a batch
on all cores (``flight``). They fly the compiled kernels of ``fcu.control`` directly."""
