"""The LCD resin printer: profiles, job files (Anycubic container, Prusa SL1), delivery to a
USB stick, the operator-confirmed exposure flow and the calibration pattern.

The Photon Mono 2 has no remote-control channel (research/hardware.md §1.2): the station
writes a byte-exact job, delivers it to a mounted stick, and the operator starts and ends
the exposure on the touchscreen. Never imports a simulator.
"""
