"""Helpers that several test folders share (one copy each): loopback ports and endpoints
(``net``), the command line as a subprocess (``cli``), real ALSA devices without hardware
(``alsa``), recordings rendered in the simulated room (``recordings``) and the files of the
bad-input corpus (``bad_inputs``). Import them as ``tests.helpers.<module>``."""
