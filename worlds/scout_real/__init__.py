"""The real AgileX Scout mini over CAN (protocol version 2) plus a camera, as a scaleframe World.

Modules, in the order a frame travels: ``protocol`` (bytes), ``odometry`` (wheel distances to a
pose), ``can_link`` (on the bus: receiver and sender threads, command mode, dead-man, faults),
``sender_process`` (the process that owns the bus, outside the caller's GIL), ``can_driver`` (the
caller's view of either, and its signal handlers), ``camera`` (frames), ``world``
(the gymnasium World), ``teleop`` (keyboard driving recorded into a dataset), ``config`` and
``plugin`` (the ``scout-real`` world component).
"""
