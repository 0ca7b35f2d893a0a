# The robustness Monte Carlo on the second vehicle
# (auv-campaign config/campaigns/monte-carlo-nps.yaml): the paper scenario on plants varied
# around the NPS AUV II (vehicles/nps-auv2.yaml, Healey and Lienard 1993), every controller
# on every plant, judged by the fair per-plant spec (docs/campaigns.md). The same draws as
# monte-carlo.yaml. Net buoyancy U(-5, 5) N on a 53,400 N vehicle is close to neutral.
name: monte-carlo-nps
description: >-
  Paper scenario (10 m step, +2 N replaced by the drawn net buoyancy, 0.1 m/s current
  down, coefficients x1.25 and a 0.5 m jump after the plant's settling limit) on plants
  around the NPS AUV II with every hydrodynamic coefficient x U(0.6, 1.4), net buoyancy
  U(-5, 5) N and surge speed U(1, 2) m/s.
scenario: ../scenarios/paper.yaml
vehicle: ../vehicles/nps-auv2.yaml
service_config: ../autopilot-nps-auv2.yaml
controllers: [asmc, smc, pid]
cases: 50
seed: 7
tick_hz: 20.0
vary:
  coefficient_factor: {uniform: [0.6, 1.4]}   # each of the 13 coefficients on its own
  net_buoyancy_n: {uniform: [-5.0, 5.0]}
  speed_mps: {uniform: [1.0, 2.0]}
spec: {}                                      # auv_lab.spec.Spec defaults
