# The paper's experiment (Sec. 5, Figs. 2-5): start at the surface at cruise speed, target
# 10 m, 50 s; at 25 s every hydrodynamic coefficient is scaled by 1.25 and the vehicle is
# displaced 0.5 m in depth. Sensor noise on; +2 N net buoyancy and a 0.1 m/s downward
# current act from the start (the paper's "current" disturbance, sign chosen here).
name: paper
description: 10 m step, x1.25 coefficients and 0.5 m depth jump at 25 s, noise, current
judge: steps
duration_s: 50.0
noise: true
initial:
  depth_m: 0.0
  pitch_deg: 0.0
  speed_mps: 1.5
events:
  - {time_s: 0.0, kind: depth_target, depth_m: 10.0}
  - {time_s: 0.0, kind: buoyancy, net_buoyancy_n: 2.0}
  - {time_s: 0.0, kind: current, vertical_mps: 0.1, horizontal_mps: 0.0}
  - {time_s: 25.0, kind: scale_coefficients, factor: 1.25}
  - {time_s: 25.0, kind: displace_depth, delta_m: 0.5}
