"""Base adapters: the floor below the bus that turns twists into motion.

* ``adapters.base.BaseAdapter``: the protocol (``apply(twist, now)``, ``step(dt)``, ``pose``).
* ``adapters.governor.CommandGovernor``: command timeout, velocity and acceleration limits, no
  non-finite command; every adapter owns one.
* ``adapters.sim_base.SimBase``: the simulated kinematic base (holonomic or unicycle).
* ``adapters.runner.AdapterRunner``: wires an adapter to the Zenoh bus (real time or lockstep).
"""
