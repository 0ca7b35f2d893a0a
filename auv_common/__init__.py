"""Shared pieces that the onboard runtime, the simulator and the offline lab all use.

Declared parameters and config loading (:mod:`~auv_common.settings`), the PWM map
(:mod:`~auv_common.pwm`), pressure/depth conversion (:mod:`~auv_common.pressure`), the
flight-record format (:mod:`~auv_common.record`), MAVLink on the wire (framing, the fast
decode, connection strings, parameter ids, servo functions: :mod:`~auv_common.wire`), the
MAVFTP parameter server (:mod:`~auv_common.ftp`) and its token bucket
(:mod:`~auv_common.rate_limit`). This package imports none of the others: it is the
bottom layer.
"""
