"""``autopilot identify``: fly a manoeuvre, fit the pitch-plane model, write a config.

Only the ``identify`` command imports this package; ``autopilot run`` never does.
"""
