"""Robot bridges (installed as ``pickbus.bridge``): the bus on one side, a robot on the other.

:mod:`pickbus.bridge.interface` is the hardware interface every bridge implements;
:mod:`pickbus.bridge.sim` drives the MuJoCo challenge world through it.
"""
