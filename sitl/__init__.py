"""The simulated world: a PX4-like quadcopter over MAVLink and an emulated Qualisys stream.

Independent of ``controllers``, ``links`` and ``groundstation`` on purpose (DESIGN.md).
"""
