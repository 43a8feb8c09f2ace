"""The real AgileX Scout mini over CAN (protocol version 2) plus a camera, as a scaleframe World.

Modules, in the order a frame travels: ``protocol`` (bytes), ``odometry`` (wheel distances to a
pose), ``can_driver`` (threads, command mode, dead-man, faults), ``camera`` (frames), ``world``
(the gymnasium World), ``teleop`` (keyboard driving recorded into a dataset), ``config`` and
``plugin`` (the ``scout-real`` world component).
"""
