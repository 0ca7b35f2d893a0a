# A jammed stern plane: hold 5 m at cruise speed; at 15 s the plane jams where
# it is (the servo still echoes every command, as a broken linkage behind a healthy servo)
# and, at the same instant, a dive to 10 m is asked for. The authority monitor should call
# the plane lost within about 1 s of the dive (docs/authority.md); the report
# shows the health beside depth, pitch and the stern-plane command.
name: fin-stuck
description: hold 5 m, stern plane jams at 15 s as a dive to 10 m starts, noise on
judge: authority
duration_s: 30.0
noise: true
initial:
  depth_m: 5.0
  pitch_deg: 0.0
  speed_mps: 1.5
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
  - {time_s: 15.0, kind: fin_stuck}
  - {time_s: 15.0, kind: depth_target, depth_m: 10.0}
