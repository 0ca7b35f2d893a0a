# Hold 5 m, then lose depth and attitude for 2 s mid-run (the service must go to its safe
# position and resume cleanly when data returns).
name: dropout
description: hold 5 m; depth and attitude drop out for 2 s at 15 s
judge: hold
duration_s: 30.0
noise: true
initial:
  depth_m: 5.0
  pitch_deg: 0.0
  speed_mps: 1.5
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
  - {time_s: 15.0, kind: sensor_dropout, sensor: all, duration_s: 2.0}
