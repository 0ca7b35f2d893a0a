"""Onboard adaptive sliding-mode depth autopilot for torpedo AUVs, over MAVLink."""

__version__ = "0.1.0"
