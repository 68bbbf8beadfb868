"""Fitting and checking the simulator's TMF8820 emulator against real captures (offline tools)."""
