"""Robot bridges (package ``bridge``): the bus on one side, a robot on the other.

:mod:`bridge.interface` is the hardware interface every bridge implements;
:mod:`bridge.sim` drives the MuJoCo challenge world through it.
"""
