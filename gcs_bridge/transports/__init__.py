"""Transports shared by the bridge and the simulator (UDP links, the zenoh session, the CAN bus adapter).

Neutral ground: nothing here imports the rest of `gcs_bridge`, so `sim_vehicle` may use it without
knowing the controller side.
"""
