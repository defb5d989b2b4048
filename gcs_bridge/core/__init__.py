"""The bridge's pure brain: event dispatch, the vehicle state table, setpoints, parameters, actuation.

No asyncio, sockets, clocks, threads, zenoh or python-can here: time is a parameter of every call and
the shell (`gcs_bridge.service`) moves the bytes.
"""

from gcs_bridge.core.actuation import ActuatorCommand
from gcs_bridge.core.bridge import BridgeConfig, BridgeCore, Outputs
from gcs_bridge.core.view import BridgeView, Counters

__all__ = ["ActuatorCommand", "BridgeConfig", "BridgeCore", "BridgeView", "Counters", "Outputs"]
