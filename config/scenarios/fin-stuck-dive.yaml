# A jammed stern plane from the surface (the start a flight controller needs: it calibrates
# its depth sensor there, so this one also runs through ArduSub firmware, auv-experiment
# --ardusub): dive to 5 m at cruise speed; at 20 s the plane jams where it is (the servo
# still echoes every command) and, at the same instant, a dive to 10 m is asked for. The
# authority monitor should call the plane lost within about 1 s of the dive
# (docs/authority.md); with `authority: {action: surface}` the service then asks for SURFACE mode.
name: fin-stuck-dive
description: dive to 5 m, stern plane jams at 20 s as a dive to 10 m starts, noise on
judge: authority
duration_s: 30.0
noise: true
initial:
  depth_m: 0.0
  pitch_deg: 0.0
  speed_mps: 1.5
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 5.0}
  - {time_s: 20.0, kind: fin_stuck}
  - {time_s: 20.0, kind: depth_target, depth_m: 10.0}
