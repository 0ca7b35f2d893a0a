# Speed changes during depth changes: the surge speed steps 1.5 -> 1.0 -> 2.0
# m/s while the vehicle dives or climbs, so the controller must take the new speed from
# telemetry (VFR_HUD groundspeed) in the middle of a depth change. Sensor noise on, still
# water. Each step leaves room for the pitch-limited time at the speeds it sees plus 9 s
# settled (the fair spec's window) before the next one.
# Judged per step (judge: steps). Fly it with the speed from telemetry
# (telemetry.speed_source: vfr_hud): at the shipped fixed 1.5 m/s the 2.0 m/s step settles
# too late for its limit.
name: speed-change
description: 5 -> 15 m (1.5 -> 1.0 m/s at 6 s), 15 -> 5 m (1.0 -> 2.0 m/s at 40 s), 5 -> 15 m at 2.0 m/s
judge: steps
duration_s: 88.0
noise: true
initial:
  depth_m: 5.0
  pitch_deg: 0.0
  speed_mps: 1.5
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
  - {time_s: 2.0, kind: depth_target, depth_m: 15.0}
  - {time_s: 6.0, kind: set_speed, speed_mps: 1.0}
  - {time_s: 36.0, kind: depth_target, depth_m: 5.0}
  - {time_s: 40.0, kind: set_speed, speed_mps: 2.0}
  - {time_s: 62.0, kind: depth_target, depth_m: 15.0}
