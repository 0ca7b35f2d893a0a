# A weak stern plane (auv-campaign config/campaigns/weak-fin.yaml): the shipped Monte Carlo
# family around REMUS 100 (every hydrodynamic coefficient x U(0.6, 1.4), net buoyancy
# U(-5, 5) N, surge U(1, 2) m/s) with the fin moment M_uu_delta at 0.25x REMUS's, and the
# service's model told so (control.vehicle.m_uu_delta_kg, as `autopilot identify` or a
# vehicle file would): the vehicles the model-derived gains (control.gains: model,
# docs/control.md "Gains from the model") are judged on. The sweep of docs/control.md runs
# this file with both 0.25 figures (and -1.5375 = 0.25 x -6.15) at 0.5, 1, 1.5 and 2.
name: weak-fin
description: >-
  Paper scenario on plants around REMUS 100 with coefficients x U(0.6, 1.4), net buoyancy
  U(-5, 5) N, surge U(1, 2) m/s and the fin moment x 0.25, the model told so.
scenario: ../scenarios/paper.yaml
vehicle: ../vehicles/remus100.yaml
service_config: ../autopilot.yaml
controllers: [asmc, smc]
cases: 20
seed: 7
tick_hz: 20.0
control: {vehicle.m_uu_delta_kg: -1.5375}
vary:
  coefficient_factor: {uniform: [0.6, 1.4]}
  factor.m_uu_delta_kg_per_radian: 0.25
  net_buoyancy_n: {uniform: [-5.0, 5.0]}
  speed_mps: {uniform: [1.0, 2.0]}
spec: {}
