"""quadfcu ground side: a MAVLink client, trajectories and the quadgcs command (later)."""
