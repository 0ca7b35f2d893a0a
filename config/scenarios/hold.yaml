# Hold 5 m in still water, no sensor noise: the quiet baseline for tests.
name: hold
description: start at 5 m, hold 5 m for 30 s, no noise, no current
judge: hold
duration_s: 30.0
noise: false
initial:
  depth_m: 5.0
  pitch_deg: 0.0
  speed_mps: 1.5
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
