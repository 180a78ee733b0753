"""Closed loops without the bus: the ideal loop (geometry only) and, later, the acoustic one."""
